//! CoTracker3 offline: each view on its own, the whole video one window
//! (S = T: no padding, no copy-over, no feature masking), the time embedding
//! resampled to T.

use super::encoder::EncoderScratch;
use super::features::FramePyramid;
use super::iteration::{WindowContext, WindowState};
use super::{Model, ModelInput, ModelOutput, Observer, Progress};
use crate::error::Result;

impl Model {
    /// CoTracker3 offline: each view alone, the whole video one window.
    pub(super) fn forward_offline(
        &self,
        input: &ModelInput,
        obs: &mut dyn Observer,
    ) -> Result<ModelOutput> {
        let cfg = &self.config;
        let (v_, t_, n_) = (input.views, input.num_frames, input.num_points);
        let stride = cfg.stride as f32;
        let tf_len = cfg.corr_levels * cfg.support() * cfg.support() * cfg.latent_dim;
        let mut out = ModelOutput {
            tracks: vec![0f32; v_ * t_ * n_ * 2],
            vis_logits: vec![0f32; v_ * t_ * n_],
            conf_logits: vec![0f32; v_ * t_ * n_],
        };
        let mut enc = EncoderScratch::default();
        for v in 0..v_ {
            let pyramids: Vec<FramePyramid> = (0..t_)
                .map(|t| self.encode(input, v, t, &mut enc, obs))
                .collect::<Result<_>>()?;
            let mut feats = vec![0f32; n_ * tf_len];
            let mut coords = vec![0f32; t_ * n_ * 2];
            for n in 0..n_ {
                let q = &input.queries[(v * n_ + n) * 3..(v * n_ + n) * 3 + 3];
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
            for i in 0..t_ * n_ {
                out.tracks[(v * t_ * n_ + i) * 2] = coords[i * 2] * stride;
                out.tracks[(v * t_ * n_ + i) * 2 + 1] = coords[i * 2 + 1] * stride;
                out.vis_logits[v * t_ * n_ + i] = vis[i];
                out.conf_logits[v * t_ * n_ + i] = conf[i];
            }
            obs.progress(Progress::WindowDone { total: v_ });
            if obs.cancelled() {
                return Err(crate::Error::Cancelled);
            }
        }
        Ok(out)
    }
}
