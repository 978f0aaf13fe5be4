//! Lifting queries from one view to all views.
//!
//! MV-TAP wants each point queried in every view; users click it in one.
//! Given the queries of a source view, each is found in the other views at
//! its query frame:
//! * with a depth map of the source view, by unprojecting the query at its
//!   depth and projecting into each view (with depth maps of the targets,
//!   a target whose depth there disagrees by more than `depth_tolerance`
//!   is occluded and gets no query);
//! * otherwise by searching the epipolar line — the projection of the
//!   query's ray between `min_depth` and `max_depth` — for the best
//!   normalised cross-correlation with the query's grey patch (every ~0.5
//!   px, refined by a parabola), accepted when the score is at least
//!   `min_ncc` and no distinct peak comes within `uniqueness` of it.
//!
//! Then the lifted views and the source are triangulated with RANSAC
//! ([`triangulate_ransac`]); views that disagree by more than
//! `threshold_px` lose their query. A view without a query gets the
//! "not queried" frame T.

use glam::{DVec2, DVec3};
use kernels::lk::{ncc, sample_patch};

use crate::error::{Error, Result};
use crate::geometry::triangulate::{triangulate_ransac, RansacParams};
use crate::geometry::{PinholeCamera, SceneCameras};
use crate::klt::pyramid::grey as grey_image;
use crate::scene::Scene;

/// Settings of [`lift_queries`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiftParams {
    /// Patch side in pixels (odd, at least 3) for appearance matching.
    pub window: usize,
    /// Least NCC of an accepted match.
    pub min_ncc: f32,
    /// A second peak (farther than a window from the best) within this
    /// NCC of the best makes the match ambiguous and rejected.
    pub uniqueness: f32,
    /// Nearest depth searched along the ray (world units, camera z).
    pub min_depth: f64,
    /// Farthest depth searched.
    pub max_depth: f64,
    /// Verification: reprojection threshold in pixels.
    pub threshold_px: f64,
    /// With target depth maps: relative depth disagreement beyond which the
    /// target view is occluded.
    pub depth_tolerance: f64,
}

impl Default for LiftParams {
    fn default() -> Self {
        Self {
            window: 15,
            min_ncc: 0.5,
            uniqueness: 0.02,
            min_depth: 0.1,
            max_depth: 1000.0,
            threshold_px: 4.0,
            depth_tolerance: 0.05,
        }
    }
}

/// Counts of a lifting run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LiftStats {
    /// Source queries (queried in the source view).
    pub sources: usize,
    /// (point, target view) pairs given a query.
    pub lifted: usize,
    /// Pairs rejected (no match, ambiguous, outside the frame, occluded).
    pub rejected: usize,
    /// Pairs dropped by the triangulation check.
    pub unverified: usize,
}

/// Depth maps, `[V][T][H][W]` camera z in world units (0 or non-finite:
/// unknown).
pub struct DepthMaps<'a> {
    /// The values.
    pub depth: &'a [f32],
}

