//! Sliding windows over time (MV-TAP): S frames per window, advancing by
//! step = S / 2; frames past the end repeat the last one. Each window
//! starts from the previous window's results for the queries already
//! tracked in the overlap, and zeroes the track features of queries that
//! have not appeared yet.

use std::collections::HashMap;

use super::encoder::EncoderScratch;
use super::features::FramePyramid;
use super::iteration::{WindowContext, WindowState};
use super::{Model, ModelInput, ModelOutput, Observer, Progress};
use crate::error::Result;
use crate::geometry::PinholeCamera;

/// Start frames of the windows that cover `frames` frames.
///
/// The reference computes `(T - S + step - 1) // step + 1` windows, which is
/// zero (and returns all-zero tracks) when T <= step. mvtap runs one window
/// in that case instead, so short videos get real tracks.
pub fn window_starts(frames: usize, window: usize) -> Vec<usize> {
    let step = (window / 2).max(1);
    let t = frames as i64;
    let (s, st) = (window as i64, step as i64);
    let count = ((t - s + st - 1).div_euclid(st) + 1).max(1) as usize;
    (0..count).map(|w| w * step).collect()
}

impl Model {
    /// MV-TAP: all views together, sliding windows.
    pub(super) fn forward_windows(
        &self,
        input: &ModelInput,
        obs: &mut dyn Observer,
    ) -> Result<ModelOutput> {
        let cfg = &self.config;
        let (v_, t_, n_) = (input.views, input.num_frames, input.num_points);
        let s_ = cfg.window_len;
        let step = s_ / 2;
        let stride = cfg.stride as f32;
        let tf_len = cfg.corr_levels * cfg.support() * cfg.support() * cfg.latent_dim;
        let qframe: Vec<usize> = (0..v_ * n_)
            .map(|i| input.queries[i * 3] as usize)
            .collect();
        let qxy: Vec<[f32; 2]> = (0..v_ * n_)
            .map(|i| {
                [
                    input.queries[i * 3 + 1] / stride,
                    input.queries[i * 3 + 2] / stride,
                ]
            })
            .collect();
        let mut pred = vec![0f32; v_ * t_ * n_ * 2];
        let mut pred_vis = vec![0f32; v_ * t_ * n_];
        let mut pred_conf = vec![0f32; v_ * t_ * n_];
        let mut track_feats = vec![0f32; v_ * n_ * tf_len];
        let mut have_feats = vec![false; v_ * n_];
        let mut cache: HashMap<(usize, usize), FramePyramid> = HashMap::new();
        let mut enc = EncoderScratch::default();
        let starts = window_starts(t_, s_);
        for (w, &ind) in starts.iter().enumerate() {
            cache.retain(|&(_, f), _| f >= ind.min(t_ - 1));
            for v in 0..v_ {
                for s in 0..s_ {
                    let f = (ind + s).min(t_ - 1);
                    if let std::collections::hash_map::Entry::Vacant(e) = cache.entry((v, f)) {
                        e.insert(self.encode(input, v, f, &mut enc, obs)?);
                    }
                }
            }
            // Track features of queries that become active in this window.
            for v in 0..v_ {
                for n in 0..n_ {
                    let i = v * n_ + n;
                    if !have_feats[i] && qframe[i] < ind + s_ {
                        // The query's frame is in this window or the last one
                        // (still cached); frames past T repeat frame T-1.
                        let f = qframe[i].min(t_ - 1);
                        if let std::collections::hash_map::Entry::Vacant(e) = cache.entry((v, f)) {
                            e.insert(self.encode(input, v, f, &mut enc, obs)?);
                        }
                        let [x, y] = qxy[i];
                        self.track_features(
                            &cache[&(v, f)],
                            x,
                            y,
                            &mut track_feats[i * tf_len..(i + 1) * tf_len],
                        );
                        have_feats[i] = true;
                    }
                }
            }
            // Window state: query positions with zero logits, or the previous
            // window's results for queries already tracked in the overlap.
            let mut coords = vec![0f32; v_ * s_ * n_ * 2];
            let mut vis = vec![0f32; v_ * s_ * n_];
            let mut conf = vec![0f32; v_ * s_ * n_];
            let overlap = s_ - step;
            for v in 0..v_ {
                for s in 0..s_ {
                    for n in 0..n_ {
                        let i = v * n_ + n;
                        let o = (v * s_ + s) * n_ + n;
                        if ind > 0 && qframe[i] < ind + overlap {
                            let f = ind + s.min(overlap - 1);
                            let p = (v * t_ + f) * n_ + n;
                            coords[o * 2] = pred[p * 2] / stride;
                            coords[o * 2 + 1] = pred[p * 2 + 1] / stride;
                            vis[o] = pred_vis[p];
                            conf[o] = pred_conf[p];
                        } else {
                            coords[o * 2] = qxy[i][0];
                            coords[o * 2 + 1] = qxy[i][1];
                        }
                    }
                }
            }
            // Feature masking: queries whose frame is at or past the window's
            // end must correlate with zero track features. Those are exactly
            // the queries whose features have not been sampled yet (they are
            // sampled once `frame < ind + S`, which stays true for later
            // windows), and their rows of `track_feats` are still zero.
            debug_assert!((0..v_ * n_).all(|i| have_feats[i] == (qframe[i] < ind + s_)));
            let pyrs: Vec<&FramePyramid> = (0..v_)
                .flat_map(|v| (0..s_).map(move |s| (v, (ind + s).min(t_ - 1))))
                .map(|k| &cache[&k])
                .collect();
            let cams: Option<Vec<PinholeCamera>> = input.cameras.map(|c| {
                (0..s_)
                    .flat_map(|s| (0..v_).map(move |v| c[v * t_ + (ind + s).min(t_ - 1)]))
                    .collect()
            });
            let mut state = WindowState {
                coords: &mut coords,
                vis: &mut vis,
                conf: &mut conf,
            };
            let ctx = WindowContext {
                pyramids: &pyrs,
                track_feats: &track_feats,
                cameras: cams.as_deref(),
                views: v_,
                frames: s_,
                points: n_,
                index: w,
                first_view: 0,
                precision: input.precision,
            };
            // The encoder's buffers are not needed while the window refines.
            enc = EncoderScratch::default();
            self.run_window(&ctx, &mut state, input.iters, obs)?;
            for v in 0..v_ {
                for s in 0..s_.min(t_ - ind) {
                    for n in 0..n_ {
                        let o = (v * s_ + s) * n_ + n;
                        let p = (v * t_ + ind + s) * n_ + n;
                        pred[p * 2] = coords[o * 2] * stride;
                        pred[p * 2 + 1] = coords[o * 2 + 1] * stride;
                        pred_vis[p] = vis[o];
                        pred_conf[p] = conf[o];
                    }
                }
            }
            obs.progress(Progress::WindowDone {
                total: starts.len(),
            });
            if obs.cancelled() {
                return Err(crate::Error::Cancelled);
            }
        }
        Ok(ModelOutput {
            tracks: pred,
            vis_logits: pred_vis,
            conf_logits: pred_conf,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_match_the_reference_formula() {
        assert_eq!(window_starts(20, 16), vec![0, 8]);
        assert_eq!(window_starts(12, 8), vec![0, 4]);
        assert_eq!(window_starts(9, 8), vec![0, 4]);
        assert_eq!(window_starts(16, 16), vec![0]);
        assert_eq!(window_starts(9, 16), vec![0]);
        // T <= step: the reference runs none; mvtap runs one.
        assert_eq!(window_starts(8, 16), vec![0]);
        assert_eq!(window_starts(1, 16), vec![0]);
        assert_eq!(window_starts(33, 16), vec![0, 8, 16, 24]);
    }
}
