//! CoTracker3 offline: each view on its own, the whole video one window
//! (S = T: no padding, no copy-over, no feature masking), the time embedding
//! resampled to T.

use super::encoder::EncoderScratch;
use super::features::FramePyramid;
use super::iteration::{WindowContext, WindowState};
use super::stream::{FrameOutput, ModelRef, StreamSpec};
use super::{Model, ModelInput, ModelOutput, Observer, Progress};
use crate::error::Result;

/// One view's results: `[T][N][2]` pixels and `[T][N]` logits.
struct ViewOutput {
    tracks: Vec<f32>,
    vis: Vec<f32>,
    conf: Vec<f32>,
}

impl Model {
    /// CoTracker3 offline: each view alone, the whole video one window.
    pub(super) fn forward_offline(
        &self,
        input: &ModelInput,
        obs: &mut dyn Observer,
    ) -> Result<ModelOutput> {
        let (v_, t_, n_) = (input.views, input.num_frames, input.num_points);
        let mut out = ModelOutput {
            tracks: vec![0f32; v_ * t_ * n_ * 2],
            vis_logits: vec![0f32; v_ * t_ * n_],
            conf_logits: vec![0f32; v_ * t_ * n_],
        };
        let mut enc = EncoderScratch::default();
        for v in 0..v_ {
            // One view's pyramids at a time.
            let pyramids: Vec<FramePyramid> = (0..t_)
                .map(|t| self.encode(input, v, t, &mut enc, obs))
                .collect::<Result<_>>()?;
            let q = &input.queries[v * n_ * 3..(v + 1) * n_ * 3];
            let r = self.track_view(v, &pyramids, q, n_, input, obs)?;
            let base = v * t_ * n_;
            out.tracks[base * 2..(base + t_ * n_) * 2].copy_from_slice(&r.tracks);
            out.vis_logits[base..base + t_ * n_].copy_from_slice(&r.vis);
            out.conf_logits[base..base + t_ * n_].copy_from_slice(&r.conf);
            obs.progress(Progress::WindowDone { total: v_ });
            if obs.cancelled() {
                return Err(crate::Error::Cancelled);
            }
        }
        Ok(out)
    }

    /// The one window of view `v` over its `[T]` pyramids, for its `[N][3]`
    /// queries (frames past the video count as its last frame).
    fn track_view(
        &self,
        v: usize,
        pyramids: &[FramePyramid],
        queries: &[f32],
        n_: usize,
        input: &ModelInput,
        obs: &mut dyn Observer,
    ) -> Result<ViewOutput> {
        let cfg = &self.config;
        let t_ = pyramids.len();
        let stride = cfg.stride as f32;
        let tf_len = cfg.corr_levels * cfg.support() * cfg.support() * cfg.latent_dim;
        let mut feats = vec![0f32; n_ * tf_len];
        let mut coords = vec![0f32; t_ * n_ * 2];
        for n in 0..n_ {
            let q = &queries[n * 3..n * 3 + 3];
            let f = (q[0] as usize).min(t_ - 1);
            let (x, y) = (q[1] / stride, q[2] / stride);
            self.track_features(&pyramids[f], x, y, &mut feats[n * tf_len..(n + 1) * tf_len]);
            for t in 0..t_ {
                coords[(t * n_ + n) * 2] = x;
                coords[(t * n_ + n) * 2 + 1] = y;
            }
        }
        let mut vis = vec![0f32; t_ * n_];
        let mut conf = vec![0f32; t_ * n_];
        let pyrs: Vec<&FramePyramid> = pyramids.iter().collect();
        let ctx = WindowContext {
            pyramids: &pyrs,
            track_feats: &feats,
            cameras: None,
            views: 1,
            frames: t_,
            points: n_,
            index: 0,
            first_view: v,
            precision: input.precision,
        };
        let mut state = WindowState {
            coords: &mut coords,
            vis: &mut vis,
            conf: &mut conf,
        };
        self.run_window(&ctx, &mut state, input.iters, obs)?;
        for c in coords.iter_mut() {
            *c *= stride;
        }
        Ok(ViewOutput {
            tracks: coords,
            vis,
            conf,
        })
    }
}

