//! The learned trackers (MV-TAP, CoTracker3 offline): weights in, a
//! [`Tracker`] out; frames resized one at a time as the model asks for them.

use crate::config::{Family, ModelConfig};
use crate::error::{Error, Result};
use crate::geometry::PinholeCamera;
use crate::model::{Model, ModelFrames, ModelInput, NoObserver, Observer};
use crate::scene::{Scene, Tracks};
use crate::weights::WeightStore;

use super::online::{OnlineSession, OnlineSetup};
use super::{PointTracker, Resolution, TrackOptions};
use std::sync::Arc;

/// A tracker: the network and its configuration.
pub struct Tracker {
    /// Shared with the online streams opened from this tracker, which may
    /// outlive it ([`Tracker::online_owned`]).
    model: Arc<Model>,
}

impl Tracker {
    /// Builds the network from a weight store (configuration from its
    /// metadata, else inferred from the tensor shapes).
    pub fn new(weights: &WeightStore) -> Result<Self> {
        let config = weights.config()?;
        Self::with_config(weights, &config)
    }

    /// Builds the network with an explicit configuration.
    pub fn with_config(weights: &WeightStore, config: &ModelConfig) -> Result<Self> {
        let model = Model::load(weights, config)?;
        // Packing read every matrix once; the model now uses its packed
        // copies, so the mapped file's pages need not stay resident.
        weights.release_resident_pages();
        Ok(Self {
            model: Arc::new(model),
        })
    }

    /// Memory-maps a `.safetensors` file or a PyTorch checkpoint (`.pth`,
    /// `.pt`, `.ckpt`) and builds the tracker.
    #[cfg(feature = "mmap")]
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        Self::new(&crate::checkpoint::load_any(path)?)
    }

    /// Reads weights held in memory (a `.safetensors` file's bytes, or a
    /// PyTorch checkpoint's with the `torch` feature) and builds the
    /// tracker; every tensor is copied.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        if crate::io::is_zip(bytes) {
            #[cfg(feature = "torch")]
            return Self::new(
                &crate::checkpoint::TorchCheckpoint::from_bytes(
                    bytes,
                    &crate::checkpoint::Limits::default(),
                )?
                .into_store()?,
            );
            #[cfg(not(feature = "torch"))]
            return Err(Error::WeightFormat(
                "torch checkpoints need the `torch` feature".into(),
            ));
        }
        Self::new(&crate::weights::load_safetensors_bytes(bytes)?)
    }

    /// The configuration in use.
    pub fn config(&self) -> &ModelConfig {
        &self.model.config
    }

    /// Tracks the scene's queries.
    pub fn track(&self, scene: &Scene<'_>, options: &TrackOptions) -> Result<Tracks> {
        self.track_with_observer(scene, options, &mut NoObserver)
    }

    /// Tracks, reporting progress and stage tensors to `observer`.
    pub fn track_with_observer(
        &self,
        scene: &Scene<'_>,
        options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks> {
        let cfg = &self.model.config;
        scene.validate()?;
        super::check_cancel(observer)?;
        let ModelFrame {
            height: h,
            width: w,
            sx,
            sy,
        } = self.model_frame(scene.height, scene.width, options)?;
        // Before anything is allocated: will the run fit in memory?
        let shape = super::memory::RunShape {
            views: scene.views,
            frames: scene.frames,
            points: scene.points,
            frame: (scene.height, scene.width),
            video_in_memory: scene.video.bytes().is_some(),
            run: (h, w),
            threads: worker_threads(),
        };
        let estimate = super::memory::estimate_learned(cfg, self.model.packed_bytes(), &shape);
        super::memory::check(&estimate, super::memory::available_memory(), &shape)?;
        let cameras = match (&scene.intrinsics, &scene.extrinsics) {
            (Some(k), Some(e)) => Some(scene_cameras(k, e, scene.distortion.as_deref(), sx, sy)),
            _ if cfg.uses_camera() => {
                return Err(Error::Camera(
                    "this MV-TAP model uses the camera embedding: the scene needs intrinsics and extrinsics".into(),
                ))
            }
            _ => None,
        };
        let mut queries = scene.queries.clone();
        for q in queries.chunks_exact_mut(3) {
            q[1] = (q[1] as f64 * sx) as f32;
            q[2] = (q[2] as f64 * sy) as f32;
        }
        let frames = ResizedFrames {
            scene,
            height: h,
            width: w,
        };
        let input = ModelInput {
            frames: &frames,
            views: scene.views,
            num_frames: scene.frames,
            height: h,
            width: w,
            queries: &queries,
            num_points: scene.points,
            cameras: if cfg.uses_camera() {
                cameras.as_deref()
            } else {
                None
            },
            iters: options.iters,
            precision: options.precision,
        };
        let out = self.model.forward(&input, observer)?;
        super::check_cancel(observer)?;
        let mut tracks = out.tracks;
        tracks_to_scene(&mut tracks, sx, sy);
        Ok(Tracks {
            tracks,
            visibility: probabilities(&out.vis_logits),
            confidence: probabilities(&out.conf_logits),
            views: scene.views,
            frames: scene.frames,
            points: scene.points,
        })
    }

    /// The size the model runs at for `height` x `width` frames under
    /// `options`, and the scale factors to it.
    pub(super) fn model_frame(
        &self,
        height: usize,
        width: usize,
        options: &TrackOptions,
    ) -> Result<ModelFrame> {
        let cfg = &self.model.config;
        if options.iters == 0 {
            return Err(Error::InvalidOption {
                option: "iters".into(),
                reason: "must be at least 1, got 0".into(),
            });
        }
        let (h, w) = match options.resolution {
            Resolution::Native => (height, width),
            Resolution::Model => (cfg.model_resolution[0], cfg.model_resolution[1]),
            Resolution::Fixed { height, width } => (height, width),
        };
        if h == 0 || w == 0 || h % cfg.stride != 0 || w % cfg.stride != 0 {
            return Err(Error::Input(format!(
                "the model runs at {h}x{w}, which must be positive and divisible by the stride {}{}",
                cfg.stride,
                if options.resolution == Resolution::Native {
                    " (run at the model's resolution or a fixed size to resize)"
                } else {
                    ""
                }
            )));
        }
        let min = self.model.min_frame_side();
        if h < min || w < min {
            return Err(Error::Input(format!(
                "the model runs at {h}x{w}, too small for {} pyramid levels: each side needs at least {min} pixels",
                cfg.corr_levels
            )));
        }
        // Scale factors of the align_corners=True resize: u' = u * s.
        let sx = if width > 1 {
            (w as f64 - 1.0) / (width as f64 - 1.0)
        } else {
            1.0
        };
        let sy = if height > 1 {
            (h as f64 - 1.0) / (height as f64 - 1.0)
        } else {
            1.0
        };
        Ok(ModelFrame {
            height: h,
            width: w,
            sx,
            sy,
        })
    }

    /// The network, shared (for the online session).
    pub(super) fn shared_model(&self) -> Arc<Model> {
        Arc::clone(&self.model)
    }

    /// [`PointTracker::online`], as a session that holds the network
    /// itself (shared, not copied) instead of borrowing the tracker: it may
    /// outlive `self`, which is what a binding's handle needs.
    pub fn online_owned(
        &self,
        setup: OnlineSetup,
        options: &TrackOptions,
    ) -> Result<OnlineSession<'static>> {
        super::online_learned::open(self, setup, options)
    }

    /// Encoder FLOPs for one `h` x `w` frame (benchmarks).
    pub fn encoder_flops(&self, h: usize, w: usize) -> f64 {
        self.model.encoder_flops(h, w)
    }

    /// Bytes of weight copies packed for the kernels at load (counted in
    /// memory figures; f32 weights themselves stay memory-mapped).
    pub fn packed_bytes(&self) -> usize {
        self.model.packed_bytes()
    }

    /// The model family.
    pub fn family(&self) -> Family {
        self.model.config.family
    }
}

