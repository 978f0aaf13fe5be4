//! What CoTracker's predictor (`CoTrackerPredictor`) does around the
//! model, as wrappers over any [`PointTracker`]:
//!
//! * [`SupportGrid`]: adds a grid of helper points on frame 0 that are
//!   tracked with the queries (in the learned models they share the
//!   attention, which steadies sparse queries) and dropped from the
//!   output. Upstream adds a 6x6 grid whenever explicit queries are given
//!   (not with `grid_size`), placed by `get_points_on_a_grid` at the model
//!   resolution. mvtap places it on the frame as given
//!   ([`crate::io::grid::grid_points`]),
//!   and in each view separately: view v's helpers are queried in view v
//!   only (the same pixel in two views is not one scene point), so V views
//!   add V * size^2 points.
//! * [`Backward`]: also tracks the time-reversed video (query frame t
//!   becomes T-1-t) and, as upstream's `_compute_backward_tracks` merges,
//!   takes the reversed run's tracks, visibility (and here confidence) at
//!   every frame before the query frame, so those frames get real tracks
//!   instead of the model's guesses. In a view where a point is not
//!   queried, the point's earliest query frame over the views is used.
//!
//! Upstream wraps the grid outside the backward pass (the helpers are in
//! both runs); `SupportGrid { inner: Backward { .. } }` does the same.
//! mvtap's defaults are neither (no grid, forward only): the golden
//! fixtures and the MV-TAP evaluation protocol run the model on the
//! queries alone, the grid costs V * 36 points and the backward pass
//! doubles the run time; turn them on with `--support-grid 6
//! --backward` to match CoTracker's predictor. Upstream also overwrites
//! each query frame's prediction with the query point and thresholds
//! visibility at 0.9; mvtap does neither (its outputs stay raw).

use std::borrow::Cow;
use std::sync::Arc;

use crate::error::Result;
use crate::io::frames::{TimeReversed, Video};
use crate::io::grid::grid_queries;
use crate::model::Observer;
use crate::scene::{OwnedScene, Scene, Tracks};

use super::{PointTracker, TrackOptions};

/// The size of CoTracker's predictor's support grid (6x6).
pub const COTRACKER_SUPPORT_GRID: usize = 6;

/// `inner` with a `size` x `size` grid of helper points on frame 0 of each
/// view, dropped from the output (see the module doc). `size` 0: `inner`
/// as it is.
#[derive(Debug, Clone, Default)]
pub struct SupportGrid<T> {
    /// The tracker run on queries plus helpers.
    pub inner: T,
    /// Grid side; 0 adds none.
    pub size: usize,
}

impl<T: PointTracker> PointTracker for SupportGrid<T> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn track(
        &self,
        scene: &Scene<'_>,
        options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks> {
        if self.size == 0 {
            return self.inner.track(scene, options, observer);
        }
        scene.validate()?;
        let (v, t, n) = (scene.views, scene.frames, scene.points);
        let helpers = grid_queries(self.size, v, t, 0, scene.height, scene.width);
        let m = helpers.len() / (3 * v);
        let mut queries = Vec::with_capacity(v * (n + m) * 3);
        for view in 0..v {
            queries.extend_from_slice(&scene.queries[view * n * 3..(view + 1) * n * 3]);
            queries.extend_from_slice(&helpers[view * m * 3..(view + 1) * m * 3]);
        }
        let mut with_grid = scene.borrowed();
        with_grid.queries = queries;
        with_grid.points = n + m;
        let all = self.inner.track(&with_grid, options, observer)?;
        Ok(keep_points(&all, n))
    }
}

/// The first `n` points of `tracks`.
fn keep_points(tracks: &Tracks, n: usize) -> Tracks {
    let (v, t, all) = (tracks.views, tracks.frames, tracks.points);
    let mut out = Tracks {
        tracks: Vec::with_capacity(v * t * n * 2),
        visibility: Vec::with_capacity(v * t * n),
        confidence: Vec::with_capacity(v * t * n),
        views: v,
        frames: t,
        points: n,
    };
    for row in 0..v * t {
        out.tracks
            .extend_from_slice(&tracks.tracks[row * all * 2..(row * all + n) * 2]);
        out.visibility
            .extend_from_slice(&tracks.visibility[row * all..row * all + n]);
        out.confidence
            .extend_from_slice(&tracks.confidence[row * all..row * all + n]);
    }
    out
}

