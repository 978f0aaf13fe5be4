//! Sliding windows over time (MV-TAP): S frames per window, advancing by
//! step = S / 2; frames past the end repeat the last one. Each window
//! starts from the previous window's results for the queries already
//! tracked in the overlap, and zeroes the track features of queries that
//! have not appeared yet.

use std::collections::VecDeque;

use super::encoder::EncoderScratch;
use super::features::FramePyramid;
use super::iteration::{WindowContext, WindowState};
use super::stream::{FrameOutput, ModelRef, StreamSpec};
use super::{Model, ModelInput, ModelOutput, Observer, Progress};
use crate::error::{Error, Result};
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

/// One pushed frame: every view's pyramid and camera.
struct HeldFrame {
    pyramids: Vec<FramePyramid>,
    cameras: Option<Vec<PinholeCamera>>,
}

/// The sliding windows fed one frame at a time.
///
/// Window `w` (start `w * step`) runs as soon as its S frames are pushed:
/// whatever the video's length T, those frames are then real (no padding)
/// and the window is one the offline pass runs (it runs every window whose
/// start + S - step < T). `finish` runs the rest with T known, padding as
/// the offline pass does. After window `w`, frames before the next start
/// are final: no later window writes them. Only the frames from the next
/// window's start on are held, so memory does not grow with the stream.
pub(crate) struct WindowStream<'m> {
    model: ModelRef<'m>,
    spec: StreamSpec,
    /// `[V][N][levels][side^2][C]`, zero until a query's first window.
    track_feats: Vec<f32>,
    have_feats: Vec<bool>,
    /// Frames `held_from..pushed`.
    held: VecDeque<HeldFrame>,
    held_from: usize,
    /// Results of frames `results_from..` (the last window's), not yet returned.
    results: VecDeque<FrameOutput>,
    results_from: usize,
    pushed: usize,
    /// The next window's index.
    next: usize,
    /// The number of windows, when known up front (for progress reports).
    planned: Option<usize>,
    first_window_frame: Option<usize>,
    enc: EncoderScratch,
}

impl<'m> WindowStream<'m> {
    pub(super) fn new(model: ModelRef<'m>, spec: StreamSpec) -> Self {
        let mut s = Self {
            model,
            spec,
            track_feats: Vec::new(),
            have_feats: Vec::new(),
            held: VecDeque::new(),
            held_from: 0,
            results: VecDeque::new(),
            results_from: 0,
            pushed: 0,
            next: 0,
            planned: None,
            first_window_frame: None,
            enc: EncoderScratch::default(),
        };
        s.reset_track_features();
        s
    }

    fn window(&self) -> usize {
        self.model.config.window_len
    }

    fn step(&self) -> usize {
        self.window() / 2
    }

    pub(super) fn first_window_frame(&self) -> Option<usize> {
        self.first_window_frame
    }

    pub(super) fn queries_mut(&mut self) -> (&mut Vec<f32>, &mut usize, usize) {
        (
            &mut self.spec.queries,
            &mut self.spec.points,
            self.spec.views,
        )
    }

    /// Sizes the track features for the current queries (before any window).
    pub(super) fn reset_track_features(&mut self) {
        let cfg = &self.model.config;
        let tf_len = cfg.corr_levels * cfg.support() * cfg.support() * cfg.latent_dim;
        let vn = self.spec.views * self.spec.points;
        debug_assert!(self.next == 0);
        self.track_feats = vec![0f32; vn * tf_len];
        self.have_feats = vec![false; vn];
    }

    pub(super) fn push(
        &mut self,
        frames: Vec<Vec<f32>>,
        cameras: Option<Vec<PinholeCamera>>,
        obs: &mut dyn Observer,
    ) -> Result<Vec<FrameOutput>> {
        let model = &*self.model;
        let t = self.pushed;
        let sp = &self.spec;
        let pyramids = model.encode_views(frames, sp, t, &mut self.enc, obs);
        self.held.push_back(HeldFrame { pyramids, cameras });
        self.pushed += 1;
        let mut out = Vec::new();
        while self.next * self.step() + self.window() <= self.pushed {
            self.first_window_frame.get_or_insert(t);
            self.run_window(None, obs)?;
            let final_until = self.next * self.step();
            while self.results_from < final_until {
                out.push(self.results.pop_front().expect("results of a run window"));
                self.results_from += 1;
            }
        }
        Ok(out)
    }

