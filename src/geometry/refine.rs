//! Multi-view refinement of tracks by triangulation (the paper's
//! "w/ Tri." baseline).
//!
//! Per frame and point, the views where the point is *confidently visible*
//! (`visibility * confidence > `[`RefineParams::confident`]) are
//! triangulated by DLT with RANSAC over views
//! ([`triangulate_ransac`]). With at least `min_views` inliers the 3D point
//! is reprojected into every view and
//! * inlier views keep their own (sub-pixel) estimate and become confident;
//! * outlier views (visible, but disagreeing with the other views by more
//!   than the threshold) take the reprojection and are marked occluded;
//! * the other views (occluded or not queried) take the reprojection where
//!   it is in front of the camera, keeping their visibility: this is what
//!   raises the accuracy on occluded points.
//!
//! The refinement reads nothing but tracks and cameras, so it applies to
//! any tracker's output ([`refine_tracks`], the "final" mode). The
//! "window" mode ([`crate::tracker::KltWindowTriangulated`])
//! applies it during Lucas-Kanade tracking after each window of frames, and
//! the corrected positions re-seed the tracker.

use std::ops::Range;

use glam::{DQuat, DVec2, DVec3};

use super::triangulate::{triangulate_ransac, RansacParams};
use super::{PinholeCamera, SceneCameras};
use crate::error::{Error, Result};
use crate::scene::{Scene, Tracks};

/// A lone confident view whose estimate misses the propagated point by more
/// than this many RANSAC thresholds is treated as an outlier.
const OUTLIER_FACTOR: f64 = 4.0;

/// Settings of the multi-view refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineParams {
    /// RANSAC inlier threshold: reprojection error in pixels.
    pub threshold_px: f64,
    /// Least views agreeing on a 3D point (at least 2).
    pub min_views: usize,
    /// A view counts as confidently visible when `visibility * confidence`
    /// exceeds this (the MV-TAP evaluation's 0.6).
    pub confident: f32,
    /// Whether disagreeing visible views are marked occluded (else they
    /// only move to the reprojection).
    pub occlude_outliers: bool,
    /// Temporal completion: frames of a point that cannot be triangulated
    /// get a 3D position from its triangulated frames within `max_gap`
    /// frames (in the refined range) — along the ray of its one confident
    /// view at the depth interpolated in time, or, with no confident view,
    /// by linear interpolation of the 3D positions (nearest when on one
    /// side only) — which is reprojected into its non-confident views.
    /// 0 (the default) turns completion off: on the synthetic evaluation
    /// set it lowers delta_occ (interpolated object motion is worse than
    /// the tracker's own hold for static points).
    pub max_gap: usize,
    /// A non-confident entry within this many pixels of its reprojection
    /// keeps its own position (e.g. a held static point); farther ones move.
    pub keep_within: f64,
    /// Temporal propagation ("scene flow from neighbours"): a frame `t`
    /// where a point cannot be triangulated takes its 3D position at the
    /// nearest triangulated frame `t0`, moved by the motion of up to this
    /// many 3D neighbours (within [`RefineParams::neighbour_radius`] at
    /// `t0`) triangulated at both `t0` and `t` — a least-squares rigid fit
    /// with 3 or more neighbours, their median translation with fewer —
    /// and is reprojected into the point's non-confident views. 0 turns
    /// propagation off; where it finds no neighbours, temporal completion
    /// ([`RefineParams::max_gap`]) applies.
    pub neighbours: usize,
    /// Search radius of the propagation's neighbours, in world units.
    pub neighbour_radius: f64,
    /// Least inlier views of a triangulation used by the propagation (as
    /// a source or a neighbour); two views only check the epipolar line.
    pub propagate_min_views: usize,
    /// Rigidity test of the propagation's neighbours: a neighbour counts
    /// only when the point and it are both triangulated at another frame
    /// too and their distance there differs from the distance at the
    /// source frame by at most this (world units), i.e. they seem to move
    /// as one body. 0 turns the test off.
    pub rigidity_tol: f64,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            threshold_px: 4.0,
            min_views: 2,
            confident: 0.6,
            occlude_outliers: true,
            max_gap: 0,
            keep_within: 4.0,
            neighbours: 6,
            neighbour_radius: 1.5,
            propagate_min_views: 2,
            rigidity_tol: 0.1,
        }
    }
}

