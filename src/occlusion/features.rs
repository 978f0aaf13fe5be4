//! The evidence the occlusion model reads, one feature vector per
//! (view, frame, point) entry: photometric (Lucas-Kanade's own checks and
//! appearance at the final position, against the query and against the
//! other views), geometric (agreement with the triangulated point, depth
//! order against the other tracked points: a sparse z-buffer), the
//! point's neighbours (whether the points around where it was last seen
//! are still seen: an occluder hides a region, a lost track is one point)
//! and the tracker's history (frames since the point was last seen).

use std::collections::HashMap;

use glam::{DVec2, DVec3};
use kernels::lk::sample_patch;

use crate::klt::appearance::{ncc_with_noise, robust_ncc};

use crate::error::Result;
use crate::geometry::refine::Placed;
use crate::geometry::SceneCameras;
use crate::klt::KltEvidence;
use crate::scene::{Scene, Tracks};

/// Number of features, the bias included (feature 0 is 1).
pub const FEATURES: usize = 21;

/// Names of the features, in order (for the fit's printout and docs/klt.md).
pub const FEATURE_NAMES: [&str; FEATURES] = [
    "bias",
    "lk_visible",
    "triangulated_confident",
    "log1p_fb",
    "lk_solved",
    "ncc_anchor",
    "ncc_query_final",
    "log1p_age",
    "has_3d",
    "log1p_reprojection_px",
    "other_views_confident",
    "zbuf_nearer_fraction",
    "zbuf_has_neighbours",
    "zbuf_closest_depth_gap",
    "out_of_frame",
    "ncc_other_views",
    "log1p_frames_from_query",
    "robust_ncc_query",
    "inlier_fraction_query",
    "neighbours_confident",
    "has_neighbours",
];

/// Image radius (pixels per 256 of the larger side) of the z-buffer's
/// neighbourhood.
const ZBUF_RADIUS_256: f64 = 10.0;
/// Radius of a point's neighbourhood, in mean point spacings (see
/// [`neighbour_radius`]).
pub const NEIGHBOUR_SPACINGS: f64 = 2.0;
/// Most neighbours per point (the nearest ones).
pub const MAX_NEIGHBOURS: usize = 8;
/// Relative depth margin for "nearer" in the z-buffer.
const ZBUF_MARGIN: f64 = 0.02;
/// Longest time offset in frames (since the query, since the anchor) the
/// time features read. The fitting scenes have 24 frames, so the fitted
/// model never saw a longer offset, and extrapolating its trend in time
/// called visible points of longer videos hidden (48-frame development
/// scenes: OA 75.8 uncapped, 79.3 capped, against 74.4 for "always
/// visible"; docs/klt.md). Videos of up to 24 frames are unaffected.
pub const TIME_CAP_FRAMES: f32 = 23.0;
/// Largest forward-backward error and reprojection distance read (pixels).
const FB_CAP: f32 = 10.0;
const REPROJ_CAP: f64 = 50.0;

/// Everything the features are computed from.
#[derive(Debug, Clone, Copy)]
pub struct Inputs<'a> {
    /// The scene (video, queries, size).
    pub scene: &'a Scene<'a>,
    /// The scene's cameras.
    pub cameras: &'a SceneCameras,
    /// Lucas-Kanade's tracks before triangulation.
    pub lk: &'a Tracks,
    /// Lucas-Kanade's per-step measurements.
    pub evidence: &'a KltEvidence,
    /// The tracks after triangulation (positions are final).
    pub refined: &'a Tracks,
    /// The 3D position of each (frame, point), `[T][N]`.
    pub placed: &'a [Placed],
    /// Patch radius of the appearance checks (pixels).
    pub radius: usize,
    /// An entry is confidently visible when visibility x confidence
    /// exceeds this (the triangulation's [`RefineParams::confident`]).
    ///
    /// [`RefineParams::confident`]: crate::geometry::refine::RefineParams::confident
    pub confident: f32,
}

