//! `mvtap track`: track a scene npz and write predictions.
//!
//! Without `--weights` the method is `klt` (pyramidal Lucas-Kanade in each
//! view) refined by triangulation across the cameras; with `--weights` it
//! is the learned model (MV-TAP or CoTracker3 offline, as the weights say),
//! optionally followed by `--refine triangulate`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use mvtap::config::Family;
use mvtap::geometry::refine::{refine_tracks, track_klt_triangulated, RefineMode, RefineParams};
use mvtap::klt::{track_klt, KltParams};
use mvtap::{Precision, Resolution, Scene, TrackOptions, Tracker, Tracks};

use super::progress::Bar;

/// The tracking method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// Pyramidal Lucas-Kanade per view (no weights).
    Klt,
    /// MV-TAP (needs --weights).
    Mvtap,
    /// CoTracker3 offline (needs --weights).
    Cotracker3,
}

/// The multi-view refinement after (or, for klt, during) tracking.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Refine {
    /// The tracker's output as it is.
    None,
    /// Triangulate each point across views (DLT + RANSAC) and reproject.
    Triangulate,
}

/// When triangulation runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RefineWhen {
    /// On the final tracks (any method).
    Final,
    /// After each window of --refine-window frames during tracking (klt only).
    Window,
}

#[derive(Args)]
pub struct TrackArgs {
    /// Weights: a .safetensors file (MV-TAP or CoTracker3 offline). Without
    /// it the method is klt with triangulation.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Scene npz: video (V,T,H,W,3) u8, queries (V,N,3) t,x,y px,
    /// intrinsics (V,T,3,3), extrinsics (V,T,4,4) world-to-camera.
    #[arg(long)]
    pub input: PathBuf,
    /// Where to write tracks (V,T,N,2), visibility and confidence (V,T,N).
    #[arg(long)]
    pub output: PathBuf,
    /// klt, mvtap or cotracker3 [default: klt without --weights, the
    /// weights' model with them].
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// none or triangulate [default: triangulate for klt when the scene has
    /// cameras, none otherwise].
    #[arg(long, value_enum)]
    pub refine: Option<Refine>,
    /// When triangulation runs: final or window (klt only).
    #[arg(long, value_enum, default_value = "final")]
    pub refine_mode: RefineWhen,
    /// Frames per window with --refine-mode window.
    #[arg(long, default_value_t = 8)]
    pub refine_window: usize,
    /// Triangulation inlier threshold: reprojection error in pixels.
    #[arg(long, default_value_t = 4.0)]
    pub reproj_threshold: f64,
    /// Least views agreeing on a triangulated point (at least 2).
    #[arg(long, default_value_t = 2)]
    pub min_views: usize,
    /// klt: window side in pixels (odd).
    #[arg(long, default_value_t = KltParams::default().window)]
    pub klt_window: usize,
    /// klt: pyramid levels.
    #[arg(long, default_value_t = KltParams::default().levels)]
    pub klt_levels: usize,
    /// klt: forward-backward threshold in pixels.
    #[arg(long, default_value_t = KltParams::default().fb_threshold)]
    pub klt_fb: f32,
    /// Model refinement iterations per window (mvtap, cotracker3).
    #[arg(long, default_value_t = 4)]
    pub iters: usize,
    /// model (resize to the weights' resolution), native, or HxW (mvtap, cotracker3).
    #[arg(long, default_value = "model")]
    pub resolution: Resolution,
    /// exact (f32) or fast (bf16 matrix units, f32 accumulation; mvtap,
    /// cotracker3). Fast falls back to exact where the CPU has no bf16 unit.
    #[arg(long, default_value = "exact")]
    pub precision: Precision,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// What `run` will do, resolved from the flags and the scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plan {
    /// The tracker.
    pub method: Method,
    /// Whether and when triangulation runs.
    pub refine: Option<RefineMode>,
}

