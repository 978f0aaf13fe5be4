//! Choosing K of a scene's camera views, as the MV-TAP evaluation does.
//!
//! Camera centres come from world-to-camera extrinsics `[R | t]` as
//! `C = -R^T t` (world units, float64). Three strategies:
//!
//! * [`Sampling::Fps`]: farthest point sampling, seeded by the camera farthest
//!   from the centroid of all centres (no randomness);
//! * [`Sampling::Nearest`]: the most compact K: for each anchor camera, the
//!   anchor and its K-1 nearest cameras, scored by the sum of their pairwise
//!   distances; the lowest score wins (the first anchor on ties);
//! * [`Sampling::Random`]: a uniformly random K-subset from a seeded
//!   generator (SplitMix64; not NumPy's generator, so the subset for a given
//!   seed differs from upstream's).
//!
//! Every strategy returns view indices sorted ascending, so views keep their
//! on-disk order.

use std::fmt;
use std::str::FromStr;

/// Errors choosing views.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ViewSamplingError {
    /// The extrinsics slice is not a whole number of 4x4 (or 3x4) matrices.
    #[error("extrinsics have {len} values, not a multiple of {per}")]
    Shape {
        /// Values given.
        len: usize,
        /// Values per matrix (16 or 12).
        per: usize,
    },
    /// A camera centre is NaN or infinite.
    #[error("camera {0} has a non-finite centre")]
    NonFinite(usize),
    /// The strategy name is unknown.
    #[error("unknown view sampling `{0}` (expected fps, nearest or random)")]
    Unknown(String),
}

/// A view sampling strategy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Sampling {
    /// Farthest point sampling on camera centres.
    #[default]
    Fps,
    /// The most compact K cameras.
    Nearest,
    /// A seeded uniformly random subset.
    Random,
}

impl FromStr for Sampling {
    type Err = ViewSamplingError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "fps" => Ok(Self::Fps),
            "nearest" => Ok(Self::Nearest),
            "random" => Ok(Self::Random),
            _ => Err(ViewSamplingError::Unknown(s.to_string())),
        }
    }
}

impl fmt::Display for Sampling {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Fps => "fps",
            Self::Nearest => "nearest",
            Self::Random => "random",
        })
    }
}

/// Camera centres `C = -R^T t`, (V, 3), from world-to-camera matrices given
/// row-major as (V, 4, 4) (`per = 16`) or (V, 3, 4) (`per = 12`).
#[cfg(any(test, feature = "datasets"))]
pub(crate) fn camera_centers(
    extrinsics: &[f64],
    per: usize,
) -> Result<Vec<[f64; 3]>, ViewSamplingError> {
    if (per != 16 && per != 12) || !extrinsics.len().is_multiple_of(per) {
        return Err(ViewSamplingError::Shape {
            len: extrinsics.len(),
            per,
        });
    }
    let mut out = Vec::with_capacity(extrinsics.len() / per);
    for (v, m) in extrinsics.chunks_exact(per).enumerate() {
        let r = |i: usize, j: usize| m[i * 4 + j];
        let t = [m[3], m[7], m[11]];
        let mut c = [0.0; 3];
        for (j, cj) in c.iter_mut().enumerate() {
            *cj = -(r(0, j) * t[0] + r(1, j) * t[1] + r(2, j) * t[2]);
        }
        if c.iter().any(|x| !x.is_finite()) {
            return Err(ViewSamplingError::NonFinite(v));
        }
        out.push(c);
    }
    Ok(out)
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// Index of the first maximum (NumPy's `argmax`).
fn argmax(values: &[f64]) -> usize {
    let mut best = 0;
    for (i, &v) in values.iter().enumerate() {
        if v > values[best] {
            best = i;
        }
    }
    best
}

/// Farthest point sampling; indices in selection order (not sorted).
/// `k` is clamped to the number of cameras.
pub(crate) fn sample_fps(centers: &[[f64; 3]], k: usize) -> Vec<usize> {
    let n = centers.len();
    let k = k.min(n);
    if k == 0 {
        return Vec::new();
    }
    let mut centroid = [0.0; 3];
    for c in centers {
        for j in 0..3 {
            centroid[j] += c[j];
        }
    }
    for x in &mut centroid {
        *x /= n as f64;
    }
    let from_centroid: Vec<f64> = centers.iter().map(|c| dist(c, &centroid)).collect();
    let start = argmax(&from_centroid);
    let mut selected = vec![start];
    let mut min_dist: Vec<f64> = centers.iter().map(|c| dist(c, &centers[start])).collect();
    while selected.len() < k {
        let next = argmax(&min_dist);
        selected.push(next);
        for (m, c) in min_dist.iter_mut().zip(centers) {
            *m = m.min(dist(c, &centers[next]));
        }
    }
    selected
}

/// The most compact K cameras, sorted ascending. Neighbours at equal
/// distance are taken in index order (upstream's unstable `argsort` may pick
/// either).
pub(crate) fn sample_nearest(centers: &[[f64; 3]], k: usize) -> Vec<usize> {
    let n = centers.len();
    let k = k.min(n);
    if k == 0 {
        return Vec::new();
    }
    let d: Vec<Vec<f64>> = centers
        .iter()
        .map(|a| centers.iter().map(|b| dist(a, b)).collect())
        .collect();
    let mut best: Option<(f64, Vec<usize>)> = None;
    for row in &d {
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&i, &j| row[i].total_cmp(&row[j]));
        let cluster = &order[..k];
        let score: f64 = cluster
            .iter()
            .map(|&i| cluster.iter().map(|&j| d[i][j]).sum::<f64>())
            .sum();
        if best.as_ref().is_none_or(|(s, _)| score < *s) {
            best = Some((score, cluster.to_vec()));
        }
    }
    let mut out = best.map(|(_, c)| c).unwrap_or_default();
    out.sort_unstable();
    out
}