/// Grey level-0 frame `f` of every view, `[V][H][W]` in [0, 1]. Frames are
/// read one frame index at a time, so a streamed video is never held whole.
fn grey_frames_at(scene: &Scene<'_>, f: usize) -> Result<Vec<Vec<f32>>> {
    (0..scene.views)
        .map(|v| Ok(crate::klt::pyramid::grey(&scene.frame(v, f)?)))
        .collect()
}

/// Feature vectors `[V][T][N][FEATURES]` and a mask of the entries the
/// model decides (queried views, frames other than the query frame); an
/// error when a frame cannot be read.
pub fn compute(inp: &Inputs<'_>) -> Result<(Vec<[f32; FEATURES]>, Vec<bool>)> {
    let s = inp.scene;
    let (v_n, t_n, n) = (s.views, s.frames, s.points);
    let idx = |v: usize, f: usize, p: usize| (v * t_n + f) * n + p;
    let confident =
        |i: usize| inp.refined.visibility[i] * inp.refined.confidence[i] > inp.confident;
    // Query patches and query frames.
    let mut query_patch = vec![Vec::new(); v_n * n];
    let mut query_t = vec![t_n; v_n * n];
    for v in 0..v_n {
        for p in 0..n {
            let qt = s.queries[(v * n + p) * 3].trunc().max(0.0) as usize;
            if qt < t_n {
                query_t[v * n + p] = qt;
            }
        }
    }
    // Query patches, reading each query frame once.
    let mut query_frames: Vec<usize> = query_t.iter().copied().filter(|&t| t < t_n).collect();
    query_frames.sort_unstable();
    query_frames.dedup();
    for &qf in &query_frames {
        let grey = grey_frames_at(s, qf)?;
        for v in 0..v_n {
            for p in 0..n {
                if query_t[v * n + p] == qf {
                    let q = &s.queries[(v * n + p) * 3..][..3];
                    query_patch[v * n + p] =
                        query_patch_at(&grey[v], s.height, s.width, inp.radius, q);
                }
            }
        }
    }
    // The noise of each query's frame (0 when not queried).
    let query_noise: Vec<f32> = (0..v_n * n)
        .map(|i| {
            let qt = query_t[i];
            if qt < t_n {
                inp.evidence.noise[(i / n) * t_n + qt]
            } else {
                0.0
            }
        })
        .collect();
    let grids = NeighbourGrids::new(inp.refined, s.height, s.width, &confident);
    // The frame each entry was last confidently seen at, walking from the
    // query towards it (the query frame itself at worst), `[V][T][N]`.
    let mut last_seen = vec![0usize; v_n * t_n * n];
    for v in 0..v_n {
        for p in 0..n {
            let qt = query_t[v * n + p];
            if qt >= t_n {
                continue;
            }
            for way in [(qt..t_n).collect::<Vec<_>>(), (0..=qt).rev().collect()] {
                let mut seen = qt;
                for f in way {
                    last_seen[idx(v, f, p)] = seen;
                    if confident(idx(v, f, p)) {
                        seen = f;
                    }
                }
            }
        }
    }
    let queries = QueryEvidence {
        query_t: &query_t,
        patches: &query_patch,
        noise: &query_noise,
        unqueried: t_n,
        causal: false,
    };
    let mut feats = vec![[0.0f32; FEATURES]; v_n * t_n * n];
    let mut mask = vec![false; v_n * t_n * n];
    for f in 0..t_n {
        let grey = grey_frames_at(s, f)?;
        let frame = FrameInputs {
            frame: f,
            slot: f,
            height: s.height,
            width: s.width,
            cameras: inp.cameras,
            lk: inp.lk,
            evidence: inp.evidence,
            refined: inp.refined,
            placed: inp.placed,
            radius: inp.radius,
            confident: inp.confident,
            grey: &grey,
        };
        let near = |v: usize, p: usize| {
            let a = last_seen[idx(v, f, p)];
            grids.nearest(inp.refined, v, a, track_pos(inp.refined, idx(v, a, p)), p)
        };
        frame_features(&frame, &queries, &near, &mut feats, &mut mask);
    }
    Ok((feats, mask))
}