/// Lifts the queries of `view` into every other view of `scene` (whose
/// other queries are replaced). Needs cameras.
pub fn lift_queries<'s>(
    scene: &'s Scene<'_>,
    view: usize,
    depth: Option<&DepthMaps<'_>>,
    params: &LiftParams,
) -> Result<(Scene<'s>, LiftStats)> {
    scene.validate()?;
    let (v, t, h, w, n) = (
        scene.views,
        scene.frames,
        scene.height,
        scene.width,
        scene.points,
    );
    if view >= v {
        return Err(Error::Input(format!(
            "lift: view {view} does not exist (V = {v})"
        )));
    }
    if params.window < 3 || params.window.is_multiple_of(2) {
        return Err(Error::Input(format!(
            "lift: window must be odd and at least 3, got {}",
            params.window
        )));
    }
    if !(params.min_depth > 0.0
        && params.max_depth > params.min_depth
        && params.max_depth.is_finite())
    {
        return Err(Error::Input(
            "lift: need 0 < min_depth < max_depth < infinity".into(),
        ));
    }
    if let Some(d) = depth {
        if d.depth.len() != v * t * h * w {
            return Err(Error::Input(format!(
                "lift: depth has {} values, expected V*T*H*W = {v}*{t}*{h}*{w}",
                d.depth.len()
            )));
        }
    }
    let cams = SceneCameras::from_scene(scene)?;
    let grey = |vi: usize, f: usize| -> Result<Vec<f32>> { Ok(grey_image(&scene.frame(vi, f)?)) };
    let depth_at = |vi: usize, f: usize, uv: DVec2| -> Option<f64> {
        let d = depth?.depth;
        if uv.x < -0.5 || uv.y < -0.5 || uv.x > w as f64 - 0.5 || uv.y > h as f64 - 0.5 {
            return None;
        }
        let map = &d[(vi * t + f) * h * w..(vi * t + f + 1) * h * w];
        if map.iter().any(|z| !z.is_finite()) {
            let z = map[(uv.y.round().clamp(0.0, (h - 1) as f64) as usize) * w
                + uv.x.round().clamp(0.0, (w - 1) as f64) as usize] as f64;
            return (z.is_finite() && z > 0.0).then_some(z);
        }
        let z = kernels::lk::bilinear_clamped(map, h, w, uv.x as f32, uv.y as f32) as f64;
        (z.is_finite() && z > 0.0).then_some(z)
    };
    let in_frame =
        |uv: DVec2| uv.x >= 0.0 && uv.y >= 0.0 && uv.x <= (w - 1) as f64 && uv.y <= (h - 1) as f64;
    // The lifted scene borrows the frames; only the queries change.
    let mut out = scene.borrowed();
    let mut stats = LiftStats::default();
    let r = params.window / 2;
    let s = params.window;
    let mut cache: std::collections::HashMap<(usize, usize), Vec<f32>> = Default::default();
    for p in 0..n {
        let q = &scene.queries[(view * n + p) * 3..][..3];
        let tq = q[0].trunc() as usize;
        for vi in (0..v).filter(|&vi| vi != view) {
            let o = &mut out.queries[(vi * n + p) * 3..][..3];
            o.copy_from_slice(&[t as f32, 0.0, 0.0]);
        }
        if tq >= t {
            continue;
        }
        stats.sources += 1;
        let uv = DVec2::new(q[1] as f64, q[2] as f64);
        let src_cam = cams.at(view, tq);
        let mut found: Vec<(usize, DVec2)> = Vec::new();
        let src_patch = {
            if let std::collections::hash_map::Entry::Vacant(e) = cache.entry((view, tq)) {
                e.insert(grey(view, tq)?);
            }
            let g = &cache[&(view, tq)];
            let mut patch = vec![0.0; s * s];
            sample_patch(g, h, w, uv.x as f32, uv.y as f32, r, &mut patch);
            patch
        };
        let src_depth = depth_at(view, tq, uv);
        for vi in (0..v).filter(|&vi| vi != view) {
            let cam = cams.at(vi, tq);
            let hit = if let Some(z) = src_depth {
                let x = src_cam.unproject(uv, z);
                cam.project(x)
                    .filter(|(p2, _)| in_frame(*p2))
                    .and_then(|(p2, zc)| match depth_at(vi, tq, p2) {
                        Some(zt) if (zt - zc).abs() > params.depth_tolerance * zc => None,
                        _ => Some(p2),
                    })
            } else if depth.is_some() {
                None
            } else {
                if let std::collections::hash_map::Entry::Vacant(e) = cache.entry((vi, tq)) {
                    e.insert(grey(vi, tq)?);
                }
                let g = &cache[&(vi, tq)];
                epipolar_search(g, h, w, src_cam, cam, uv, &src_patch, params)
            };
            match hit {
                Some(p2) => found.push((vi, p2)),
                None => stats.rejected += 1,
            }
        }
        // Verification by triangulation with the source view.
        let mut keep = vec![true; found.len()];
        if found.len() >= 2 {
            let mut cs: Vec<&PinholeCamera> = vec![src_cam];
            let mut px = vec![uv];
            for (vi, p2) in &found {
                cs.push(cams.at(*vi, tq));
                px.push(*p2);
            }
            let ransac = RansacParams {
                threshold_px: params.threshold_px,
                min_inliers: 2,
                max_hypotheses: 256,
            };
            match triangulate_ransac(&cs, &px, &ransac) {
                Some(tri) if tri.inliers[0] => {
                    for (k, kk) in keep.iter_mut().enumerate() {
                        *kk = tri.inliers[k + 1];
                    }
                }
                _ => keep.fill(false),
            }
        }
        for ((vi, p2), ok) in found.into_iter().zip(keep) {
            if ok {
                stats.lifted += 1;
                let o = &mut out.queries[(vi * n + p) * 3..][..3];
                o.copy_from_slice(&[tq as f32, p2.x as f32, p2.y as f32]);
            } else {
                stats.unverified += 1;
            }
        }
    }
    Ok((out, stats))
}

