//! The network, reading top-down like the paper: `encoder` → `features`
//! (L2-normalised pyramid) → `correlation` → `embeddings` and `camera` →
//! `refiner`, iterated inside [`windowing`]'s windows. Only the windowing
//! and the [`Observer`] the tracker reports through are public; the
//! network's modules are `pub(crate)`.
//!
//! Everything here runs at the resolution it is given ("native"); resizing
//! to the model resolution is the tracker's job. Coordinates inside are
//! feature units (pixels / stride), converted to pixels at the boundary.

pub(crate) mod blocks;
pub(crate) mod camera;
pub(crate) mod correlation;
pub(crate) mod embeddings;
pub(crate) mod encoder;
pub(crate) mod features;
mod iteration;
pub(crate) mod layers;
mod offline;
pub(crate) mod refiner;
pub(crate) mod stream;
pub mod windowing;

use kernels::gemm::Precision;
use kernels::norm::L2Guard;
use kernels::sample::Padding;

use crate::config::{Family, ModelConfig, PaddingMode};
use crate::error::Result;
use crate::geometry::PinholeCamera;
use crate::weights::{PackLog, Tensor, WeightStore};
use camera::CameraEmbedding;
use correlation::CorrMlp;
use encoder::{Encoder, EncoderScratch};
use features::{FramePyramid, SampleScratch};
use refiner::Refiner;

/// Supplies the frames the model runs on, at the model's resolution
/// (reading them may fail: a streamed file can be unreadable).
pub(crate) trait ModelFrames: Sync {
    /// Writes frame `t` of `view` as `[H][W][3]` RGB values in 0..=255.
    fn frame(&self, view: usize, t: usize, out: &mut [f32]) -> Result<()>;
}

/// What the tracker reports while it runs.
#[derive(Debug, Clone, Copy)]
pub enum Progress {
    /// One more frame of one view went through the encoder.
    FrameEncoded,
    /// One more window is done (of `total` for this pass).
    WindowDone {
        /// Windows in this pass.
        total: usize,
    },
}

