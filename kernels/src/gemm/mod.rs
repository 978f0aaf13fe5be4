//! Matrix products.
//!
//! - [`gemm`]: the model's GEMM. `out[m][n] = act(A[m][k] B[k][n] + bias[n])`
//!   (+ the old `out` when accumulating), with B pre-packed once
//!   ([`PackedB`]: weights at load) and A packed on the fly from any
//!   [`ASource`] (a row-major matrix, or an implicit im2col). Register-tiled
//!   microkernels generic over the ISA ([`crate::simd`]), rows split across
//!   threads in fixed blocks, so the result is bit-identical for any thread
//!   count.
//! - [`linear`] / [`matmul_rm`]: the same on plain slices (packing per call),
//!   and faer for general use; naive f64 references for tests.

mod faer_gemm;
mod micro;
mod packed;

pub use faer_gemm::{matmul_faer, matmul_scalar};
pub use micro::{gemm, ASource, Epilogue, RowMajor, MC, MR};
pub use packed::{PackedB, PANEL};

/// `out[m][n] = sum_k a[m][k] * b[k][n]` (+ `out` when `accumulate`).
/// All row-major.
pub fn matmul_rm(
    a: &[f32],
    b: &[f32],
    out: &mut [f32],
    m: usize,
    k: usize,
    n: usize,
    accumulate: bool,
) {
    assert_eq!(a.len(), m * k, "matmul: lhs is not {m}x{k}");
    assert_eq!(b.len(), k * n, "matmul: rhs is not {k}x{n}");
    assert_eq!(out.len(), m * n, "matmul: out is not {m}x{n}");
    let packed = PackedB::from_rows(b, k, n);
    let epi = Epilogue {
        bias: None,
        act: crate::activation::Activation::None,
        accumulate,
    };
    gemm(&RowMajor::new(a, m, k, k), &packed, out, n, epi);
}

/// A linear layer on `m` rows: `out[m][n] = x[m][k] * w[n][k]^T + bias[n]`,
/// with `w` in PyTorch's `[out][in]` layout (packed for this call; hold a
/// [`PackedB`] to pack once).
pub fn linear(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    out: &mut [f32],
    m: usize,
    k: usize,
    n: usize,
) {
    assert_eq!(x.len(), m * k, "linear: input is not {m}x{k}");
    assert_eq!(w.len(), n * k, "linear: weight is not {n}x{k}");
    assert_eq!(out.len(), m * n, "linear: output is not {m}x{n}");
    if let Some(b) = bias {
        assert_eq!(b.len(), n, "linear: bias is not {n}");
    }
    let packed = PackedB::from_weight(w, n, k);
    let epi = Epilogue {
        bias,
        act: crate::activation::Activation::None,
        accumulate: false,
    };
    gemm(&RowMajor::new(x, m, k, k), &packed, out, n, epi);
}

/// Naive reference for [`linear`] (f64 accumulation).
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
