//! One tracker type for every binding, whatever it runs.

use crate::config::{Family, ModelConfig};
use crate::error::{Error, Result};
use crate::model::windowing::window_starts;
use crate::scene::{Scene, Tracks};
use crate::tracker::{Backward, Observer, PointTracker, SupportGrid, Tracker, WeightFree};

use super::online::{OnlineArrays, OnlineStream};
use super::progress::Reporter;
use super::{Progress, RunOptions};

/// A tracker opened for a binding: a learned model (MV-TAP or CoTracker3
/// offline) from weights, or the weight-free tracker. Shared between
/// threads: `track` takes `&self`.
pub struct Engine {
    tracker: Held,
    /// The learned model's configuration; `None` for the weight-free tracker.
    config: Option<ModelConfig>,
}

/// The tracker an engine runs, held so that an online stream opened from
/// it can own what it needs ([`Engine::online`]): the learned tracker
/// shares its network with its streams; the weight-free tracker is one
/// process-wide value that no stream outlives.
enum Held {
    Learned(Tracker),
    Static(&'static (dyn PointTracker + Send + Sync)),
}

/// The weight-free tracker with its default settings (made once).
fn weight_free_tracker() -> &'static WeightFree {
    static WEIGHT_FREE: std::sync::OnceLock<WeightFree> = std::sync::OnceLock::new();
    WEIGHT_FREE.get_or_init(WeightFree::default)
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("tracker", &self.name())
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
            tracker: Held::Static(weight_free_tracker()),
            config: None,
        }
    }

    /// A learned tracker built elsewhere.
    pub fn learned(tracker: Tracker) -> Self {
        Self {
            config: Some(tracker.config().clone()),
            tracker: Held::Learned(tracker),
        }
    }

    /// The tracker's name (`mvtap`, `cotracker3`, `klt`, ...).
    pub fn name(&self) -> &str {
        self.tracker().name()
    }

    /// The tracker, whichever it is.
    fn tracker(&self) -> &(dyn PointTracker + Send + Sync) {
        match &self.tracker {
            Held::Learned(t) => t,
            Held::Static(t) => *t,
        }
    }

    /// Opens an online stream (frames pushed as they arrive, see
    /// [`OnlineStream`]) over `setup` under `options`. The stream owns what
    /// it needs: it may outlive the engine. Trackers without an online mode
    /// refuse with [`crate::OnlineError::Unsupported`]; the support grid
    /// and the backward pass are offline options and refused here.
    pub fn online(&self, setup: &OnlineArrays<'_>, options: &RunOptions) -> Result<OnlineStream> {
        options.check()?;
        if options.support_grid != 0 {
            return Err(Error::InvalidOption {
                option: "options.support_grid".into(),
                reason:
                    "the support grid is an offline option (online streams track the queries alone)"
                        .into(),
            });
        }
        if options.backward {
            return Err(Error::InvalidOption {
                option: "options.backward".into(),
                reason: "the backward pass needs the whole clip: it is an offline option".into(),
            });
        }
        let (setup, shape) = setup.setup()?;
        let track_options = options.track_options();
        let session = match &self.tracker {
            Held::Learned(t) => t.online_owned(setup, &track_options)?,
            // The 'static tracker's session borrows nothing shorter.
            &Held::Static(t) => t.online(setup, &track_options)?,
        };
        Ok(OnlineStream::new(session, shape))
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
        let inner: &dyn PointTracker = self.tracker();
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
