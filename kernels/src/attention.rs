//! Multi-head scaled dot-product attention for one sequence.

use crate::vec::{axpy, dot};

/// Sizes of one attention call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttnShape {
    /// Query rows.
    pub lq: usize,
    /// Key / value rows.
    pub lk: usize,
    pub heads: usize,
    /// Channels per head; heads are consecutive `head_dim` slices of a row.
    pub head_dim: usize,
}

/// Row-strided views of q, k and v: row `i` of q starts at `q[i * q_stride]`.
pub struct AttnInputs<'a> {
    pub q: &'a [f32],
    pub q_stride: usize,
    pub k: &'a [f32],
    pub v: &'a [f32],
    pub kv_stride: usize,
}

/// softmax(q k^T / sqrt(head_dim)) v for every head, written to `out`
/// (row stride `out_stride`). `scores` is scratch (resized as needed).
pub fn attention(
    inp: &AttnInputs,
    s: AttnShape,
    out: &mut [f32],
    out_stride: usize,
    scores: &mut Vec<f32>,
) {
    let scale = 1.0 / (s.head_dim as f32).sqrt();
    scores.resize(s.lk, 0.0);
    for h in 0..s.heads {
        let off = h * s.head_dim;
        for i in 0..s.lq {
            let qi = &inp.q[i * inp.q_stride + off..i * inp.q_stride + off + s.head_dim];
            let mut max = f32::NEG_INFINITY;
            for j in 0..s.lk {
                let kj = &inp.k[j * inp.kv_stride + off..j * inp.kv_stride + off + s.head_dim];
                let v = dot(qi, kj) * scale;
                scores[j] = v;
                max = max.max(v);
            }
            let mut sum = 0.0f32;
            for v in scores.iter_mut() {
                *v = (*v - max).exp();
                sum += *v;
            }
            let inv = 1.0 / sum;
            let o = &mut out[i * out_stride + off..i * out_stride + off + s.head_dim];
            o.fill(0.0);
            for j in 0..s.lk {
                let vj = &inp.v[j * inp.kv_stride + off..j * inp.kv_stride + off + s.head_dim];
                axpy(scores[j] * inv, vj, o);
            }
        }
    }
}

/// Scalar reference for [`attention`] (f64 arithmetic).
pub fn attention_scalar(inp: &AttnInputs, s: AttnShape, out: &mut [f32], out_stride: usize) {
    let scale = 1.0 / (s.head_dim as f64).sqrt();
    for h in 0..s.heads {
        let off = h * s.head_dim;
        for i in 0..s.lq {
            let sc: Vec<f64> = (0..s.lk)
                .map(|j| {
                    (0..s.head_dim)
                        .map(|d| {
                            inp.q[i * inp.q_stride + off + d] as f64
                                * inp.k[j * inp.kv_stride + off + d] as f64
                        })
                        .sum::<f64>()
                        * scale
                })
                .collect();
            let max = sc.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let e: Vec<f64> = sc.iter().map(|v| (v - max).exp()).collect();
            let sum: f64 = e.iter().sum();
            for d in 0..s.head_dim {
                let acc: f64 = (0..s.lk)
                    .map(|j| e[j] / sum * inp.v[j * inp.kv_stride + off + d] as f64)
                    .sum();
                out[i * out_stride + off + d] = acc as f32;
            }
        }
    }
}