/// SplitMix64, a small seeded generator for reproducible sampling.
#[derive(Debug, Clone)]
pub(crate) struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator started from `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A uniform integer in `0..bound` (`bound > 0`), by rejection.
    pub fn below(&mut self, bound: u64) -> u64 {
        if bound <= 1 {
            return 0;
        }
        let zone = u64::MAX - u64::MAX % bound;
        loop {
            let x = self.next_u64();
            if x < zone {
                return x % bound;
            }
        }
    }

    /// A uniformly random permutation of `0..n` (Fisher-Yates).
    pub fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut p: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = self.below(i as u64 + 1) as usize;
            p.swap(i, j);
        }
        p
    }
}

/// A uniformly random K-subset of `0..n`, sorted ascending.
pub(crate) fn sample_random(n: usize, k: usize, seed: u64) -> Vec<usize> {
    let mut chosen: Vec<usize> = SplitMix64::new(seed).permutation(n);
    chosen.truncate(k.min(n));
    chosen.sort_unstable();
    chosen
}

/// Chooses `k` of the cameras with `method`; indices sorted ascending.
pub fn sample_views(method: Sampling, centers: &[[f64; 3]], k: usize, seed: u64) -> Vec<usize> {
    match method {
        Sampling::Fps => {
            let mut s = sample_fps(centers, k);
            s.sort_unstable();
            s
        }
        Sampling::Nearest => sample_nearest(centers, k),
        Sampling::Random => sample_random(centers.len(), k, seed),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn translate(c: [f64; 3]) -> Vec<f64> {
        // Identity rotation: C = -t.
        vec![
            1.0, 0.0, 0.0, -c[0], 0.0, 1.0, 0.0, -c[1], 0.0, 0.0, 1.0, -c[2], 0.0, 0.0, 0.0, 1.0,
        ]
    }

    #[test]
    fn centres_from_rotated_extrinsics() {
        // R = rotation by 90 degrees about z, centre (1, 2, 3): t = -R C.
        let r = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        let c = [1.0, 2.0, 3.0];
        let t: Vec<f64> = (0..3)
            .map(|i| -(r[i][0] * c[0] + r[i][1] * c[1] + r[i][2] * c[2]))
            .collect();
        let m = [
            r[0][0], r[0][1], r[0][2], t[0], r[1][0], r[1][1], r[1][2], t[1], r[2][0], r[2][1],
            r[2][2], t[2], 0.0, 0.0, 0.0, 1.0,
        ];
        let got = camera_centers(&m, 16).unwrap();
        for j in 0..3 {
            assert!((got[0][j] - c[j]).abs() < 1e-12);
        }
    }

    #[test]
    fn fps_and_nearest_on_a_line() {
        // Cameras on the x axis at 0, 1, 2, 10, 11.
        let xs = [0.0, 1.0, 2.0, 10.0, 11.0];
        let ext: Vec<f64> = xs.iter().flat_map(|&x| translate([x, 0.0, 0.0])).collect();
        let c = camera_centers(&ext, 16).unwrap();
        // Centroid 4.8: farthest is 11 (index 4), then 0, then 2 (8 from 10? no: min dists
        // after {4,0}: 1->1, 2->2, 3->1) so index 2.
        assert_eq!(sample_fps(&c, 3), vec![4, 0, 2]);
        assert_eq!(sample_views(Sampling::Fps, &c, 3, 0), vec![0, 2, 4]);
        assert_eq!(sample_nearest(&c, 2), vec![0, 1]);
        assert_eq!(sample_nearest(&c, 3), vec![0, 1, 2]);
        assert_eq!(sample_fps(&c, 9).len(), 5);
        let r = sample_random(5, 3, 7);
        assert_eq!(r.len(), 3);
        assert!(r.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(r, sample_random(5, 3, 7));
    }
}
