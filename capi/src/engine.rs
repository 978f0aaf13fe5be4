//! The one place that calls into the `mvtap` library. Everything else in
//! this crate deals with C types and pointers only, so a change of the
//! library's API is a change of this file.

use std::path::Path;

use mvtap::config::Family;
use mvtap::io::torch::CheckpointError;
use mvtap::tracker::{Progress, WeightFree};
use mvtap::{Error, Observer, PointTracker, Resolution, Scene, TrackOptions, Tracker, Tracks};

/// What a tracker runs.
pub enum Engine {
    /// A network (MV-TAP or CoTracker3 offline) built from weights.
    Model(Box<Tracker>),
    /// Lucas-Kanade per view, refined by triangulation when there are cameras.
    Klt(WeightFree),
}

/// A scene borrowed from the caller, sizes already checked against the
/// slices' lengths.
pub struct SceneRef<'a> {
    /// V.
    pub views: usize,
    /// T.
    pub frames: usize,
    /// H.
    pub height: usize,
    /// W.
    pub width: usize,
    /// N.
    pub points: usize,
    /// `[V][T][H][W][3]` RGB.
    pub video: &'a [u8],
    /// `[V][N][3]` (t, x, y).
    pub queries: &'a [f32],
    /// `[V][T][3][3]`, with `extrinsics` or neither.
    pub intrinsics: Option<&'a [f32]>,
    /// `[V][T][4][4]` world-to-camera.
    pub extrinsics: Option<&'a [f32]>,
}

/// The run's size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Size {
    /// The weights' `model_resolution`.
    Model,
    /// The frames as given.
    Native,
    /// A chosen size in pixels.
    Fixed { height: usize, width: usize },
}

/// Arithmetic mode: the library's.
pub use mvtap::Precision;

/// Options, already validated.
pub struct Options<'a> {
    /// Refinement iterations per window (at least 1).
    pub iters: usize,
    /// The size the network runs at.
    pub size: Size,
    /// Arithmetic mode.
    pub precision: Precision,
    /// Called with (done, total); returns `true` to cancel.
    pub progress: &'a mut dyn FnMut(u32, u32) -> bool,
}

/// What the C API reports for a library error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Category {
    /// A file could not be read.
    Io,
    /// Weights or checkpoint malformed or unknown.
    Format,
    /// The scene (or an option the library checks) is invalid.
    Input,
    /// The observer asked to stop.
    Cancelled,
}

/// The category of a library error.
pub fn category(e: &Error) -> Category {
    match e {
        Error::Io { .. } => Category::Io,
        Error::Checkpoint(CheckpointError::Io { .. }) => Category::Io,
        Error::Input(_) => Category::Input,
        Error::Cancelled => Category::Cancelled,
        Error::WeightFormat(_)
        | Error::MissingTensor { .. }
        | Error::TensorShape { .. }
        | Error::TensorDtype { .. }
        | Error::Config(_)
        | Error::Checkpoint(_) => Category::Format,
        // `Error::Npz` exists when another package of the build turns on
        // the library's `npz` feature; this crate reads no npz files.
        #[allow(unreachable_patterns)]
        _ => Category::Format,
    }
}

/// Loads weights from a file (safetensors memory-mapped, or a checkpoint).
pub fn open(path: &Path) -> Result<Engine, Error> {
    Ok(Engine::Model(Box::new(Tracker::from_file(path)?)))
}

/// Loads weights from memory; every tensor is copied.
pub fn from_bytes(bytes: &[u8]) -> Result<Engine, Error> {
    Ok(Engine::Model(Box::new(Tracker::from_bytes(bytes)?)))
}

/// The weight-free tracker.
pub fn klt() -> Engine {
    Engine::Klt(WeightFree::default())
}

/// Adapts the C progress callback to the library's observer: counts
/// progress events and remembers a cancel request.
struct Reporter<'a, 'b> {
    progress: &'a mut (dyn FnMut(u32, u32) -> bool + 'b),
    done: u32,
    total: u32,
    cancel: bool,
}

impl Reporter<'_, '_> {
    fn report(&mut self) {
        if !self.cancel {
            self.cancel = (self.progress)(self.done.min(self.total), self.total);
        }
    }
}

impl Observer for Reporter<'_, '_> {
    fn progress(&mut self, _event: Progress) {
        self.done = self.done.saturating_add(1);
        self.report();
    }
    fn cancelled(&self) -> bool {
        self.cancel
    }
}

/// KLT reports no progress of its own.
struct NoProgress;
impl Observer for NoProgress {}

fn saturate(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

impl Engine {
    /// Tracks `scene`; `Tracks` at the scene's resolution.
    pub fn track(&self, scene: &SceneRef<'_>, options: &mut Options<'_>) -> Result<Tracks, Error> {
        // The video is borrowed; the small arrays are copied.
        let lib_scene = Scene {
            video: scene.video.into(),
            queries: scene.queries.to_vec(),
            intrinsics: scene.intrinsics.map(<[f32]>::to_vec),
            extrinsics: scene.extrinsics.map(<[f32]>::to_vec),
            distortion: None,
            views: scene.views,
            frames: scene.frames,
            height: scene.height,
            width: scene.width,
            points: scene.points,
        };
        match self {
            Engine::Model(tracker) => {
                let resolution = match options.size {
                    Size::Model => Resolution::Model,
                    Size::Native => Resolution::Native,
                    Size::Fixed { height, width } => Resolution::Fixed { height, width },
                };
                let track_options = TrackOptions {
                    iters: options.iters,
                    resolution,
                    precision: options.precision,
                };
                // Progress units: each real frame is encoded once, then one
                // event per window (MV-TAP: sliding windows over all views;
                // CoTracker3 offline: one window per view).
                let cfg = tracker.config();
                let windows = match cfg.family {
                    Family::Mvtap => {
                        mvtap::model::windowing::window_starts(scene.frames, cfg.window_len).len()
                    }
                    Family::Cotracker3Offline => scene.views,
                };
                let total = scene
                    .views
                    .saturating_mul(scene.frames)
                    .saturating_add(windows);
                let mut reporter = Reporter {
                    progress: &mut *options.progress,
                    done: 0,
                    total: saturate(total),
                    cancel: false,
                };
                reporter.report();
                if reporter.cancel {
                    return Err(Error::Cancelled);
                }
                PointTracker::track(&**tracker, &lib_scene, &track_options, &mut reporter)
            }
            Engine::Klt(klt) => {
                // precision, iters and resolution do not apply.
                if (options.progress)(0, 1) {
                    return Err(Error::Cancelled);
                }
                let tracks = klt.track(&lib_scene, &TrackOptions::default(), &mut NoProgress)?;
                if (options.progress)(1, 1) {
                    return Err(Error::Cancelled);
                }
                Ok(tracks)
            }
        }
    }
}