/// Receives intermediate tensors (for tests and debugging) and progress.
/// Stage keys follow the fixtures' `expected.npz` names.
pub trait Observer {
    /// Whether stage tensors should be assembled at all (they cost copies).
    fn wants_stages(&self) -> bool {
        false
    }
    /// The raw encoder output `[C][H/4][W/4]` of frame `frame` of `view`
    /// (called only when [`Observer::wants_stages`]).
    fn encoder_output(&mut self, _view: usize, _frame: usize, _shape: [usize; 3], _data: &[f32]) {}
    /// A stage tensor; `first_view` is the first view it covers (CoTracker3
    /// runs views one at a time).
    fn stage(&mut self, _key: &str, _first_view: usize, _shape: &[usize], _data: &[f32]) {}
    /// Progress events.
    fn progress(&mut self, _event: Progress) {}
    /// Whether the caller wants the run stopped; trackers check it between
    /// stages and windows and return `Error::Cancelled`.
    fn cancelled(&self) -> bool {
        false
    }
    /// Wall time spent in one stage (`encoder`, `correlation`, `camera`,
    /// `refiner`), reported after each call of that stage.
    fn timing(&mut self, _stage: &'static str, _seconds: f64) {}
    /// Floating-point operations (2 per multiply-add) one call of a stage
    /// performed, reported with its timing.
    fn work(&mut self, _stage: &'static str, _flops: f64) {}
}

/// Measures `f` and reports it to `obs` as `stage`.
fn timed<T>(obs: &mut dyn Observer, stage: &'static str, f: impl FnOnce() -> T) -> T {
    #[cfg(not(target_arch = "wasm32"))]
    {
        let start = std::time::Instant::now();
        let out = f();
        obs.timing(stage, start.elapsed().as_secs_f64());
        out
    }
    #[cfg(target_arch = "wasm32")]
    {
        let _ = (obs, stage);
        f()
    }
}

/// An observer that ignores everything.
pub struct NoObserver;
impl Observer for NoObserver {}

/// A scene at the resolution the model runs at.
pub(crate) struct ModelInput<'a> {
    pub frames: &'a dyn ModelFrames,
    pub views: usize,
    pub num_frames: usize,
    /// Frame height and width in pixels (divisible by the stride).
    pub height: usize,
    pub width: usize,
    /// `[V][N][3]` queries (t, x, y), x and y in pixels.
    pub queries: &'a [f32],
    pub num_points: usize,
    /// `[V][T]` cameras (view-major), required when the camera embedding is on.
    pub cameras: Option<&'a [PinholeCamera]>,
    pub iters: usize,
    /// How the encoder, the correlation (volumes and MLP) and the refiner
    /// multiply.
    pub precision: Precision,
}

/// Raw results: pixels and logits.
pub(crate) struct ModelOutput {
    /// `[V][T][N][2]` (x, y) pixels.
    pub tracks: Vec<f32>,
    /// `[V][T][N]` visibility logits.
    pub vis_logits: Vec<f32>,
    /// `[V][T][N]` confidence logits.
    pub conf_logits: Vec<f32>,
}

/// The whole network, built from weights.
pub(crate) struct Model {
    pub config: ModelConfig,
    encoder: Encoder,
    corr_mlp: CorrMlp,
    time_emb: Tensor,
    camera: Option<CameraEmbedding>,
    refiner: Refiner,
}

impl Model {
    /// Builds the network described by `config` from `weights`.
    pub fn load(weights: &WeightStore, config: &ModelConfig) -> Result<Self> {
        config.validate()?;
        let root = weights.root();
        let d = config.input_dim();
        Ok(Self {
            config: config.clone(),
            encoder: Encoder::load(&root.pp("fnet"), config.latent_dim, config.stride)?,
            corr_mlp: CorrMlp::load(&root.pp("corr_mlp"), config.support())?,
            time_emb: root.get("time_emb", &[1, config.window_len, d])?,
            camera: if config.uses_camera() {
                Some(CameraEmbedding::load(&root, d)?)
            } else {
                None
            },
            refiner: Refiner::load(&root.pp("updateformer"), config)?,
        })
    }

    /// Builds the network from `weights` recording every packing it makes
    /// (in every form a CPU may run), for writing a prepacked file: the
    /// packed matrices and the names of the weights they were made from.
    pub fn packings(weights: &WeightStore, config: &ModelConfig) -> Result<PackLog> {
        let recording = weights.recording();
        drop(Self::load(&recording, config)?);
        Ok(recording.take_log())
    }

    /// Floating-point operations of the encoder on one `h` x `w` frame
    /// (2 per multiply-add of every convolution).
    pub fn encoder_flops(&self, h: usize, w: usize) -> f64 {
        self.encoder.flops(h, w)
    }

    /// Bytes of weight copies packed for the kernels (the store's own
    /// tensors stay memory-mapped or borrowed).
    pub fn packed_bytes(&self) -> usize {
        self.encoder.packed_bytes()
            + self.corr_mlp.packed_bytes()
            + self
                .camera
                .as_ref()
                .map_or(0, CameraEmbedding::packed_bytes)
            + self.refiner.packed_bytes()
    }

    /// How samples outside a feature map read. CoTracker3's sampler always
    /// clamps to the border; only MV-TAP honours `padding_mode`.
    fn padding(&self) -> Padding {
        match (self.config.family, self.config.padding_mode) {
            (Family::Mvtap, PaddingMode::Zeros) => Padding::Zeros,
            _ => Padding::Border,
        }
    }

    /// The smallest frame (pixels, either side) whose coarsest pyramid
    /// level still has one cell.
    pub fn min_frame_side(&self) -> usize {
        self.config.stride << (self.config.corr_levels - 1)
    }