impl RefineParams {
    /// Checks the ranges; errors are [`Error::Input`].
    pub fn validate(&self) -> Result<()> {
        if !(self.threshold_px.is_finite() && self.threshold_px > 0.0) {
            return Err(Error::Input(format!(
                "refine: the reprojection threshold must be positive, got {}",
                self.threshold_px
            )));
        }
        if self.min_views < 2 {
            return Err(Error::Input(format!(
                "refine: triangulation needs at least 2 views, got min_views = {}",
                self.min_views
            )));
        }
        if !(self.neighbour_radius.is_finite() && self.neighbour_radius > 0.0) {
            return Err(Error::Input(format!(
                "refine: the neighbour radius must be positive, got {}",
                self.neighbour_radius
            )));
        }
        if !self.confident.is_finite() {
            return Err(Error::Input(
                "refine: the confidence threshold must be finite".into(),
            ));
        }
        Ok(())
    }
}

/// Counts of what a refinement changed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RefineStats {
    /// (frame, point) pairs triangulated.
    pub triangulated: usize,
    /// Visible entries found to disagree and replaced.
    pub outliers: usize,
    /// Occluded or unqueried entries filled with the reprojection.
    pub filled: usize,
    /// (frame, point) pairs given a position by temporal completion.
    pub completed: usize,
    /// (frame, point) pairs given a position by neighbour propagation.
    pub propagated: usize,
}

/// Refines `tracks` in place on `frames`, with the scene's cameras and
/// image size (`width`, `height` pixels).
pub fn refine_in_place(
    tracks: &mut Tracks,
    cameras: &SceneCameras,
    width: usize,
    height: usize,
    frames: Range<usize>,
    params: &RefineParams,
) -> Result<RefineStats> {
    refine_with_points(tracks, cameras, width, height, frames, params).map(|(s, _)| s)
}

/// Where the refinement placed a point at a frame, in world units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Placed {
    /// No 3D position (too few confident views and nothing to propagate).
    None,
    /// Triangulated from this many inlier views.
    Triangulated(DVec3, usize),
    /// Propagated from neighbours or completed in time.
    Propagated(DVec3),
}

impl Placed {
    /// The 3D position, if any.
    pub fn point(&self) -> Option<DVec3> {
        match *self {
            Placed::None => None,
            Placed::Triangulated(x, _) | Placed::Propagated(x) => Some(x),
        }
    }
}

/// Confidence of an inlier view after triangulation: at least
/// `INLIER_CONFIDENCE + INLIER_SUPPORT_GAIN * share of confident views that
/// are inliers`.
const INLIER_CONFIDENCE: f32 = 0.8;
/// See [`INLIER_CONFIDENCE`].
const INLIER_SUPPORT_GAIN: f32 = 0.2;
/// Confidence of an entry moved to (or filled from) a triangulated point.
const TRIANGULATED_CONFIDENCE: f32 = 0.5;
/// Confidence of an entry moved to (or filled from) a point propagated from
/// neighbours or completed in time: less sure than a triangulation.
const PROPAGATED_CONFIDENCE: f32 = 0.4;

/// What the triangulation pass found for one point, per frame of the range.
struct PointFrames {
    /// The triangulated position.
    known: Vec<Option<DVec3>>,
    /// The same, for triangulations with enough views to propagate.
    strong: Vec<Option<DVec3>>,
    /// The views confidently visible there.
    confident: Vec<Vec<usize>>,
}

/// The shared state of one refinement: tracks being corrected, cameras,
/// settings, and what has been placed in 3D.
struct Refinement<'a> {
    tracks: &'a mut Tracks,
    cameras: &'a SceneCameras,
    params: &'a RefineParams,
    width: usize,
    height: usize,
    frames: Range<usize>,
    stats: RefineStats,
    /// `[T][N]` positions placed in 3D.
    placed: Vec<Placed>,
}

