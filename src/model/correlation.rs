//! Local 4D correlation: features on a (2r+1)^2 support grid around the
//! query (fixed "track features") against the same grid around the current
//! estimate in every frame, then `corr_mlp`.
//!
//! Support grid order: index `a * (2r+1) + b` has x offset `a - r` and
//! y offset `b - r` (the FIRST index moves x, as in the reference).

use kernels::activation::gelu_erf;
use kernels::sample::Padding;
use kernels::vec::dot;

use super::features::FramePyramid;
use super::layers::Linear;
use crate::config::{CORR_EMB, CORR_HIDDEN};
use crate::error::Result;
use crate::weights::WeightPath;

/// Samples the support grid of radius `r` centred on (x, y) (level pixels)
/// from `level` of `pyr` into `out` (`[(2r+1)^2][c]`).
pub fn sample_support(
    pyr: &FramePyramid,
    level: usize,
    x: f32,
    y: f32,
    r: usize,
    padding: Padding,
    out: &mut [f32],
) {
    let map = &pyr.levels[level];
    let side = 2 * r + 1;
    let c = map.c;
    for a in 0..side {
        for b in 0..side {
            let dx = a as f32 - r as f32;
            let dy = b as f32 - r as f32;
            let i = a * side + b;
            map.sample(x + dx, y + dy, padding, &mut out[i * c..(i + 1) * c]);
        }
    }
}

/// Fills the correlation volume (`[p][q]`, p the target grid index, q the
/// query grid index; `side^4` values) from target and track support features.
pub fn correlation_volume(target: &[f32], track: &[f32], c: usize, side: usize, out: &mut [f32]) {
    let g = side * side;
    for p in 0..g {
        let t = &target[p * c..(p + 1) * c];
        for q in 0..g {
            out[p * g + q] = dot(t, &track[q * c..(q + 1) * c]);
        }
    }
}

/// `corr_mlp`: Linear(side^4, 384) -> GELU (erf form) -> Linear(384, 256).
pub struct CorrMlp {
    fc1: Linear,
    fc2: Linear,
}

impl CorrMlp {
    pub fn load(path: &WeightPath, side: usize) -> Result<Self> {
        let n = side.pow(4);
        Ok(Self {
            fc1: Linear::load(&path.pp("fc1"), n, CORR_HIDDEN)?,
            fc2: Linear::load(&path.pp("fc2"), CORR_HIDDEN, CORR_EMB)?,
        })
    }

    /// Embeds `rows` volumes (`[rows][side^4]`) into `[rows][256]`.
    pub fn forward(&self, volumes: &[f32], rows: usize, out: &mut Vec<f32>) {
        let mut h = Vec::new();
        self.fc1.forward(volumes, rows, &mut h);
        gelu_erf(&mut h);
        self.fc2.forward(&h, rows, out);
    }
}