/// The size the model runs at and the scale factors from the scene's
/// pixels to it.
pub(super) struct ModelFrame {
    pub height: usize,
    pub width: usize,
    pub sx: f64,
    pub sy: f64,
}

/// Model pixels back to the scene's, in place.
pub(super) fn tracks_to_scene(tracks: &mut [f32], sx: f64, sy: f64) {
    for p in tracks.chunks_exact_mut(2) {
        p[0] = (p[0] as f64 / sx) as f32;
        p[1] = (p[1] as f64 / sy) as f32;
    }
}

/// Sigmoids of logits.
pub(super) fn probabilities(logits: &[f32]) -> Vec<f32> {
    logits
        .iter()
        .map(|&x| kernels::activation::sigmoid(x))
        .collect()
}

/// A frame's `[H][W][3]` bytes as model input values (0..=255) at
/// `height` x `width`, resized bilinearly when the sizes differ.
pub(super) fn model_frame_values(
    src: &[u8],
    src_height: usize,
    src_width: usize,
    height: usize,
    width: usize,
    out: &mut [f32],
) {
    if (height, width) == (src_height, src_width) {
        for (o, &b) in out.iter_mut().zip(src) {
            *o = b as f32;
        }
    } else {
        kernels::resize::resize_bilinear_u8_hwc(src, src_height, src_width, 3, height, width, out);
    }
}

/// Cameras `[V][T]` with intrinsics scaled to the model resolution
/// (distortion acts on normalised coordinates: the scale leaves it alone).
pub(super) fn scene_cameras(
    k: &[f32],
    e: &[f32],
    distortion: Option<&[f32]>,
    sx: f64,
    sy: f64,
) -> Vec<PinholeCamera> {
    let mut cams: Vec<PinholeCamera> = k
        .chunks_exact(9)
        .zip(e.chunks_exact(16))
        .map(|(k, e)| PinholeCamera::from_rows(k, e).scaled(sx, sy))
        .collect();
    if let Some(d) = distortion {
        for (c, d) in cams.iter_mut().zip(d.chunks_exact(5)) {
            *c = c.with_distortion(d);
        }
    }
    cams
}

/// Frames resized one at a time from the scene's video (in memory or streamed).
struct ResizedFrames<'a> {
    scene: &'a Scene<'a>,
    height: usize,
    width: usize,
}

impl ModelFrames for ResizedFrames<'_> {
    fn frame(&self, view: usize, t: usize, out: &mut [f32]) -> Result<()> {
        let s = self.scene;
        // Borrowed for an in-memory video; read (and dropped after) for a stream.
        let src = s.frame(view, t)?;
        model_frame_values(&src, s.height, s.width, self.height, self.width, out);
        Ok(())
    }
}

impl PointTracker for Tracker {
    fn name(&self) -> &str {
        match self.family() {
            Family::Mvtap => "mvtap",
            Family::Cotracker3Offline => "cotracker3",
        }
    }

    fn track(
        &self,
        scene: &Scene<'_>,
        options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks> {
        self.track_with_observer(scene, options, observer)
    }

    fn online(&self, setup: OnlineSetup, options: &TrackOptions) -> Result<OnlineSession<'_>> {
        self.online_owned(setup, options)
    }
}

/// Threads the kernels may run on (each holds its own scratch).
fn worker_threads() -> usize {
    #[cfg(feature = "threads")]
    {
        rayon::current_num_threads()
    }
    #[cfg(not(feature = "threads"))]
    {
        1
    }
}