impl Refinement<'_> {
    fn in_frame(&self, p: DVec2) -> bool {
        p.x >= -0.5
            && p.y >= -0.5
            && p.x <= self.width as f64 - 0.5
            && p.y <= self.height as f64 - 0.5
    }

    fn uv(&self, i: usize) -> DVec2 {
        DVec2::new(
            self.tracks.tracks[2 * i] as f64,
            self.tracks.tracks[2 * i + 1] as f64,
        )
    }

    /// Entry `i` is a visible view disagreeing with the 3D point: it takes
    /// the reprojection `uv` (and is marked occluded where so configured).
    fn make_outlier(&mut self, i: usize, uv: DVec2, confidence: f32) {
        self.stats.outliers += 1;
        self.tracks.tracks[2 * i] = uv.x as f32;
        self.tracks.tracks[2 * i + 1] = uv.y as f32;
        if self.params.occlude_outliers {
            self.tracks.visibility[i] = 0.0;
        }
        self.tracks.confidence[i] = confidence;
    }

    /// Entry `i` is not confidently visible: it takes the reprojection `uv`
    /// (see [`fill`]).
    fn fill(&mut self, i: usize, uv: DVec2, confidence: f32) {
        self.stats.filled += 1;
        let inside = self.in_frame(uv);
        fill(
            self.tracks,
            i,
            uv,
            inside,
            confidence,
            self.params.keep_within,
        );
    }

    /// Pass 1: triangulates point `p` at every frame of the range from its
    /// confident views, and corrects every view there.
    fn triangulate_point(&mut self, p: usize, ransac: &RansacParams) -> PointFrames {
        let (v, n) = (self.tracks.views, self.tracks.points);
        let len = self.frames.len();
        let mut out = PointFrames {
            known: vec![None; len],
            strong: vec![None; len],
            confident: vec![Vec::new(); len],
        };
        for (k, f) in self.frames.clone().enumerate() {
            let mut cams: Vec<&PinholeCamera> = Vec::new();
            let mut px = Vec::new();
            for view in 0..v {
                let i = self.tracks.index(view, f, p);
                let uv = self.uv(i);
                let seen = self.tracks.visibility[i] * self.tracks.confidence[i];
                if seen > self.params.confident && uv.is_finite() {
                    cams.push(self.cameras.at(view, f));
                    px.push(uv);
                    out.confident[k].push(view);
                }
            }
            let which = &out.confident[k];
            if which.len() < self.params.min_views {
                continue;
            }
            let Some(tri) = triangulate_ransac(&cams, &px, ransac) else {
                continue;
            };
            self.stats.triangulated += 1;
            out.known[k] = Some(tri.point);
            self.placed[f * n + p] = Placed::Triangulated(tri.point, tri.inlier_count());
            if tri.inlier_count() >= self.params.propagate_min_views {
                out.strong[k] = Some(tri.point);
            }
            let support = tri.inlier_count() as f32 / which.len() as f32;
            for view in 0..v {
                let i = self.tracks.index(view, f, p);
                let Some((uv, _)) = self.cameras.at(view, f).project(tri.point) else {
                    continue;
                };
                match out.confident[k].iter().position(|&w| w == view) {
                    Some(j) if tri.inliers[j] => {
                        let c = &mut self.tracks.confidence[i];
                        *c = c.max(INLIER_CONFIDENCE + INLIER_SUPPORT_GAIN * support);
                    }
                    Some(_) => self.make_outlier(i, uv, TRIANGULATED_CONFIDENCE),
                    None => self.fill(i, uv, TRIANGULATED_CONFIDENCE),
                }
            }
        }
        out
    }

    /// Pass 2 at frame offset `k`: places point `p` from its rigidly moving
    /// neighbours; `false` when they give no position.
    fn propagate_point(&mut self, all: &[PointFrames], p: usize, k: usize) -> bool {
        let Some(point) = propagate(all, p, k, self.params) else {
            return false;
        };
        let (v, n) = (self.tracks.views, self.tracks.points);
        let f = self.frames.start + k;
        let confident = &all[p].confident[k];
        // Onto the ray of the one confident view, if there is one. A
        // confident view far from the propagated point (likely tracking an
        // occluder) becomes an outlier instead.
        let mut outlier = None;
        let point = if let &[view] = confident.as_slice() {
            let uv = self.uv(self.tracks.index(view, f, p));
            let cam = self.cameras.at(view, f);
            let z = cam.to_camera(point).z;
            let far = cam.project(point).is_some_and(|(r, _)| {
                (r - uv).length() > OUTLIER_FACTOR * self.params.threshold_px
            });
            if far {
                outlier = Some(view);
                point
            } else if z > 1e-6 {
                cam.unproject(uv, z)
            } else {
                point
            }
        } else {
            point
        };
        if !point.is_finite() {
            return false;
        }
        self.stats.propagated += 1;
        self.placed[f * n + p] = Placed::Propagated(point);
        for view in 0..v {
            let Some((uv, _)) = self.cameras.at(view, f).project(point) else {
                continue;
            };
            let i = self.tracks.index(view, f, p);
            if outlier == Some(view) {
                self.make_outlier(i, uv, PROPAGATED_CONFIDENCE);
            } else if !confident.contains(&view) {
                self.fill(i, uv, PROPAGATED_CONFIDENCE);
            }
        }
        true
    }

    /// Pass 3 at frame offset `k`: places point `p` from its triangulated
    /// frames within `max_gap` (along its one confident view's ray at the
    /// depth interpolated in time, else by interpolating the 3D positions).
    fn complete_point(&mut self, frames: &PointFrames, p: usize, k: usize) {
        let (known, confident) = (&frames.known, &frames.confident[k]);
        let (v, n) = (self.tracks.views, self.tracks.points);
        let len = known.len();
        let f = self.frames.start + k;
        let max_gap = self.params.max_gap;
        let before = (0..k)
            .rev()
            .find(|&j| known[j].is_some())
            .filter(|&j| k - j <= max_gap);
        let after = (k + 1..len)
            .find(|&j| known[j].is_some())
            .filter(|&j| j - k <= max_gap);
        if before.is_none() && after.is_none() {
            return;
        }
        // Interpolation weight of `after` (0 when only `before`).
        let mix = |a: f64, b: f64| match (before, after) {
            (Some(i), Some(j)) => a + (b - a) * (k - i) as f64 / (j - i) as f64,
            (Some(_), None) => a,
            _ => b,
        };
        let pick = |j: Option<usize>| j.and_then(|j| known[j].map(|x| (j, x)));
        let (xa, xb) = (pick(before), pick(after));
        let point = if let &[view] = confident.as_slice() {
            // Along the confident view's ray, at the interpolated depth.
            let depth_at = |jx: Option<(usize, DVec3)>| {
                jx.map(|(j, x)| self.cameras.at(view, self.frames.start + j).to_camera(x).z)
            };
            let (da, db) = (depth_at(xa), depth_at(xb));
            let z = mix(da.or(db).unwrap_or(0.0), db.or(da).unwrap_or(0.0));
            if z.is_nan() || z <= 1e-6 {
                return;
            }
            let uv = self.uv(self.tracks.index(view, f, p));
            self.cameras.at(view, f).unproject(uv, z)
        } else {
            // At least one side is known (checked above).
            let (Some((_, a)), Some((_, b))) = (xa.or(xb), xb.or(xa)) else {
                return;
            };
            DVec3::new(mix(a.x, b.x), mix(a.y, b.y), mix(a.z, b.z))
        };
        if !point.is_finite() {
            return;
        }
        self.stats.completed += 1;
        self.placed[f * n + p] = Placed::Propagated(point);
        for view in 0..v {
            if confident.contains(&view) {
                continue;
            }
            if let Some((uv, _)) = self.cameras.at(view, f).project(point) {
                let i = self.tracks.index(view, f, p);
                self.fill(i, uv, PROPAGATED_CONFIDENCE);
            }
        }
    }
}