    pub(super) fn finish(&mut self, obs: &mut dyn Observer) -> Result<Vec<FrameOutput>> {
        let t_ = self.pushed;
        if t_ == 0 {
            return Err(crate::OnlineError::NoFrames.into());
        }
        let count = window_starts(t_, self.window()).len();
        while self.next < count {
            self.run_window(Some(t_), obs)?;
        }
        self.held.clear();
        self.results_from = t_;
        Ok(self.results.drain(..).collect())
    }

    /// Runs window `self.next`; `frames` is the video's length once known
    /// (frames past it repeat the last one), `None` while streaming (the
    /// window's frames are all pushed).
    fn run_window(&mut self, frames: Option<usize>, obs: &mut dyn Observer) -> Result<()> {
        let model = &*self.model;
        let cfg = &model.config;
        let (v_, n_) = (self.spec.views, self.spec.points);
        let s_ = cfg.window_len;
        let step = s_ / 2;
        let overlap = s_ - step;
        let stride = cfg.stride as f32;
        let tf_len = cfg.corr_levels * cfg.support() * cfg.support() * cfg.latent_dim;
        let w = self.next;
        let ind = w * step;
        let last = |f: usize| frames.map_or(f, |t| f.min(t - 1));
        // A query not reached by the end of the stream counts as the offline
        // "not queried" marker T (the offline input has no frame past T).
        let qframe: Vec<usize> = (0..v_ * n_)
            .map(|i| {
                let f = self.spec.queries[i * 3] as usize;
                frames.map_or(f, |t| f.min(t))
            })
            .collect();
        let qxy: Vec<[f32; 2]> = (0..v_ * n_)
            .map(|i| {
                [
                    self.spec.queries[i * 3 + 1] / stride,
                    self.spec.queries[i * 3 + 2] / stride,
                ]
            })
            .collect();
        // Every window from `ind` on reads frames >= ind only.
        while self.held_from < ind {
            self.held.pop_front();
            self.held_from += 1;
        }
        let held = &self.held;
        let held_from = self.held_from;
        let frame = |f: usize| -> Result<&HeldFrame> {
            f.checked_sub(held_from)
                .and_then(|i| held.get(i))
                .ok_or_else(|| {
                    Error::Input(format!(
                        "window {w} needs frame {f}, which is no longer held (frames {held_from}..{})",
                        held_from + held.len()
                    ))
                })
        };
        // Track features of queries that become active in this window (their
        // frame is at or after this window's start, so it is held).
        for i in 0..v_ * n_ {
            if !self.have_feats[i] && qframe[i] < ind + s_ {
                let f = last(qframe[i]);
                let [x, y] = qxy[i];
                model.track_features(
                    &frame(f)?.pyramids[i / n_],
                    x,
                    y,
                    &mut self.track_feats[i * tf_len..(i + 1) * tf_len],
                );
                self.have_feats[i] = true;
            }
        }
        // Window state: query positions with zero logits, or the previous
        // window's results for queries already tracked in the overlap.
        let mut coords = vec![0f32; v_ * s_ * n_ * 2];
        let mut vis = vec![0f32; v_ * s_ * n_];
        let mut conf = vec![0f32; v_ * s_ * n_];
        for v in 0..v_ {
            for s in 0..s_ {
                for n in 0..n_ {
                    let i = v * n_ + n;
                    let o = (v * s_ + s) * n_ + n;
                    if ind > 0 && qframe[i] < ind + overlap {
                        let f = ind + s.min(overlap - 1);
                        let r = &self.results[f - self.results_from];
                        let p = v * n_ + n;
                        coords[o * 2] = r.tracks[p * 2] / stride;
                        coords[o * 2 + 1] = r.tracks[p * 2 + 1] / stride;
                        vis[o] = r.vis_logits[p];
                        conf[o] = r.conf_logits[p];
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
        debug_assert!((0..v_ * n_).all(|i| self.have_feats[i] == (qframe[i] < ind + s_)));
        let window_frames: Vec<&HeldFrame> = (0..s_)
            .map(|s| frame(last(ind + s)))
            .collect::<Result<_>>()?;
        let pyrs: Vec<&FramePyramid> = (0..v_)
            .flat_map(|v| window_frames.iter().map(move |h| &h.pyramids[v]))
            .collect();
        let cams: Option<Vec<PinholeCamera>> = if cfg.uses_camera() {
            let mut c = Vec::with_capacity(s_ * v_);
            for h in &window_frames {
                match &h.cameras {
                    Some(hc) => c.extend_from_slice(hc),
                    None => return Err(Error::Input(
                        "this MV-TAP model uses the camera embedding: every frame needs cameras"
                            .into(),
                    )),
                }
            }
            Some(c)
        } else {
            None
        };
        let mut state = WindowState {
            coords: &mut coords,
            vis: &mut vis,
            conf: &mut conf,
        };
        let ctx = WindowContext {
            pyramids: &pyrs,
            track_feats: &self.track_feats,
            cameras: cams.as_deref(),
            views: v_,
            frames: s_,
            points: n_,
            index: w,
            first_view: 0,
            precision: self.spec.precision,
        };
        // The encoder's buffers are not needed while the window refines.
        self.enc = EncoderScratch::default();
        model.run_window(&ctx, &mut state, self.spec.iters, obs)?;
        // The window's results overwrite frames [ind, ind + S) up to T.
        let written = frames.map_or(s_, |t| s_.min(t - ind));
        for s in 0..written {
            let f = ind + s;
            if f - self.results_from == self.results.len() {
                self.results.push_back(FrameOutput::zeros(f, v_, n_));
            }
            let r = &mut self.results[f - self.results_from];
            for v in 0..v_ {
                for n in 0..n_ {
                    let o = (v * s_ + s) * n_ + n;
                    let p = v * n_ + n;
                    r.tracks[p * 2] = coords[o * 2] * stride;
                    r.tracks[p * 2 + 1] = coords[o * 2 + 1] * stride;
                    r.vis_logits[p] = vis[o];
                    r.conf_logits[p] = conf[o];
                }
            }
        }
        self.next += 1;
        // The next window starts `step` later: frames before it are done.
        while self.held_from < self.next * step && !self.held.is_empty() {
            self.held.pop_front();
            self.held_from += 1;
        }
        obs.progress(Progress::WindowDone {
            total: self.planned.unwrap_or(self.next),
        });
        if obs.cancelled() {
            return Err(Error::Cancelled);
        }
        Ok(())
    }
}

impl Model {
    /// MV-TAP: all views together, sliding windows (the stream fed the
    /// whole video, then finished).
    pub(super) fn forward_windows(
        &self,
        input: &ModelInput,
        obs: &mut dyn Observer,
    ) -> Result<ModelOutput> {
        let (v_, t_, n_) = (input.views, input.num_frames, input.num_points);
        let mut stream = WindowStream::new(
            ModelRef::Borrowed(self),
            StreamSpec {
                views: v_,
                height: input.height,
                width: input.width,
                queries: input.queries.to_vec(),
                points: n_,
                iters: input.iters,
                precision: input.precision,
            },
        );
        stream.planned = Some(window_starts(t_, self.config.window_len).len());
        let mut out = ModelOutput {
            tracks: vec![0f32; v_ * t_ * n_ * 2],
            vis_logits: vec![0f32; v_ * t_ * n_],
            conf_logits: vec![0f32; v_ * t_ * n_],
        };
        let mut write = |frames: Vec<FrameOutput>| {
            for r in frames {
                for v in 0..v_ {
                    let (src, dst) = (v * n_, (v * t_ + r.frame) * n_);
                    out.tracks[dst * 2..(dst + n_) * 2]
                        .copy_from_slice(&r.tracks[src * 2..(src + n_) * 2]);
                    out.vis_logits[dst..dst + n_].copy_from_slice(&r.vis_logits[src..src + n_]);
                    out.conf_logits[dst..dst + n_].copy_from_slice(&r.conf_logits[src..src + n_]);
                }
            }
        };
        let (h, w) = (input.height, input.width);
        for t in 0..t_ {
            let frames = (0..v_)
                .map(|v| {
                    let mut hwc = vec![0f32; h * w * 3];
                    input.frames.frame(v, t, &mut hwc)?;
                    Ok(hwc)
                })
                .collect::<Result<Vec<_>>>()?;
            let cams = input
                .cameras
                .map(|c| (0..v_).map(|v| c[v * t_ + t]).collect());
            write(stream.push(frames, cams, obs)?);
        }
        write(stream.finish(obs)?);
        Ok(out)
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
