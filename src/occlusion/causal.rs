//! The occlusion stage of the weight-free tracker one frame at a time (the
//! online tracker): [`track_with_occlusion`](super::track_with_occlusion)'s
//! steps restricted to what a frame and the frames before it give.
//!
//! Per frame: triangulation of the frame's Lucas-Kanade tracks
//! ([`refine_with_points`] on the frame alone, so the temporal
//! propagation, which reads other frames, finds nothing), the features of
//! [`frame_features`], the hidden Markov model's forward pass
//! ([`super::hmm::ForwardFilter`]) instead of forward-backward smoothing,
//! the same calibration, the second triangulation, and hidden entries
//! moved onto the point's trajectory fitted to its last
//! `half_window + 1` frames ([`crate::geometry::trajectory::TrajectoryParams`]) (extrapolated to the
//! current one; offline the fit also reads later frames).
//!
//! State, all bounded by the points and views: each query's patch and
//! noise, each (view, point)'s filter and neighbours where it was last
//! seen, and each point's 3D samples of the fit's window.

use std::collections::VecDeque;

use glam::DVec3;

use super::features::{
    frame_features, query_patch_at, track_pos, FrameInputs, NeighbourGrids, QueryEvidence, FEATURES,
};
use super::hmm::ForwardFilter;
use super::{retriangulate, OcclusionModel};
use crate::error::Result;
use crate::geometry::refine::{refine_with_points, RefineParams};
use crate::geometry::trajectory::{
    reproject_hidden, smooth_trajectory, trajectory_sample, HiddenParams,
};
use crate::geometry::SceneCameras;
use crate::klt::KltEvidence;
use crate::scene::Tracks;

/// The occlusion stage's state between frames (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct CausalOcclusion {
    model: OcclusionModel,
    refine: RefineParams,
    hidden: HiddenParams,
    radius: usize,
    views: usize,
    height: usize,
    width: usize,
    /// Points N per view.
    points: usize,
    /// `[V][N]` query frames.
    query_t: Vec<usize>,
    /// `[V][N]` query patches (empty before the query frame).
    query_patch: Vec<Vec<f32>>,
    /// `[V][N]` noise of each query's frame.
    query_noise: Vec<f32>,
    /// `[V][N]` the smoothing's causal filter.
    filters: Vec<ForwardFilter>,
    /// `[V][N]` the confidently seen neighbours where the point was last seen.
    near: Vec<Vec<usize>>,
    /// `[N]` the point's trajectory samples of the last frames (oldest first).
    samples: Vec<VecDeque<Option<(DVec3, f64)>>>,
    /// `[N]` the point's last fitted position (held where the window has
    /// no sample, as offline the fit's last position is held).
    held: Vec<Option<DVec3>>,
}

impl CausalOcclusion {
    /// The stage for `views` views of `height` x `width` frames, `[V][N]`
    /// queries (t, x, y), Lucas-Kanade's patch radius `radius`.
    pub(crate) fn new(
        model: &OcclusionModel,
        refine: &RefineParams,
        radius: usize,
        (views, height, width): (usize, usize, usize),
        points: usize,
        queries: &[f32],
    ) -> Result<Self> {
        model.validate()?;
        refine.validate()?;
        refine.check_views(views)?;
        let mut s = Self {
            model: model.clone(),
            refine: *refine,
            hidden: HiddenParams {
                confident: refine.confident,
                ..HiddenParams::default()
            },
            radius,
            views,
            height,
            width,
            points: 0,
            query_t: Vec::new(),
            query_patch: Vec::new(),
            query_noise: Vec::new(),
            filters: Vec::new(),
            near: Vec::new(),
            samples: Vec::new(),
            held: Vec::new(),
        };
        s.add_queries(queries, points);
        Ok(s)
    }

    /// Adds `[V][M][3]` queries after every view's existing ones.
    pub(crate) fn add_queries(&mut self, queries: &[f32], added: usize) {
        let (v, n) = (self.views, self.points);
        let filter = self.model.forward_filter();
        let qt = |k: usize| queries[3 * k].trunc().max(0.0) as usize;
        self.query_t = regroup(std::mem::take(&mut self.query_t), v, n, added, qt);
        self.query_patch = regroup(std::mem::take(&mut self.query_patch), v, n, added, |_| {
            Vec::new()
        });
        self.query_noise = regroup(std::mem::take(&mut self.query_noise), v, n, added, |_| 0.0);
        self.filters = regroup(std::mem::take(&mut self.filters), v, n, added, |_| filter);
        self.near = regroup(std::mem::take(&mut self.near), v, n, added, |_| Vec::new());
        let window = self.window();
        self.samples
            .extend((0..added).map(|_| VecDeque::with_capacity(window)));
        self.held.extend((0..added).map(|_| None));
        self.points = n + added;
    }

    /// Frames of the trajectory fit's window.
    fn window(&self) -> usize {
        self.hidden.trajectory.half_window + 1
    }