/// Like [`refine_in_place`], also returning each point's 3D position per
/// frame, `[T][N]` row-major ([`Placed::None`] outside `frames`).
///
/// Three passes: triangulate every point at every frame of the range;
/// then, where a point has no triangulation, propagate it from rigidly
/// moving neighbours ([`RefineParams::neighbours`]) or, failing that,
/// complete it in time ([`RefineParams::max_gap`]).
pub fn refine_with_points(
    tracks: &mut Tracks,
    cameras: &SceneCameras,
    width: usize,
    height: usize,
    frames: Range<usize>,
    params: &RefineParams,
) -> Result<(RefineStats, Vec<Placed>)> {
    params.validate()?;
    let (v, t, n) = (tracks.views, tracks.frames, tracks.points);
    if cameras.views != v || cameras.frames != t {
        return Err(Error::Input(format!(
            "refine: tracks have V={v} T={t}, cameras V={} T={}",
            cameras.views, cameras.frames
        )));
    }
    if tracks.tracks.len() != v * t * n * 2
        || tracks.visibility.len() != v * t * n
        || tracks.confidence.len() != v * t * n
    {
        return Err(Error::Input(
            "refine: track arrays do not match V, T, N".into(),
        ));
    }
    let ransac = RansacParams {
        threshold_px: params.threshold_px,
        min_inliers: params.min_views,
        max_hypotheses: 256,
    };
    let mut r = Refinement {
        tracks,
        cameras,
        params,
        width,
        height,
        frames: frames.start.min(t)..frames.end.min(t),
        stats: RefineStats::default(),
        placed: vec![Placed::None; t * n],
    };
    let all: Vec<PointFrames> = (0..n).map(|p| r.triangulate_point(p, &ransac)).collect();
    if params.max_gap == 0 && params.neighbours == 0 {
        return Ok((r.stats, r.placed));
    }
    for (p, point) in all.iter().enumerate() {
        if point.known.iter().all(|x| x.is_none()) {
            continue;
        }
        for k in 0..point.known.len() {
            if point.known[k].is_some() || r.propagate_point(&all, p, k) {
                continue;
            }
            if params.max_gap > 0 {
                r.complete_point(point, p, k);
            }
        }
    }
    Ok((r.stats, r.placed))
}

