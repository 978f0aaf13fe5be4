//! Matrix products.
//!
//! - [`gemm`]: the model's GEMM. `out[m][n] = act(A[m][k] B[k][n] + bias[n])`
//!   (+ the old `out` when accumulating), with B pre-packed once
//!   ([`PackedB`]: weights at load) and A packed on the fly from any
//!   [`ASource`] (a row-major matrix, or an implicit im2col). Register-tiled
//!   microkernels generic over the ISA ([`crate::simd`]), rows split across
//!   threads in fixed blocks, so the result is bit-identical for any thread
//!   count.
//! - [`linear_scalar`]: a naive f64 reference for tests.

mod micro;
mod packed;

pub use micro::{gemm, ASource, Epilogue, RowMajor, MC, MR};
pub use packed::{PackedB, PANEL};

/// Naive linear layer, `out[m][n] = x[m][k] w[n][k]^T + bias[n]` with `w`
/// in PyTorch's `[out][in]` layout (f64 accumulation): the reference the
/// tests hold [`gemm`] against.
pub fn linear_scalar(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    out: &mut [f32],
    m: usize,
    k: usize,
    n: usize,
) {
    for i in 0..m {
        for j in 0..n {
            let mut s = bias.map_or(0.0, |b| b[j] as f64);
            for p in 0..k {
                s += x[i * k + p] as f64 * w[j * k + p] as f64;
            }
            out[i * n + j] = s as f32;
        }
    }
}