    /// The final tracks of frame `f` from its Lucas-Kanade tracks `lk` and
    /// measurements `evidence` (`(V, 1, N)`), its `[V]` grey images and its
    /// cameras (`V` x 1); `queries` are the `[V][N]` (t, x, y) queries.
    pub(crate) fn frame(
        &mut self,
        f: usize,
        queries: &[f32],
        lk: &Tracks,
        evidence: &KltEvidence,
        grey: &[&[f32]],
        cameras: &SceneCameras,
    ) -> Result<Tracks> {
        let (v_n, n, h, w) = (self.views, self.points, self.height, self.width);
        let mut refined = lk.clone();
        let (_, placed) = refine_with_points(&mut refined, cameras, w, h, 0..1, &self.refine)?;
        pin_frame(&mut refined, queries, f);
        for i in 0..v_n * n {
            if self.query_t[i] == f {
                let q = &queries[3 * i..3 * i + 3];
                self.query_patch[i] = query_patch_at(grey[i / n], h, w, self.radius, q);
                self.query_noise[i] = evidence.noise[i / n];
            }
        }
        let grey_frames: Vec<Vec<f32>> = grey.iter().map(|g| g.to_vec()).collect();
        let inputs = FrameInputs {
            frame: f,
            slot: 0,
            height: h,
            width: w,
            cameras,
            lk,
            evidence,
            refined: &refined,
            placed: &placed,
            radius: self.radius,
            confident: self.refine.confident,
            grey: &grey_frames,
        };
        let queries_now = QueryEvidence {
            query_t: &self.query_t,
            patches: &self.query_patch,
            noise: &self.query_noise,
            unqueried: usize::MAX,
            causal: true,
        };
        let mut feats = vec![[0.0f32; FEATURES]; v_n * n];
        let mut mask = vec![false; v_n * n];
        let near = |v: usize, p: usize| self.near[v * n + p].clone();
        frame_features(&inputs, &queries_now, &near, &mut feats, &mut mask);
        let mut out = refined.clone();
        for i in 0..v_n * n {
            if self.query_t[i] == f {
                // The query frame: seen by definition (pinned).
                self.filters[i].update(1.0, true);
            } else if mask[i] {
                let p = self.model.frame_probability(&feats[i]);
                let s = self.filters[i].update(p, false);
                out.visibility[i] = self.model.calibrated(s) as f32;
                out.confidence[i] = 1.0;
            }
        }
        self.remember_neighbours(f, &refined);
        let placed = retriangulate(&mut out, cameras, w, h, &self.refine)?;
        let fitted: Vec<Option<DVec3>> = (0..n).map(|p| self.fit(p, placed[p])).collect();
        reproject_hidden(&mut out, cameras, &fitted, self.hidden.confident);
        pin_frame(&mut out, queries, f);
        Ok(out)
    }

    /// After frame `f`: each tracked entry seen confidently there (or at
    /// its query frame) keeps its neighbours of this frame, for the frames
    /// where it is not seen (the offline `last_seen` walk, forwards).
    fn remember_neighbours(&mut self, f: usize, refined: &Tracks) {
        let (v_n, n) = (self.views, self.points);
        let threshold = self.refine.confident;
        let confident = |i: usize| refined.visibility[i] * refined.confidence[i] > threshold;
        let grids = NeighbourGrids::new(refined, self.height, self.width, &confident);
        for i in 0..v_n * n {
            let qt = self.query_t[i];
            if qt > f || !(qt == f || confident(i)) {
                continue;
            }
            let (v, p) = (i / n, i % n);
            self.near[i] = grids.nearest(refined, v, 0, track_pos(refined, i), p);
        }
    }

    /// Point `p`'s fitted position at the current frame from its samples
    /// of the window, this frame's `placed` included.
    fn fit(&mut self, p: usize, placed: crate::geometry::refine::Placed) -> Option<DVec3> {
        let window = self.window();
        let samples = &mut self.samples[p];
        if samples.len() == window {
            samples.pop_front();
        }
        samples.push_back(trajectory_sample(placed, &self.hidden));
        let known: Vec<Option<(DVec3, f64)>> = samples.iter().copied().collect();
        let fitted = smooth_trajectory(&known, &self.hidden.trajectory);
        // Beyond the fitted span the last fitted position is held (the
        // offline bridge beyond the last sample).
        let last = fitted.iter().rev().find_map(|x| *x);
        if let Some(x) = fitted.last().copied().flatten().or(last) {
            self.held[p] = Some(x);
        }
        if self.hidden.bridge {
            self.held[p]
        } else {
            fitted.last().copied().flatten()
        }
    }

    /// Trajectory samples held (for the memory check: at most the window
    /// per point).
    #[cfg(test)]
    pub(crate) fn samples_held(&self) -> usize {
        self.samples.iter().map(|s| s.len()).sum()
    }
}

/// `[V][N]` values `old` with `added` new ones after each view's
/// (`new(view * added + k)`).
fn regroup<T>(
    old: Vec<T>,
    views: usize,
    n: usize,
    added: usize,
    new: impl Fn(usize) -> T,
) -> Vec<T> {
    let mut out = Vec::with_capacity(views * (n + added));
    let mut old = old.into_iter();
    for view in 0..views {
        out.extend(old.by_ref().take(n));
        out.extend((0..added).map(|k| new(view * added + k)));
    }
    out
}

/// Puts the queries of frame `f` on their query positions in the one-frame
/// `tracks` (as [`Tracks::pin_queries`] does on a clip).
pub(crate) fn pin_frame(tracks: &mut Tracks, queries: &[f32], f: usize) {
    for (i, q) in queries.chunks_exact(3).enumerate() {
        if q[0] >= 0.0 && q[0].trunc() as usize == f {
            tracks.tracks[2 * i] = q[1];
            tracks.tracks[2 * i + 1] = q[2];
            tracks.visibility[i] = 1.0;
            tracks.confidence[i] = 1.0;
        }
    }
}