/// Refines a copy of `tracks` on all frames ("final" mode; any tracker);
/// the query frames' entries stay on the scene's queries.
pub fn refine_tracks(tracks: &Tracks, scene: &Scene<'_>, params: &RefineParams) -> Result<Tracks> {
    let cameras = SceneCameras::from_scene(scene)?;
    if tracks.views != scene.views || tracks.frames != scene.frames || tracks.points != scene.points
    {
        return Err(Error::Input(format!(
            "refine: tracks are V={} T={} N={}, the scene V={} T={} N={}",
            tracks.views, tracks.frames, tracks.points, scene.views, scene.frames, scene.points
        )));
    }
    let mut out = tracks.clone();
    refine_in_place(
        &mut out,
        &cameras,
        scene.width,
        scene.height,
        0..scene.frames,
        params,
    )?;
    out.pin_queries(&scene.queries);
    Ok(out)
}

/// Moves a non-confident entry to a reprojection; it stays below the 0.6
/// confident threshold (a fill is a position estimate, not a sighting).
fn fill(tracks: &mut Tracks, i: usize, uv: DVec2, in_frame: bool, conf: f32, keep_within: f64) {
    let own = DVec2::new(tracks.tracks[2 * i] as f64, tracks.tracks[2 * i + 1] as f64);
    if (own - uv).length() <= keep_within {
        // The tracker's own estimate agrees: keep its sub-pixel position.
        return;
    }
    tracks.tracks[2 * i] = uv.x as f32;
    tracks.tracks[2 * i + 1] = uv.y as f32;
    let c = if in_frame { conf } else { conf.min(0.3) };
    tracks.confidence[i] = tracks.confidence[i].max(c).min(0.59);
}

/// The neighbour propagation of point `p` to frame index `k` (see
/// [`RefineParams::neighbours`]): tries the point's triangulated frames
/// nearest to `k` first and returns the first estimate found.
fn propagate(points: &[PointFrames], p: usize, k: usize, params: &RefineParams) -> Option<DVec3> {
    if params.neighbours == 0 {
        return None;
    }
    let own = &points[p].strong;
    let mut sources: Vec<usize> = (0..own.len()).filter(|&j| own[j].is_some()).collect();
    sources.sort_by_key(|&j| j.abs_diff(k));
    let r2 = params.neighbour_radius * params.neighbour_radius;
    for j in sources {
        let x0 = own[j]?;
        let mut near: Vec<(f64, DVec3, DVec3)> = points
            .iter()
            .enumerate()
            .filter(|&(q, _)| q != p)
            .map(|(_, other)| &other.strong)
            .filter_map(|kq| match (kq[j], kq[k]) {
                (Some(a), Some(b)) => {
                    let d2 = (a - x0).length_squared();
                    (d2 <= r2 && rigid_with(own, kq, j, params.rigidity_tol)).then_some((d2, a, b))
                }
                _ => None,
            })
            .collect();
        if near.is_empty() {
            continue;
        }
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        near.truncate(params.neighbours);
        let mut pairs: Vec<(DVec3, DVec3)> = near.iter().map(|&(_, a, b)| (a, b)).collect();
        trim_rigid(&mut pairs, params.rigidity_tol);
        if let Some(x) = motion_of(&pairs, x0) {
            return Some(x);
        }
    }
    None
}

