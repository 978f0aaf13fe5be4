//! One tracker type for every binding, whatever it runs.

use crate::config::{Family, ModelConfig};
use crate::error::{Error, Result};
use crate::model::windowing::window_starts;
use crate::scene::{Scene, Tracks};
use crate::tracker::{Backward, Observer, PointTracker, SupportGrid, Tracker, WeightFree};

use super::progress::Reporter;
use super::{Progress, RunOptions};

/// A tracker opened for a binding: a learned model (MV-TAP or CoTracker3
/// offline) from weights, or the weight-free tracker. Shared between
/// threads: `track` takes `&self`.
pub struct Engine {
    tracker: Box<dyn PointTracker + Send + Sync>,
    /// The learned model's configuration; `None` for the weight-free tracker.
    config: Option<ModelConfig>,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("tracker", &self.tracker.name())
            .finish()
    }
}

impl Engine {
    /// Weights from a file: `.safetensors` (memory-mapped where the build
    /// has the `mmap` feature) or a PyTorch checkpoint (`.pth`, `.ckpt`).
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        #[cfg(feature = "mmap")]
        let tracker = Tracker::from_file(path)?;
        #[cfg(not(feature = "mmap"))]
        let tracker = Tracker::from_bytes(&std::fs::read(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?)?;
        Ok(Self::learned(tracker))
    }

    /// Weights from the bytes of a `.safetensors`, `.pth` or `.ckpt` file
    /// (every tensor is copied).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        if bytes.is_empty() {
            return Err(Error::WeightFormat("the file is empty".into()));
        }
        Ok(Self::learned(Tracker::from_bytes(bytes)?))
    }

    /// The weight-free tracker: Lucas-Kanade per view, triangulated with
    /// the occlusion model when the scene has cameras.
    pub fn weight_free() -> Self {
        Self {
            tracker: Box::new(WeightFree::default()),
            config: None,
        }
    }

    /// A learned tracker built elsewhere.
    pub fn learned(tracker: Tracker) -> Self {
        Self {
            config: Some(tracker.config().clone()),
            tracker: Box::new(tracker),
        }
    }

    /// The tracker's name (`mvtap`, `cotracker3`, `klt`, ...).
    pub fn name(&self) -> &str {
        self.tracker.name()
    }

    /// The learned model's configuration; `None` for the weight-free tracker.
    pub fn config(&self) -> Option<&ModelConfig> {
        self.config.as_ref()
    }

    /// Tracks `scene` under `options`; `progress` is called as the run
    /// goes (first with `done == 0`, last with `done == total`) and
    /// returns `true` to stop it, which ends the run with
    /// [`Error::Cancelled`] at the next window.
    pub fn track(
        &self,
        scene: &Scene<'_>,
        options: &RunOptions,
        progress: &mut dyn FnMut(Progress) -> bool,
    ) -> Result<Tracks> {
        options.check()?;
        let mut reporter = Reporter::new(self.total_work(scene, options), progress);
        let inner: &dyn PointTracker = &*self.tracker;
        let track_options = options.track_options();
        let tracks = match (options.support_grid, options.backward) {
            (0, false) => inner.track(scene, &track_options, &mut reporter),
            (size, false) => {
                SupportGrid { inner, size }.track(scene, &track_options, &mut reporter)
            }
            (size, true) => SupportGrid {
                inner: Backward { inner },
                size,
            }
            .track(scene, &track_options, &mut reporter),
        }?;
        reporter.finish();
        if reporter.cancelled() {
            return Err(Error::Cancelled);
        }
        Ok(tracks)
    }

    /// Progress units of a run: the learned models encode each frame of
    /// each view once and report each window; the weight-free tracker
    /// reports one unit.
    fn total_work(&self, scene: &Scene<'_>, options: &RunOptions) -> u64 {
        let Some(cfg) = &self.config else {
            return 1;
        };
        let windows = match cfg.family {
            Family::Mvtap => window_starts(scene.frames, cfg.window_len).len(),
            Family::Cotracker3Offline => scene.views,
        };
        let runs = if options.backward { 2 } else { 1 };
        (scene.views as u64)
            .saturating_mul(scene.frames as u64)
            .saturating_add(windows as u64)
            .saturating_mul(runs)
    }
}
