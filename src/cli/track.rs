//! `mvtap track`: track a scene npz (or frames from `--video`) and write
//! predictions (.npz, .csv or .json by extension; `--overlay` videos).
//!
//! Without `--weights` the method is `klt` (pyramidal Lucas-Kanade in each
//! view) refined by triangulation across the cameras; with `--weights` it
//! is the learned model (MV-TAP or CoTracker3 offline, as the weights say),
//! optionally followed by `--refine triangulate`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use mvtap::geometry::refine::RefineParams;
use mvtap::klt::KltParams;
use mvtap::occlusion::OcclusionModel;
use mvtap::tracker::{self, Method, MethodSpec, Triangulation};
use mvtap::{Precision, Resolution, Scene, TrackOptions};

use super::input_cameras::{CameraQueryArgs, SceneNames};
use super::progress::Bar;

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

#[derive(Args, Clone)]
pub struct TrackArgs {
    /// Weights: a .safetensors file (MV-TAP or CoTracker3 offline). Without
    /// it the method is klt with triangulation.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Scene npz: video (V,T,H,W,3) u8, queries (V,N,3) t,x,y px,
    /// intrinsics (V,T,3,3), extrinsics (V,T,4,4) world-to-camera.
    #[arg(long, required_unless_present_any = ["video", "manifest"], conflicts_with = "video")]
    pub input: Option<PathBuf>,
    #[command(flatten)]
    pub frames: super::input_video::VideoArgs,
    /// Where to write tracks (V,T,N,2), visibility and confidence (V,T,N):
    /// .npz, .csv (view,frame,point,x,y,visible,visibility,confidence) or
    /// .json, by extension.
    #[arg(long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub out: super::output::OutputArgs,
    /// klt, mvtap or cotracker3 [default: klt without --weights, the
    /// weights' model with them].
    #[arg(long, value_parser = parse_method)]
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
    /// Cameras, queries and predictor options.
    #[command(flatten)]
    pub inputs: CameraQueryArgs,
    /// KLT with triangulation: the occlusion model's numbers as JSON
    /// (`mvtap quality --fit --fit-out`); the shipped fit by default.
    #[arg(long)]
    pub occlusion_model: Option<PathBuf>,
    /// KLT with triangulation: skip the occlusion model (visibility from
    /// Lucas-Kanade's checks and the triangulation alone).
    #[arg(long, conflicts_with = "occlusion_model")]
    pub no_occlusion: bool,
    /// Online mode: follow frame folders still being written.
    #[command(flatten)]
    pub online: super::online::OnlineArgs,
    /// Many clips: --manifest, --shard.
    #[command(flatten)]
    pub manifest: super::manifest::ManifestArgs,
}

/// The method layer's description of what the flags ask for; the flags'
/// combinations are checked here so that errors name them.
pub fn spec(args: &TrackArgs, has_cameras: bool) -> Result<MethodSpec, String> {
    let mut spec = MethodSpec {
        method: args.method,
        weights: args.weights.clone(),
        triangulation: None,
        klt: KltParams {
            window: args.klt_window,
            levels: args.klt_levels,
            fb_threshold: args.klt_fb,
            ..KltParams::default()
        },
        refine: RefineParams {
            threshold_px: args.reproj_threshold,
            min_views: args.min_views,
            ..RefineParams::default()
        },
        occlusion: args
            .occlusion_model
            .as_deref()
            .map(read_occlusion_model)
            .transpose()?,
        no_occlusion: args.no_occlusion,
    };
    spec.triangulation = match args.refine {
        None => None,
        Some(Refine::None) => Some(Triangulation::None),
        Some(Refine::Triangulate) => Some(Triangulation::Final),
    };
    if spec.resolved_triangulation(has_cameras) != Triangulation::None
        && args.refine_mode == RefineWhen::Window
    {
        spec.triangulation = Some(Triangulation::Window(args.refine_window));
    }
    spec.check(has_cameras).map_err(|e| e.to_string())?;
    Ok(spec)
}

