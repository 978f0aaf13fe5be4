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
    let (v_n, t_n, n, h, w) = (s.views, s.frames, s.points, s.height, s.width);
    let idx = |v: usize, f: usize, p: usize| (v * t_n + f) * n + p;
    let r = inp.radius;
    let side = 2 * r + 1;
    let patch_at = |frame: &[f32], x: f32, y: f32, out: &mut Vec<f32>| {
        out.resize(side * side, 0.0);
        sample_patch(frame, h, w, x, y, r, out);
    };
    let pos = track_pos;
    let confident =
        |i: usize| inp.refined.visibility[i] * inp.refined.confidence[i] > inp.confident;
    // The noise Lucas-Kanade estimated for frame f of view v (0 when off,
    // which makes `ncc_with_noise` the plain NCC).
    let noise = |v: usize, f: usize| inp.evidence.noise[v * t_n + f];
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
                    let mut patch = Vec::new();
                    patch_at(&grey[v], q[1], q[2], &mut patch);
                    query_patch[v * n + p] = patch;
                }
            }
        }
    }
    let grids = NeighbourGrids::new(inp, &confident);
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
    let zbuf_r = ZBUF_RADIUS_256 * h.max(w) as f64 / 256.0;
    let mut feats = vec![[0.0f32; FEATURES]; v_n * t_n * n];
    let mut mask = vec![false; v_n * t_n * n];
    let mut patch = Vec::new();
    for f in 0..t_n {
        let grey = grey_frames_at(s, f)?;
        // Patches of the confident entries of this frame, per view.
        let mut conf_patch: Vec<Option<Vec<f32>>> = vec![None; v_n * n];
        for v in 0..v_n {
            for p in 0..n {
                let i = idx(v, f, p);
                if confident(i) && query_t[v * n + p] < t_n {
                    let u = pos(inp.refined, i);
                    let mut pt = Vec::new();
                    patch_at(&grey[v], u.x as f32, u.y as f32, &mut pt);
                    conf_patch[v * n + p] = Some(pt);
                }
            }
        }
        for v in 0..v_n {
            let cam = inp.cameras.at(v, f);
            // The sparse z-buffer of view v at frame f: confident points
            // with a 3D position, at their track position, with their depth.
            let zbuf: Vec<(usize, DVec2, f64)> = (0..n)
                .filter(|&q| confident(idx(v, f, q)))
                .filter_map(|q| {
                    let x: DVec3 = inp.placed[f * n + q].point()?;
                    let (_, d) = cam.project(x)?;
                    Some((q, pos(inp.refined, idx(v, f, q)), d))
                })
                .collect();
            for p in 0..n {
                let qt = query_t[v * n + p];
                if qt >= t_n || f == qt {
                    continue;
                }
                let i = idx(v, f, p);
                mask[i] = true;
                let e = inp.evidence;
                let fe = &mut feats[i];
                fe[0] = 1.0;
                fe[1] = inp.lk.visibility[i];
                fe[2] = confident(i) as u8 as f32;
                fe[3] = e.fb[i].min(FB_CAP).ln_1p();
                fe[4] = e.solved[i] as u8 as f32;
                fe[5] = if e.solved[i] { e.ncc_anchor[i] } else { 0.0 };
                let u = pos(inp.refined, i);
                patch_at(&grey[v], u.x as f32, u.y as f32, &mut patch);
                fe[6] = ncc_with_noise(&query_patch[v * n + p], &patch, noise(v, qt), noise(v, f));
                let (rc, inliers) =
                    robust_ncc(&query_patch[v * n + p], &patch, noise(v, qt), noise(v, f));
                fe[17] = rc;
                fe[18] = inliers;
                fe[7] = e.age[i].min(TIME_CAP_FRAMES).ln_1p();
                fe[16] = (f.abs_diff(qt) as f32).min(TIME_CAP_FRAMES).ln_1p();
                let inside =
                    u.x >= -0.5 && u.y >= -0.5 && u.x <= w as f64 - 0.5 && u.y <= h as f64 - 0.5;
                let point = inp.placed[f * n + p].point();
                let proj = point.and_then(|x| cam.project(x));
                fe[14] = (!inside || (point.is_some() && proj.is_none())) as u8 as f32;
                // Other views' confidence and appearance at this frame.
                let mut others = 0;
                let mut best = -1.0f32;
                for o in (0..v_n).filter(|&o| o != v) {
                    if let Some(pt) = &conf_patch[o * n + p] {
                        others += 1;
                        best = best.max(ncc_with_noise(pt, &patch, noise(o, f), noise(v, f)));
                    }
                }
                fe[10] = others as f32 / (v_n.max(2) - 1) as f32;
                fe[15] = best;
                // The points around where this one was last seen, for an
                // entry the triangulation does not trust: an occluder that
                // covers it covers them too, while a track Lucas-Kanade
                // lost alone leaves them seen. (Trusted entries keep their
                // own evidence: a lost neighbourhood does not hide them.)
                let a = last_seen[i];
                let near = if confident(i) {
                    Vec::new()
                } else {
                    let mut near = grids.nearest(inp, v, a, pos(inp.refined, idx(v, a, p)), p);
                    // A neighbour at its own query frame is seen by
                    // definition, not by evidence (queries at random
                    // frames would otherwise raise the share).
                    near.retain(|&q| query_t[v * n + q] != f);
                    near
                };
                if !near.is_empty() {
                    let seen = near.iter().filter(|&&q| confident(idx(v, f, q))).count();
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
    Ok((feats, mask))
}

/// The confidently seen points of every (view, frame), bucketed on a grid
/// of the neighbour radius, so a neighbour search costs the points near
/// it, not every point.
struct NeighbourGrids {
    radius: f64,
    /// `[V][T]` grids: cell -> points.
    cells: Vec<HashMap<(i64, i64), Vec<usize>>>,
}

impl NeighbourGrids {
    fn new(inp: &Inputs<'_>, confident: &dyn Fn(usize) -> bool) -> Self {
        let s = inp.scene;
        let (v_n, t_n, n) = (s.views, s.frames, s.points);
        let radius = neighbour_radius(s.height, s.width, s.points);
        let mut cells = vec![HashMap::new(); v_n * t_n];
        for (vf, grid) in cells.iter_mut().enumerate() {
            for q in 0..n {
                let i = vf * n + q;
                let u = track_pos(inp.refined, i);
                if confident(i) && u.is_finite() {
                    let cell = ((u.x / radius).floor() as i64, (u.y / radius).floor() as i64);
                    grid.entry(cell).or_insert_with(Vec::new).push(q);
                }
            }
        }
        Self { radius, cells }
    }

    /// Up to [`MAX_NEIGHBOURS`] points other than `p` confidently seen in
    /// `view` at `frame` within the radius of `centre`, nearest first.
    fn nearest(
        &self,
        inp: &Inputs<'_>,
        view: usize,
        frame: usize,
        centre: DVec2,
        p: usize,
    ) -> Vec<usize> {
        let (t_n, n) = (inp.scene.frames, inp.scene.points);
        let vf = view * t_n + frame;
        let (cx, cy) = (
            (centre.x / self.radius).floor() as i64,
            (centre.y / self.radius).floor() as i64,
        );
        let mut near: Vec<(f64, usize)> = Vec::new();
        for gy in cy - 1..=cy + 1 {
            for gx in cx - 1..=cx + 1 {
                for &q in self.cells[vf].get(&(gx, gy)).into_iter().flatten() {
                    let d = (track_pos(inp.refined, vf * n + q) - centre).length();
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
fn track_pos(tracks: &Tracks, i: usize) -> DVec2 {
    DVec2::new(tracks.tracks[2 * i] as f64, tracks.tracks[2 * i + 1] as f64)
}