/// CoTracker3 offline fed one frame at a time: its window is the whole
/// video, so every frame's pyramids are held and every result becomes
/// final at `finish` (memory grows with the stream; see docs/online.md).
pub(crate) struct WholeStream<'m> {
    model: ModelRef<'m>,
    spec: StreamSpec,
    /// `[V][T]` pyramids.
    pyramids: Vec<Vec<FramePyramid>>,
    enc: EncoderScratch,
}

impl<'m> WholeStream<'m> {
    pub(super) fn new(model: ModelRef<'m>, spec: StreamSpec) -> Self {
        Self {
            model,
            pyramids: (0..spec.views).map(|_| Vec::new()).collect(),
            spec,
            enc: EncoderScratch::default(),
        }
    }

    pub(super) fn pushed(&self) -> usize {
        self.pyramids.first().map_or(0, Vec::len)
    }

    pub(super) fn queries_mut(&mut self) -> (&mut Vec<f32>, &mut usize, usize) {
        (
            &mut self.spec.queries,
            &mut self.spec.points,
            self.spec.views,
        )
    }

    pub(super) fn push(&mut self, frames: Vec<Vec<f32>>, obs: &mut dyn Observer) {
        let t = self.pushed();
        let pyramids = self
            .model
            .encode_views(frames, &self.spec, t, &mut self.enc, obs);
        for (v, p) in pyramids.into_iter().enumerate() {
            self.pyramids[v].push(p);
        }
    }

    pub(super) fn finish(&mut self, obs: &mut dyn Observer) -> Result<Vec<FrameOutput>> {
        let (v_, t_, n_) = (self.spec.views, self.pushed(), self.spec.points);
        if t_ == 0 {
            return Err(crate::OnlineError::NoFrames.into());
        }
        self.enc = EncoderScratch::default();
        // track_view reads only the iterations and precision of its input.
        let input = ModelInput {
            frames: &NoFrames,
            views: v_,
            num_frames: t_,
            height: self.spec.height,
            width: self.spec.width,
            queries: &self.spec.queries,
            num_points: n_,
            cameras: None,
            iters: self.spec.iters,
            precision: self.spec.precision,
        };
        let mut out: Vec<FrameOutput> = (0..t_).map(|t| FrameOutput::zeros(t, v_, n_)).collect();
        for v in 0..v_ {
            let pyramids = std::mem::take(&mut self.pyramids[v]);
            let q = &self.spec.queries[v * n_ * 3..(v + 1) * n_ * 3];
            let r = self.model.track_view(v, &pyramids, q, n_, &input, obs)?;
            drop(pyramids);
            for (t, o) in out.iter_mut().enumerate() {
                let (src, dst) = (t * n_, v * n_);
                o.tracks[dst * 2..(dst + n_) * 2]
                    .copy_from_slice(&r.tracks[src * 2..(src + n_) * 2]);
                o.vis_logits[dst..dst + n_].copy_from_slice(&r.vis[src..src + n_]);
                o.conf_logits[dst..dst + n_].copy_from_slice(&r.conf[src..src + n_]);
            }
            obs.progress(Progress::WindowDone { total: v_ });
            if obs.cancelled() {
                return Err(crate::Error::Cancelled);
            }
        }
        Ok(out)
    }
}

/// The frame source of a stream's `finish`: its frames were encoded at push.
struct NoFrames;

impl super::ModelFrames for NoFrames {
    fn frame(&self, _view: usize, t: usize, _out: &mut [f32]) -> Result<()> {
        Err(crate::Error::Input(format!(
            "internal: frame {t} was asked for after it was encoded"
        )))
    }
}