/// `--method`: the method layer's names.
fn parse_method(s: &str) -> Result<Method, String> {
    s.parse().map_err(|e: mvtap::Error| e.to_string())
}

pub fn run(args: TrackArgs) -> Result<(), String> {
    if args.online.online {
        return super::online::run(&args);
    }
    if args.manifest.manifest.is_some() {
        return super::manifest::run(args);
    }
    args.out.check(&args.output)?;
    args.out.check_inputs(&args.output, &input_paths(&args))?;
    let (mut scene, names, source) = match &args.input {
        Some(input) => {
            // The video stays in the file where it is stored uncompressed.
            let scene =
                Scene::open_npz(input).map_err(|e| super::input_cameras::reading(input, e))?;
            let names = SceneNames::numbered(scene.views);
            (scene, names, input.display().to_string())
        }
        None => {
            if args.inputs.queries.is_none() && args.inputs.grid.is_none() {
                return Err(
                    "--video needs --queries FILE or --grid N (frames carry no queries)".into(),
                );
            }
            let (scene, names) = args.frames.scene()?;
            (scene, names, "--video".to_string())
        }
    };
    args.inputs.apply(&mut scene, &names)?;
    let spec = spec(&args, scene.has_cameras())?;
    spec.refine.check_views(scene.views).map_err(|e| match e {
        mvtap::Error::Input(m) => format!("--min-views: {m}"),
        e => e.to_string(),
    })?;
    let tracker = tracker::open(&spec, scene.has_cameras()).map_err(|e| match &args.weights {
        Some(w) => format!("loading weights {}: {e}", w.display()),
        None => e.to_string(),
    })?;
    let tracker = args.inputs.wrap(tracker);
    let options = TrackOptions {
        iters: args.iters,
        resolution: args.resolution,
        precision: args.precision,
    };
    // The model encodes each real frame once (KLT reports no progress).
    let learned = spec.resolved_method() != tracker::Method::Klt;
    if learned {
        super::note_precision(args.precision);
    }
    let mut bar = Bar::new(
        (scene.views * scene.frames) as u64 * args.inputs.passes(),
        args.quiet || !learned,
    );
    let tracks = tracker
        .track(&scene, &options, &mut bar)
        .map_err(|e| format!("tracking {source}: {e}"))?;
    bar.finish();
    super::interrupt::writing(|| args.out.write(&scene, &tracks, &args.output))
}

/// Every file or folder the run reads, by flag (what outputs must not
/// replace).
fn input_paths(args: &TrackArgs) -> Vec<(&'static str, &std::path::Path)> {
    let one = [
        ("--input", &args.input),
        ("--weights", &args.weights),
        ("--queries", &args.inputs.queries),
        ("--cameras", &args.inputs.cameras),
        ("--occlusion-model", &args.occlusion_model),
    ];
    let videos = args.frames.video.iter().map(|p| ("--video", p.as_path()));
    one.into_iter()
        .filter_map(|(f, p)| p.as_deref().map(|p| (f, p)))
        .chain(videos)
        .collect()
}

/// Reads `--occlusion-model`'s JSON (as `mvtap quality --fit --fit-out`
/// writes it), checked; errors name the flag and the file.
pub fn read_occlusion_model(path: &std::path::Path) -> Result<OcclusionModel, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("--occlusion-model {}: {e}", path.display()))?;
    let model: OcclusionModel = serde_json::from_str(&text).map_err(|e| {
        format!(
            "--occlusion-model {}: {e} (a model has {} weights, in the order of \
             mvtap::occlusion::features::FEATURE_NAMES; models fitted by an older mvtap \
             may have fewer: refit with `mvtap quality --fit --fit-out FILE`)",
            path.display(),
            mvtap::occlusion::features::FEATURES
        )
    })?;
    model
        .validate()
        .map_err(|e| format!("--occlusion-model {}: {e}", path.display()))?;
    Ok(model)
}