/// The query patch of `q` (t, x, y) in the grey frame `grey` (level 0).
pub(crate) fn query_patch_at(
    grey: &[f32],
    height: usize,
    width: usize,
    radius: usize,
    q: &[f32],
) -> Vec<f32> {
    let side = 2 * radius + 1;
    let mut patch = vec![0.0; side * side];
    sample_patch(grey, height, width, q[1], q[2], radius, &mut patch);
    patch
}

/// What the features read of every query, `[V][N]`.
pub(crate) struct QueryEvidence<'a> {
    /// Query frames (`unqueried` or more: not queried).
    pub query_t: &'a [usize],
    /// Query patches (empty until the query frame has been seen).
    pub patches: &'a [Vec<f32>],
    /// Noise of each query's frame.
    pub noise: &'a [f32],
    /// A query frame at or past this means "not queried".
    pub unqueried: usize,
    /// Online: frames before a query's frame are not tracked (no backward
    /// pass), so the model decides nothing there.
    pub causal: bool,
}

/// One frame's inputs: the arrays hold the frame at index `slot` (the
/// whole clip offline, the current frame alone online).
pub(crate) struct FrameInputs<'a> {
    /// The frame's index in the video (or stream).
    pub frame: usize,
    /// The frame's index in `lk`, `evidence`, `refined`, `placed`, `cameras`.
    pub slot: usize,
    /// Frame height in pixels.
    pub height: usize,
    /// Frame width in pixels.
    pub width: usize,
    /// The cameras.
    pub cameras: &'a SceneCameras,
    /// Lucas-Kanade's tracks before triangulation.
    pub lk: &'a Tracks,
    /// Lucas-Kanade's per-step measurements.
    pub evidence: &'a KltEvidence,
    /// The tracks after triangulation.
    pub refined: &'a Tracks,
    /// 3D positions `[slots][N]`.
    pub placed: &'a [Placed],
    /// Patch radius of the appearance checks (pixels).
    pub radius: usize,
    /// The confident threshold (see [`Inputs::confident`]).
    pub confident: f32,
    /// `[V]` grey level-0 images of the frame.
    pub grey: &'a [Vec<f32>],
}