/// Resolves the defaults and checks the combination.
pub fn plan(args: &TrackArgs, has_cameras: bool) -> Result<Plan, String> {
    let method = args.method.unwrap_or(if args.weights.is_some() {
        Method::Mvtap
    } else {
        Method::Klt
    });
    if method != Method::Klt && args.weights.is_none() {
        return Err(format!(
            "--method {} needs --weights (a .safetensors file); without weights use --method klt",
            if method == Method::Mvtap {
                "mvtap"
            } else {
                "cotracker3"
            }
        ));
    }
    if method == Method::Klt && args.weights.is_some() && args.method.is_some() {
        return Err("--method klt uses no weights: drop --weights".into());
    }
    let refine = args
        .refine
        .unwrap_or(if method == Method::Klt && has_cameras {
            Refine::Triangulate
        } else {
            Refine::None
        });
    let refine = match refine {
        Refine::None => None,
        Refine::Triangulate => {
            if !has_cameras {
                return Err(
                    "--refine triangulate needs the scene's intrinsics and extrinsics".into(),
                );
            }
            Some(match args.refine_mode {
                RefineWhen::Final => RefineMode::Final,
                RefineWhen::Window if method == Method::Klt => {
                    if args.refine_window == 0 {
                        return Err("--refine-window must be at least 1".into());
                    }
                    RefineMode::Window(args.refine_window)
                }
                RefineWhen::Window => {
                    return Err(
                        "--refine-mode window runs inside klt tracking; use final with a model"
                            .into(),
                    )
                }
            })
        }
    };
    Ok(Plan { method, refine })
}

pub fn run(args: TrackArgs) -> Result<(), String> {
    let scene = Scene::from_npz(&args.input)
        .map_err(|e| format!("reading {}: {e}", args.input.display()))?;
    let plan = plan(&args, scene.intrinsics.is_some())?;
    let refine = RefineParams {
        threshold_px: args.reproj_threshold,
        min_views: args.min_views,
        ..RefineParams::default()
    };
    refine.validate().map_err(|e| e.to_string())?;
    let tracks = match plan.method {
        Method::Klt => {
            let klt = KltParams {
                window: args.klt_window,
                levels: args.klt_levels,
                fb_threshold: args.klt_fb,
                ..KltParams::default()
            };
            let result = match plan.refine {
                None => track_klt(&scene, &klt),
                Some(mode) => track_klt_triangulated(&scene, &klt, &refine, mode),
            };
            result.map_err(|e| format!("tracking {}: {e}", args.input.display()))?
        }
        Method::Mvtap | Method::Cotracker3 => {
            let path = args.weights.as_ref().expect("plan checked the weights");
            let tracker = super::load_tracker(path)?;
            let want = if plan.method == Method::Mvtap {
                Family::Mvtap
            } else {
                Family::Cotracker3Offline
            };
            if args.method.is_some() && tracker.family() != want {
                return Err(format!(
                    "{} holds {:?} weights, not {want:?}",
                    path.display(),
                    tracker.family()
                ));
            }
            let tracks = run_model(&tracker, &scene, &args)?;
            match plan.refine {
                None => tracks,
                Some(_) => {
                    refine_tracks(&tracks, &scene, &refine).map_err(|e| format!("refining: {e}"))?
                }
            }
        }
    };
    tracks
        .write_npz(&args.output)
        .map_err(|e| format!("writing {}: {e}", args.output.display()))
}

fn run_model(tracker: &Tracker, scene: &Scene, args: &TrackArgs) -> Result<Tracks, String> {
    let options = TrackOptions {
        iters: args.iters,
        resolution: args.resolution,
        precision: args.precision,
    };
    super::note_precision(args.precision);
    // The model encodes each real frame once.
    let mut bar = Bar::new((scene.views * scene.frames) as u64, args.quiet);
    let tracks = tracker
        .track_with_observer(scene, &options, &mut bar)
        .map_err(|e| format!("tracking {}: {e}", args.input.display()))?;
    bar.finish();
    Ok(tracks)
}
