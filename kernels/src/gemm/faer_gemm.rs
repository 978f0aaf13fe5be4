//! General matrix products through faer (its own runtime SIMD dispatch),
//! with a naive reference for tests.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef};

use crate::par::gemm_par;

/// `out[m][n] = sum_k a[m][k] * b[k][n]` (+ `out` when `accumulate`).
/// All row-major.
pub fn matmul_faer(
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

/// Naive reference for [`super::matmul_rm`] (f64 accumulation).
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