/// `inner` run forward and on the time-reversed video, merged so that the
/// frames before each query frame come from the reversed run (see the
/// module doc).
#[derive(Debug, Clone, Default)]
pub struct Backward<T> {
    /// The tracker run both ways.
    pub inner: T,
}

impl<T: PointTracker> PointTracker for Backward<T> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn track(
        &self,
        scene: &Scene<'_>,
        options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks> {
        scene.validate()?;
        let start = merge_frames(scene);
        let mut tracks = self.inner.track(scene, options, observer)?;
        if start.iter().all(|&s| s == 0) {
            // Every point is queried at frame 0: nothing lies before it.
            return Ok(tracks);
        }
        let reversed = time_reversed(scene);
        let back = self.inner.track(&reversed, options, observer)?;
        let (v, t, n) = (scene.views, scene.frames, scene.points);
        for view in 0..v {
            for p in 0..n {
                for f in 0..start[view * n + p] {
                    let (dst, src) = (tracks.index(view, f, p), back.index(view, t - 1 - f, p));
                    tracks.tracks[dst * 2] = back.tracks[src * 2];
                    tracks.tracks[dst * 2 + 1] = back.tracks[src * 2 + 1];
                    tracks.visibility[dst] = back.visibility[src];
                    tracks.confidence[dst] = back.confidence[src];
                }
            }
        }
        Ok(tracks)
    }
}

/// `[V][N]`: the frames before which the reversed run's tracks are taken:
/// the query frame where the point is queried in the view, else the
/// point's earliest query frame over the views (0 when it has none).
fn merge_frames(scene: &Scene<'_>) -> Vec<usize> {
    let (v, t, n) = (scene.views, scene.frames, scene.points);
    let frame = |view: usize, p: usize| (scene.queries[(view * n + p) * 3].trunc() as usize).min(t);
    let mut out = vec![0; v * n];
    for p in 0..n {
        let earliest = (0..v).map(|view| frame(view, p)).min().unwrap_or(t);
        for view in 0..v {
            let f = frame(view, p);
            // A point queried nowhere keeps the forward run's output.
            out[view * n + p] = if f < t {
                f
            } else if earliest < t {
                earliest
            } else {
                0
            };
        }
    }
    out
}

/// The scene played backwards: frame f of the result is frame T-1-f, with
/// its cameras; a query at frame t moves to T-1-t ("not queried" stays T).
/// An in-memory video is copied in reverse; a streamed one is wrapped
/// ([`TimeReversed`]: frames still read on demand, nothing copied).
pub fn time_reversed(scene: &Scene<'_>) -> OwnedScene {
    let (v, t) = (scene.views, scene.frames);
    let video = match &scene.video {
        Video::Memory(bytes) => {
            let n = scene.height * scene.width * 3;
            let mut out = Vec::with_capacity(bytes.len());
            for view in 0..v {
                for f in (0..t).rev() {
                    out.extend_from_slice(&bytes[(view * t + f) * n..][..n]);
                }
            }
            Video::Memory(Cow::Owned(out))
        }
        Video::Stream(s) => Video::Stream(Arc::new(TimeReversed(Arc::clone(s)))),
    };
    let reverse = |a: &Option<Vec<f32>>, per: usize| {
        a.as_ref().map(|a| {
            let mut out = Vec::with_capacity(a.len());
            for view in 0..v {
                for f in (0..t).rev() {
                    out.extend_from_slice(&a[(view * t + f) * per..][..per]);
                }
            }
            out
        })
    };
    let mut queries = scene.queries.clone();
    for q in queries.chunks_exact_mut(3) {
        let f = q[0].trunc() as usize;
        if f < t {
            q[0] = (t - 1 - f) as f32;
        }
    }
    Scene {
        video,
        queries,
        intrinsics: reverse(&scene.intrinsics, 9),
        extrinsics: reverse(&scene.extrinsics, 16),
        distortion: reverse(&scene.distortion, 5),
        ..scene.borrowed()
    }
    .into_owned()
}