/// Whether the tracks `a` and `b` (3D per frame) keep their distance of
/// frame `j` within `tol` at every other frame where both are known, with
/// at least one such frame (always true for `tol == 0`).
fn rigid_with(a: &[Option<DVec3>], b: &[Option<DVec3>], j: usize, tol: f64) -> bool {
    if tol <= 0.0 {
        return true;
    }
    let (Some(aj), Some(bj)) = (a[j], b[j]) else {
        return false;
    };
    let d = (aj - bj).length();
    let mut common = 0;
    for (x, y) in a.iter().zip(b) {
        if let (Some(x), Some(y)) = (x, y) {
            if ((*x - *y).length() - d).abs() > tol {
                return false;
            }
            common += 1;
        }
    }
    common >= 2
}

/// Drops, one at a time, the pair that fits the least-squares rigid motion
/// of the pairs worst while its residual exceeds `tol` and more than 3
/// pairs remain (`tol == 0`: nothing dropped).
fn trim_rigid(pairs: &mut Vec<(DVec3, DVec3)>, tol: f64) {
    while tol > 0.0 && pairs.len() > 3 {
        let Some((rot, a, b)) = rigid_fit(pairs) else {
            return;
        };
        let res = |&(u, w): &(DVec3, DVec3)| (rot * (u - a) + b - w).length();
        let Some((worst, r)) = pairs
            .iter()
            .map(res)
            .enumerate()
            .max_by(|x, y| x.1.total_cmp(&y.1))
        else {
            return;
        };
        if r <= tol {
            return;
        }
        pairs.swap_remove(worst);
    }
}

/// Moves `x` by the motion of the `(from, to)` pairs: a rigid fit with 3
/// or more pairs (when well conditioned), else their median translation.
pub(crate) fn motion_of(pairs: &[(DVec3, DVec3)], x: DVec3) -> Option<DVec3> {
    if pairs.is_empty() {
        return None;
    }
    if pairs.len() >= 3 {
        if let Some((rot, a, b)) = rigid_fit(pairs) {
            let y = rot * (x - a) + b;
            if y.is_finite() {
                return Some(y);
            }
        }
    }
    let median = |f: fn(DVec3) -> f64| {
        let mut d: Vec<f64> = pairs.iter().map(|&(a, b)| f(b - a)).collect();
        d.sort_by(|a, b| a.total_cmp(b));
        let m = d.len() / 2;
        if d.len() % 2 == 1 {
            d[m]
        } else {
            0.5 * (d[m - 1] + d[m])
        }
    };
    let y = x + DVec3::new(median(|v| v.x), median(|v| v.y), median(|v| v.z));
    y.is_finite().then_some(y)
}

/// Least-squares rotation between the centred point sets (Horn's
/// quaternion method): `(R, source centroid, target centroid)` with
/// `to ~ R (from - a) + b`. `None` when the source points are nearly
/// collinear (the rotation is then ill-determined).
#[allow(clippy::needless_range_loop)]
pub(crate) fn rigid_fit(pairs: &[(DVec3, DVec3)]) -> Option<(DQuat, DVec3, DVec3)> {
    let m = pairs.len() as f64;
    let a = pairs.iter().map(|p| p.0).sum::<DVec3>() / m;
    let b = pairs.iter().map(|p| p.1).sum::<DVec3>() / m;
    let mut s = [[0.0f64; 3]; 3];
    let mut spread = [[0.0f64; 3]; 3];
    for &(u, w) in pairs {
        let (u, w) = ((u - a).to_array(), (w - b).to_array());
        for r in 0..3 {
            for c in 0..3 {
                s[r][c] += u[r] * w[c];
                spread[r][c] += u[r] * u[c];
            }
        }
    }
    // Conditioning: the source points' second-smallest spread must not
    // vanish next to the largest (a line of points fixes no roll).
    let sp = [
        [spread[0][0], spread[0][1], spread[0][2], 0.0],
        [spread[1][0], spread[1][1], spread[1][2], 0.0],
        [spread[2][0], spread[2][1], spread[2][2], 0.0],
        [0.0, 0.0, 0.0, 0.0],
    ];
    let (mut ev, _) = super::triangulate::symmetric_eigen4(sp);
    ev.sort_by(|x, y| y.total_cmp(x));
    if !(ev[0] > 0.0 && ev[1] > 1e-2 * ev[0]) {
        return None;
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
    let nm = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (vals, vecs) = super::triangulate::symmetric_eigen4(nm);
    let best = (0..4).max_by(|&i, &j| vals[i].total_cmp(&vals[j]))?;
    let q = vecs[best];
    let rot = DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize();
    rot.is_finite().then_some((rot, a, b))
}

#[cfg(test)]
#[path = "refine_tests.rs"]
mod tests;