    fn l2_guard(&self) -> L2Guard {
        match self.config.family {
            Family::Mvtap => L2Guard::MaxNorm(1e-12),
            Family::Cotracker3Offline => L2Guard::MaxSquared(1e-12),
        }
    }

    /// Encodes frame `t` of `view` into its feature pyramid.
    fn encode(
        &self,
        input: &ModelInput,
        view: usize,
        t: usize,
        scratch: &mut EncoderScratch,
        obs: &mut dyn Observer,
    ) -> Result<FramePyramid> {
        let (h, w) = (input.height, input.width);
        let mut hwc = vec![0f32; h * w * 3];
        input.frames.frame(view, t, &mut hwc)?;
        Ok(self.encode_frame(hwc, h, w, input.precision, view, t, scratch, obs))
    }

    /// Encodes frame `t` of every view (`frames[v]`: `[H][W][3]` values in
    /// 0..=255) at a stream's size and precision.
    fn encode_views(
        &self,
        frames: Vec<Vec<f32>>,
        spec: &stream::StreamSpec,
        t: usize,
        scratch: &mut EncoderScratch,
        obs: &mut dyn Observer,
    ) -> Vec<FramePyramid> {
        frames
            .into_iter()
            .enumerate()
            .map(|(v, hwc)| {
                let (h, w) = (spec.height, spec.width);
                self.encode_frame(hwc, h, w, spec.precision, v, t, scratch, obs)
            })
            .collect()
    }

    /// Encodes one frame given as `[H][W][3]` values in 0..=255 (`view` and
    /// `t` only label what the observer sees).
    #[allow(clippy::too_many_arguments)]
    fn encode_frame(
        &self,
        mut hwc: Vec<f32>,
        h: usize,
        w: usize,
        precision: Precision,
        view: usize,
        t: usize,
        scratch: &mut EncoderScratch,
        obs: &mut dyn Observer,
    ) -> FramePyramid {
        for v in hwc.iter_mut() {
            *v = 2.0 * (*v / 255.0) - 1.0;
        }
        let out = timed(obs, "encoder", || {
            self.encoder.forward(&hwc, h, w, precision, scratch)
        });
        obs.work("encoder", self.encoder.flops(h, w));
        let (c, h4, w4) = (
            self.config.latent_dim,
            h / self.config.stride,
            w / self.config.stride,
        );
        if obs.wants_stages() {
            let mut chw = vec![0f32; out.len()];
            for p in 0..h4 * w4 {
                for ch in 0..c {
                    chw[ch * h4 * w4 + p] = out[p * c + ch];
                }
            }
            obs.encoder_output(view, t, [c, h4, w4], &chw);
        }
        obs.progress(Progress::FrameEncoded);
        FramePyramid::from_hwc(out, c, h4, w4, self.config.corr_levels, self.l2_guard())
    }

    /// Tracks every query through the video.
    pub fn forward(&self, input: &ModelInput, obs: &mut dyn Observer) -> Result<ModelOutput> {
        match self.config.family {
            Family::Mvtap => self.forward_windows(input, obs),
            Family::Cotracker3Offline => self.forward_offline(input, obs),
        }
    }

    /// Track features `[levels][side^2][C]` of one query (x, y in feature units).
    fn track_features(&self, pyr: &FramePyramid, x: f32, y: f32, out: &mut [f32]) {
        let cfg = &self.config;
        let g = cfg.support() * cfg.support();
        let c = cfg.latent_dim;
        let mut scratch = SampleScratch::default();
        for l in 0..cfg.corr_levels {
            let s = 1.0 / (1u32 << l) as f32;
            pyr.sample_grid(
                l,
                x * s,
                y * s,
                cfg.corr_radius,
                self.padding(),
                &mut scratch,
                &mut out[l * g * c..(l + 1) * g * c],
            );
        }
    }
}
