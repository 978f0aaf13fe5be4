//! Local 4D correlation: features on a (2r+1)^2 support grid around the
//! query (fixed "track features") against the same grid around the current
//! estimate in every frame, then `corr_mlp`.
//!
//! Support grid order: index `a * (2r+1) + b` has x offset `a - r` and
//! y offset `b - r` (the FIRST index moves x, as in the reference).

use kernels::activation::Activation;
use kernels::gemm::{gemm, Epilogue, PackedB, Precision, RowMajor};

use super::layers::Linear;
use crate::config::{CORR_EMB, CORR_HIDDEN};
use crate::error::Result;
use crate::weights::WeightPath;

/// Fills the correlation volumes of one query in every frame: `out[f][p][q]`
/// = <target[f][p], track[q]>, with `targets` `[frames][g][c]` (p the target
/// grid index), `track` `[g][c]` (q the query grid index), `out` `[frames][g*g]`.
/// One GEMM (at `precision`): the track features are packed once for all
/// frames.
pub fn correlation_volumes(
    targets: &[f32],
    track: &[f32],
    c: usize,
    g: usize,
    out: &mut [f32],
    precision: Precision,
) {
    let frames = targets.len() / (g * c);
    let packed = PackedB::from_fn(c, g, |k, q| track[q * c + k]);
    let epi = Epilogue {
        bias: None,
        act: Activation::None,
        accumulate: false,
    };
    gemm(
        &RowMajor::new(targets, frames * g, c, c),
        &packed,
        out,
        g,
        epi,
        precision,
    );
}

/// Scalar reference for [`correlation_volumes`] (one frame).
#[cfg(test)]
pub fn correlation_volume_scalar(
    target: &[f32],
    track: &[f32],
    c: usize,
    g: usize,
    out: &mut [f32],
) {
    for p in 0..g {
        for q in 0..g {
            out[p * g + q] = (0..c)
                .map(|k| target[p * c + k] as f64 * track[q * c + k] as f64)
                .sum::<f64>() as f32;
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

    /// FLOPs of one (row, level): the volume and both layers.
    pub fn flops_per_volume(&self, c: usize) -> f64 {
        let vol = self.fc1.in_features;
        let g = (vol as f64).sqrt();
        2.0 * (g * g * c as f64) + 2.0 * (vol * CORR_HIDDEN + CORR_HIDDEN * CORR_EMB) as f64
    }

    /// Bytes of packed weights held.
    pub fn packed_bytes(&self) -> usize {
        self.fc1.packed_bytes() + self.fc2.packed_bytes()
    }

    /// Embeds `rows` volumes (`[rows][side^4]`) into `[rows][256]`, at
    /// `precision`.
    pub fn forward(&self, volumes: &[f32], rows: usize, out: &mut Vec<f32>, precision: Precision) {
        let mut h = vec![0f32; rows * CORR_HIDDEN];
        let n = self.fc1.in_features;
        self.fc1.forward_into(
            volumes,
            n,
            rows,
            &mut h,
            CORR_HIDDEN,
            Activation::GeluErf,
            false,
            precision,
        );
        self.fc2.forward(&h, rows, out, precision);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn volumes_match_the_scalar_reference() {
        // Shapes around the GEMM's 6-row tiles and 64-column panel.
        for &(frames, g, c) in &[
            (1usize, 1usize, 1usize),
            (3, 49, 128),
            (2, 9, 13),
            (5, 70, 7),
        ] {
            let val = |i: usize| ((i * 37 % 101) as f32 - 50.0) / 50.0;
            let targets: Vec<f32> = (0..frames * g * c).map(val).collect();
            let track: Vec<f32> = (0..g * c).map(|i| val(i + 7)).collect();
            let mut got = vec![0f32; frames * g * g];
            correlation_volumes(&targets, &track, c, g, &mut got, Precision::Exact);
            let mut want = vec![0f32; g * g];
            for f in 0..frames {
                correlation_volume_scalar(
                    &targets[f * g * c..(f + 1) * g * c],
                    &track,
                    c,
                    g,
                    &mut want,
                );
                for (a, b) in got[f * g * g..(f + 1) * g * g].iter().zip(&want) {
                    assert!(
                        (a - b).abs() <= 1e-4 * (1.0 + b.abs()),
                        "{frames}x{g}x{c}: {a} vs {b}"
                    );
                }
            }
        }
    }
}