/// The feature vectors and mask of one frame's entries (written at the
/// entries' indices in `feats` and `mask`, laid out like `inp.refined`).
/// `near(v, p)` gives the confidently seen neighbours of point `p` in view
/// `v` at the frame it was last seen (see [`compute`]); it is asked only
/// for entries the triangulation does not trust.
pub(crate) fn frame_features(
    inp: &FrameInputs<'_>,
    queries: &QueryEvidence<'_>,
    near: &dyn Fn(usize, usize) -> Vec<usize>,
    feats: &mut [[f32; FEATURES]],
    mask: &mut [bool],
) {
    let (v_n, n, h, w) = (inp.refined.views, inp.refined.points, inp.height, inp.width);
    let (f, slot) = (inp.frame, inp.slot);
    let t_slots = inp.refined.frames;
    let idx = |v: usize, p: usize| (v * t_slots + slot) * n + p;
    let r = inp.radius;
    let side = 2 * r + 1;
    let patch_at = |frame: &[f32], x: f32, y: f32, out: &mut Vec<f32>| {
        out.resize(side * side, 0.0);
        sample_patch(frame, h, w, x, y, r, out);
    };
    let pos = track_pos;
    let confident =
        |i: usize| inp.refined.visibility[i] * inp.refined.confidence[i] > inp.confident;
    let query_t = queries.query_t;
    // Whether point p of view v is tracked at this frame.
    let tracked = |v: usize, p: usize| {
        let qt = query_t[v * n + p];
        qt < queries.unqueried && (!queries.causal || qt <= f)
    };
    // The noise Lucas-Kanade estimated for this frame of view v (0 when
    // off, which makes `ncc_with_noise` the plain NCC).
    let noise = |v: usize| inp.evidence.noise[v * t_slots + slot];
    let zbuf_r = ZBUF_RADIUS_256 * h.max(w) as f64 / 256.0;
    let mut patch = Vec::new();
    let grey = inp.grey;
    // Patches of the confident entries of this frame, per view.
    let mut conf_patch: Vec<Option<Vec<f32>>> = vec![None; v_n * n];
    for v in 0..v_n {
        for p in 0..n {
            let i = idx(v, p);
            if confident(i) && tracked(v, p) {
                let u = pos(inp.refined, i);
                let mut pt = Vec::new();
                patch_at(&grey[v], u.x as f32, u.y as f32, &mut pt);
                conf_patch[v * n + p] = Some(pt);
            }
        }
    }
    for v in 0..v_n {
        let cam = inp.cameras.at(v, slot);
        // The sparse z-buffer of view v at this frame: confident points
        // with a 3D position, at their track position, with their depth.
        let zbuf: Vec<(usize, DVec2, f64)> = (0..n)
            .filter(|&q| confident(idx(v, q)))
            .filter_map(|q| {
                let x: DVec3 = inp.placed[slot * n + q].point()?;
                let (_, d) = cam.project(x)?;
                Some((q, pos(inp.refined, idx(v, q)), d))
            })
            .collect();
        for p in 0..n {
            let qt = query_t[v * n + p];
            if !tracked(v, p) || f == qt {
                continue;
            }
            let i = idx(v, p);
            mask[i] = true;
            let e = inp.evidence;
            let qn = queries.noise[v * n + p];
            let qp = &queries.patches[v * n + p];
            let fe = &mut feats[i];
            fe[0] = 1.0;
            fe[1] = inp.lk.visibility[i];
            fe[2] = confident(i) as u8 as f32;
            fe[3] = e.fb[i].min(FB_CAP).ln_1p();
            fe[4] = e.solved[i] as u8 as f32;
            fe[5] = if e.solved[i] { e.ncc_anchor[i] } else { 0.0 };
            let u = pos(inp.refined, i);
            patch_at(&grey[v], u.x as f32, u.y as f32, &mut patch);
            fe[6] = ncc_with_noise(qp, &patch, qn, noise(v));
            let (rc, inliers) = robust_ncc(qp, &patch, qn, noise(v));
            fe[17] = rc;
            fe[18] = inliers;
            fe[7] = e.age[i].min(TIME_CAP_FRAMES).ln_1p();
            fe[16] = (f.abs_diff(qt) as f32).min(TIME_CAP_FRAMES).ln_1p();
            let inside =
                u.x >= -0.5 && u.y >= -0.5 && u.x <= w as f64 - 0.5 && u.y <= h as f64 - 0.5;
            let point = inp.placed[slot * n + p].point();
            let proj = point.and_then(|x| cam.project(x));
            fe[14] = (!inside || (point.is_some() && proj.is_none())) as u8 as f32;
            // Other views' confidence and appearance at this frame.
            let mut others = 0;
            let mut best = -1.0f32;
            for o in (0..v_n).filter(|&o| o != v) {
                if let Some(pt) = &conf_patch[o * n + p] {
                    others += 1;
                    best = best.max(ncc_with_noise(pt, &patch, noise(o), noise(v)));
                }
            }
            fe[10] = others as f32 / (v_n.max(2) - 1) as f32;
            fe[15] = best;
            // The points around where this one was last seen, for an
            // entry the triangulation does not trust: an occluder that
            // covers it covers them too, while a track Lucas-Kanade
            // lost alone leaves them seen. (Trusted entries keep their
            // own evidence: a lost neighbourhood does not hide them.)
            let near = if confident(i) {
                Vec::new()
            } else {
                let mut near = near(v, p);
                // A neighbour at its own query frame is seen by
                // definition, not by evidence (queries at random
                // frames would otherwise raise the share).
                near.retain(|&q| query_t[v * n + q] != f);
                near
            };
            if !near.is_empty() {
                let seen = near.iter().filter(|&&q| confident(idx(v, q))).count();
                fe[19] = seen as f32 / near.len() as f32;
                fe[20] = 1.0;
            }
            let Some((uv, depth)) = proj else {
                continue;
            };
            fe[8] = 1.0;
            let own = pos(inp.lk, i);
            fe[9] = ((own - uv).length().min(REPROJ_CAP) as f32).ln_1p();
            let (mut near, mut nearer, mut closest) = (0usize, 0usize, None::<(f64, f64)>);
            for &(q, uq, dq) in &zbuf {
                if q == p {
                    continue;
                }
                let dist = (uq - u).length();
                if dist > zbuf_r {
                    continue;
                }
                near += 1;
                let gap = (depth - dq) / depth;
                nearer += (gap > ZBUF_MARGIN) as usize;
                if closest.is_none_or(|(cd, _)| dist < cd) {
                    closest = Some((dist, gap));
                }
            }
            if near > 0 {
                fe[11] = nearer as f32 / near as f32;
                fe[12] = 1.0;
                fe[13] = (closest.map_or(0.0, |(_, g)| g).clamp(-0.3, 0.3) / 0.3) as f32;
            }
        }
    }
}

