//! Triangulation of one point from several views: linear DLT (in
//! normalised image coordinates, solved as the smallest eigenvector of
//! `A^T A` by Jacobi rotations) and RANSAC over views.

use glam::{DVec2, DVec3, DVec4};

use super::PinholeCamera;

/// Eigen-decomposition of a symmetric 4x4 matrix by cyclic Jacobi
/// rotations: `(eigenvalues, eigenvectors)` with `vectors[k]` the unit
/// eigenvector of `values[k]`, unsorted.
#[allow(clippy::needless_range_loop)]
pub(crate) fn symmetric_eigen4(a: [[f64; 4]; 4]) -> ([f64; 4], [[f64; 4]; 4]) {
    let mut a = a;
    let mut v = [[0.0f64; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..50 {
        let off: f64 = (0..4)
            .flat_map(|i| (0..4).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        let scale: f64 = (0..4).map(|i| a[i][i] * a[i][i]).sum::<f64>() + off;
        if off <= 1e-30 * scale.max(1e-300) {
            break;
        }
        for p in 0..4 {
            for q in p + 1..4 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..4 {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..4 {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    let values = [a[0][0], a[1][1], a[2][2], a[3][3]];
    let mut vectors = [[0.0; 4]; 4];
    for k in 0..4 {
        for i in 0..4 {
            vectors[k][i] = v[i][k];
        }
    }
    (values, vectors)
}

/// Linear (DLT) triangulation from two or more views with weights
/// (`weights[i] >= 0` scales view i's two equations). `None` with fewer
/// than two views, a degenerate system, or a point at infinity.
pub fn triangulate_dlt(
    cameras: &[&PinholeCamera],
    pixels: &[DVec2],
    weights: &[f64],
) -> Option<DVec3> {
    if cameras.len() < 2 || cameras.len() != pixels.len() || weights.len() != pixels.len() {
        return None;
    }
    let mut ata = [[0.0f64; 4]; 4];
    for ((cam, &uv), &wt) in cameras.iter().zip(pixels).zip(weights) {
        if !(uv.is_finite() && wt.is_finite() && wt > 0.0) {
            continue;
        }
        let n = cam.normalize(uv);
        let [r0, r1, r2] = cam.rows();
        for row in [r2 * n.x - r0, r2 * n.y - r1] {
            let row = row * wt;
            let r = row.to_array();
            for i in 0..4 {
                for j in 0..4 {
                    ata[i][j] += r[i] * r[j];
                }
            }
        }
    }
    let (values, vectors) = symmetric_eigen4(ata);
    let k = (0..4)
        .min_by(|&a, &b| values[a].total_cmp(&values[b]))
        .expect("four eigenvalues");
    let x = DVec4::from_array(vectors[k]);
    if !x.is_finite() || x.w.abs() < 1e-12 * x.truncate().length().max(1e-300) {
        return None;
    }
    let p = x.truncate() / x.w;
    p.is_finite().then_some(p)
}

/// Reprojection error in pixels of `x` in `cam` at `uv`; infinite behind
/// the camera.
pub fn reprojection_error(cam: &PinholeCamera, x: DVec3, uv: DVec2) -> f64 {
    match cam.project(x) {
        Some((p, _)) => (p - uv).length(),
        None => f64::INFINITY,
    }
}

/// Settings of [`triangulate_ransac`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacParams {
    /// An observation is an inlier when it reprojects within this many pixels.
    pub threshold_px: f64,
    /// Least inliers (views) for a result, at least 2.
    pub min_inliers: usize,
    /// Most view pairs tried as hypotheses (all pairs when there are fewer).
    pub max_hypotheses: usize,
}

impl Default for RansacParams {
    fn default() -> Self {
        Self {
            threshold_px: 4.0,
            min_inliers: 2,
            max_hypotheses: 256,
        }
    }
}

/// A robust triangulation.
#[derive(Debug, Clone, PartialEq)]
pub struct Triangulation {
    /// World point.
    pub point: DVec3,
    /// Per observation: whether it is an inlier.
    pub inliers: Vec<bool>,
    /// Per observation: reprojection error in pixels.
    pub errors: Vec<f64>,
}

impl Triangulation {
    /// Number of inliers.
    pub fn inlier_count(&self) -> usize {
        self.inliers.iter().filter(|&&b| b).count()
    }
}

/// RANSAC over views: every pair of observations (deterministically
/// thinned to `max_hypotheses`) is triangulated by DLT; the hypothesis
/// with the most inliers (ties: smallest truncated squared error, MSAC)
/// wins and is re-estimated by DLT from its inliers, twice. `None` when
/// no hypothesis has `min_inliers` inliers in front of their cameras.
pub fn triangulate_ransac(
    cameras: &[&PinholeCamera],
    pixels: &[DVec2],
    params: &RansacParams,
) -> Option<Triangulation> {
    let m = cameras.len();
    if m < 2 || m != pixels.len() {
        return None;
    }
    let min_inliers = params.min_inliers.max(2);
    let thr = params.threshold_px;
    let pairs: Vec<(usize, usize)> = (0..m)
        .flat_map(|i| (i + 1..m).map(move |j| (i, j)))
        .collect();
    let stride = pairs.len().div_ceil(params.max_hypotheses.max(1)).max(1);
    let score = |x: DVec3| -> (usize, f64, Vec<f64>) {
        let errs: Vec<f64> = (0..m)
            .map(|i| reprojection_error(cameras[i], x, pixels[i]))
            .collect();
        let count = errs.iter().filter(|&&e| e < thr).count();
        let cost = errs.iter().map(|&e| e.min(thr).powi(2)).sum();
        (count, cost, errs)
    };
    let mut best: Option<(usize, f64, Vec<f64>, DVec3)> = None;
    for &(i, j) in pairs.iter().step_by(stride) {
        let Some(x) = triangulate_dlt(
            &[cameras[i], cameras[j]],
            &[pixels[i], pixels[j]],
            &[1.0, 1.0],
        ) else {
            continue;
        };
        let (count, cost, errs) = score(x);
        let better = match &best {
            None => true,
            Some((bc, bcost, _, _)) => count > *bc || (count == *bc && cost < *bcost),
        };
        if better {
            best = Some((count, cost, errs, x));
        }
    }
    let (mut count, mut cost, mut errs, mut x) = best?;
    for _ in 0..2 {
        let idx: Vec<usize> = (0..m).filter(|&i| errs[i] < thr).collect();
        if idx.len() < 2 {
            break;
        }
        let cams: Vec<&PinholeCamera> = idx.iter().map(|&i| cameras[i]).collect();
        let px: Vec<DVec2> = idx.iter().map(|&i| pixels[i]).collect();
        let Some(y) = triangulate_dlt(&cams, &px, &vec![1.0; idx.len()]) else {
            break;
        };
        let (c2, cost2, e2) = score(y);
        if c2 > count || (c2 == count && cost2 <= cost) {
            (count, cost, errs, x) = (c2, cost2, e2, y);
        } else {
            break;
        }
    }
    if count < min_inliers {
        return None;
    }
    Some(Triangulation {
        point: x,
        inliers: errs.iter().map(|&e| e < thr).collect(),
        errors: errs,
    })
}

#[cfg(test)]
mod tests {
    use super::symmetric_eigen4;

    #[test]
    fn eigen_decomposition_is_exact() {
        let a = [
            [4.0, 1.0, -2.0, 0.5],
            [1.0, 3.0, 0.0, 1.0],
            [-2.0, 0.0, 5.0, -1.0],
            [0.5, 1.0, -1.0, 2.0],
        ];
        let (vals, vecs) = symmetric_eigen4(a);
        for k in 0..4 {
            let v = vecs[k];
            let norm: f64 = v.iter().map(|x| x * x).sum();
            assert!((norm - 1.0).abs() < 1e-10);
            for i in 0..4 {
                let av: f64 = (0..4).map(|j| a[i][j] * v[j]).sum();
                assert!((av - vals[k] * v[i]).abs() < 1e-9, "A v = lambda v");
            }
        }
        let trace: f64 = vals.iter().sum();
        assert!((trace - 14.0).abs() < 1e-9);
    }
}