/// The best NCC match of `patch` along the epipolar segment of the ray
/// through `uv` of `src` in `dst`'s grey image.
#[allow(clippy::too_many_arguments)]
fn epipolar_search(
    img: &[f32],
    h: usize,
    w: usize,
    src: &PinholeCamera,
    dst: &PinholeCamera,
    uv: DVec2,
    patch: &[f32],
    params: &LiftParams,
) -> Option<DVec2> {
    let r = params.window / 2;
    let s = params.window;
    // The ray's segment between the depths, clipped to the front of dst.
    let ray = |z: f64| src.unproject(uv, z);
    let front = |x: DVec3| dst.to_camera(x).z > 1e-3;
    let (mut a, mut b) = (params.min_depth, params.max_depth);
    if !front(ray(a)) && !front(ray(b)) {
        return None;
    }
    // Shrink toward the part in front by bisection when one end is behind.
    for _ in 0..60 {
        if front(ray(a)) {
            break;
        }
        a = 0.5 * (a + b);
    }
    for _ in 0..60 {
        if front(ray(b)) {
            break;
        }
        b = 0.5 * (a + b);
    }
    let (pa, _) = dst.project(ray(a))?;
    let (pb, _) = dst.project(ray(b))?;
    let len = (pb - pa).length().min(4.0 * (h + w) as f64);
    let count = ((2.0 * len).ceil() as usize).clamp(2, 20_000);
    // Inverse-depth sampling is uniform along the image line for a pinhole.
    let mut scores = vec![f32::NEG_INFINITY; count];
    let mut positions = vec![DVec2::ZERO; count];
    let mut buf = vec![0.0; s * s];
    let (ia, ib) = (1.0 / a, 1.0 / b);
    for k in 0..count {
        let inv = ia + (ib - ia) * k as f64 / (count - 1) as f64;
        let Some((p, _)) = dst.project(ray(1.0 / inv)) else {
            continue;
        };
        positions[k] = p;
        if p.x < r as f64 || p.y < r as f64 || p.x > (w - 1 - r) as f64 || p.y > (h - 1 - r) as f64
        {
            continue;
        }
        sample_patch(img, h, w, p.x as f32, p.y as f32, r, &mut buf);
        scores[k] = ncc(patch, &buf);
    }
    let k = (0..count).max_by(|&i, &j| scores[i].total_cmp(&scores[j]))?;
    let top = scores[k];
    if top.is_nan() || top < params.min_ncc {
        return None;
    }
    // Uniqueness: the best score farther than a window away.
    for (j, &sc) in scores.iter().enumerate() {
        if (positions[j] - positions[k]).length() > s as f64 && sc > top - params.uniqueness {
            return None;
        }
    }
    // Parabola through the neighbours for a sub-sample position.
    let mut pos = positions[k];
    if k > 0 && k + 1 < count && scores[k - 1].is_finite() && scores[k + 1].is_finite() {
        let (l, c, rr) = (scores[k - 1] as f64, top as f64, scores[k + 1] as f64);
        let den = l - 2.0 * c + rr;
        if den < 0.0 {
            let off = (0.5 * (l - rr) / den).clamp(-0.5, 0.5);
            let other = if off >= 0.0 {
                positions[k + 1]
            } else {
                positions[k - 1]
            };
            pos = positions[k] + (other - positions[k]) * off.abs();
        }
    }
    Some(pos)
}