/// The confidently seen points of every (view, frame), bucketed on a grid
/// of the neighbour radius, so a neighbour search costs the points near
/// it, not every point.
pub(crate) struct NeighbourGrids {
    radius: f64,
    /// `[V][T]` grids: cell -> points.
    cells: Vec<HashMap<(i64, i64), Vec<usize>>>,
}

impl NeighbourGrids {
    /// The grids of every (view, frame) of `refined` (`height` x `width`
    /// frames), of the entries `confident` accepts.
    pub(crate) fn new(
        refined: &Tracks,
        height: usize,
        width: usize,
        confident: &dyn Fn(usize) -> bool,
    ) -> Self {
        let (v_n, t_n, n) = (refined.views, refined.frames, refined.points);
        let radius = neighbour_radius(height, width, n);
        let mut cells = vec![HashMap::new(); v_n * t_n];
        for (vf, grid) in cells.iter_mut().enumerate() {
            for q in 0..n {
                let i = vf * n + q;
                let u = track_pos(refined, i);
                if confident(i) && u.is_finite() {
                    let cell = ((u.x / radius).floor() as i64, (u.y / radius).floor() as i64);
                    grid.entry(cell).or_insert_with(Vec::new).push(q);
                }
            }
        }
        Self { radius, cells }
    }

    /// Up to [`MAX_NEIGHBOURS`] points other than `p` confidently seen in
    /// `view` at frame `slot` of `refined` within the radius of `centre`,
    /// nearest first.
    pub(crate) fn nearest(
        &self,
        refined: &Tracks,
        view: usize,
        slot: usize,
        centre: DVec2,
        p: usize,
    ) -> Vec<usize> {
        let (t_n, n) = (refined.frames, refined.points);
        let vf = view * t_n + slot;
        let (cx, cy) = (
            (centre.x / self.radius).floor() as i64,
            (centre.y / self.radius).floor() as i64,
        );
        let mut near: Vec<(f64, usize)> = Vec::new();
        for gy in cy - 1..=cy + 1 {
            for gx in cx - 1..=cx + 1 {
                for &q in self.cells[vf].get(&(gx, gy)).into_iter().flatten() {
                    let d = (track_pos(refined, vf * n + q) - centre).length();
                    if q != p && d <= self.radius {
                        near.push((d, q));
                    }
                }
            }
        }
        near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        near.iter().take(MAX_NEIGHBOURS).map(|&(_, q)| q).collect()
    }
}

/// The neighbour radius in pixels: [`NEIGHBOUR_SPACINGS`] times the mean
/// spacing of `points` spread over an `height` x `width` frame, so sparse
/// and dense queries find as many neighbours (32 pixels for 256 points in
/// 256 x 256, the fitting scenes' density).
pub fn neighbour_radius(height: usize, width: usize, points: usize) -> f64 {
    NEIGHBOUR_SPACINGS * ((height * width) as f64 / points.max(1) as f64).sqrt()
}

/// Entry `i`'s (x, y) in `tracks` (pixels).
pub(crate) fn track_pos(tracks: &Tracks, i: usize) -> DVec2 {
    DVec2::new(tracks.tracks[2 * i] as f64, tracks.tracks[2 * i + 1] as f64)
}
