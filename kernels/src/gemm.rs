//! Matrix products through faer (its own runtime SIMD dispatch), with a
//! naive reference for tests.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef};

use crate::par::gemm_par;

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
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            out.fill(0.0);
        }
        return;
    }
    let lhs = MatRef::from_row_major_slice(a, m, k);
    let rhs = MatRef::from_row_major_slice(b, k, n);
    let dst = MatMut::from_row_major_slice_mut(out, m, n);
    let acc = if accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    matmul(dst, acc, lhs, rhs, 1.0f32, gemm_par());
}

/// A linear layer on `m` rows: `out[m][n] = x[m][k] * w[n][k]^T + bias[n]`,
/// with `w` in PyTorch's `[out][in]` layout, borrowed as is.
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
    if m == 0 || n == 0 {
        return;
    }
    match bias {
        Some(b) => {
            assert_eq!(b.len(), n, "linear: bias is not {n}");
            for row in out.chunks_exact_mut(n) {
                row.copy_from_slice(b);
            }
        }
        None => out.fill(0.0),
    }
    if k == 0 {
        return;
    }
    let lhs = MatRef::from_row_major_slice(x, m, k);
    let rhs = MatRef::from_row_major_slice(w, n, k).transpose();
    let dst = MatMut::from_row_major_slice_mut(out, m, n);
    matmul(dst, Accum::Add, lhs, rhs, 1.0f32, gemm_par());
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

/// Naive reference for [`matmul_rm`] (f64 accumulation).
pub fn matmul_scalar(
    a: &[f32],
    b: &[f32],
    out: &mut [f32],
    m: usize,
    k: usize,
    n: usize,
    accumulate: bool,
) {
    for i in 0..m {
        for j in 0..n {
            let mut s = if accumulate {
                out[i * n + j] as f64
            } else {
                0.0
            };
            for p in 0..k {
                s += a[i * k + p] as f64 * b[p * n + j] as f64;
            }
            out[i * n + j] = s as f32;
        }
    }
}
