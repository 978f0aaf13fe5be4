//! Transformer blocks of the refiner. They work in place on one token
//! tensor (`[rows][hidden]`): a block reads and updates the rows in its
//! `ranges`, and attention finds each sequence's rows through a stride
//! pattern ([`Seqs`]), so time, view and space blocks need no gathers.

use std::ops::Range;

use kernels::activation::Activation;
use kernels::attention::{attention_at, AttnArgs, Seqs};
use kernels::gemm::Precision;
use kernels::norm::layer_norm;

use super::layers::{LayerNormAffine, Linear};
use crate::config::HEAD_DIM;
use crate::error::Result;
use crate::weights::WeightPath;

/// Rows per MLP chunk: bounds the 4x-wide hidden buffer and keeps it in cache.
const MLP_CHUNK: usize = 1152;

/// Scratch reused by every block of one refiner pass; each buffer is
/// indexed by token row like the token tensor (except `mlp`). `h` holds the
/// normalised queries' rows and, in cross blocks, the normalised context's
/// rows (the two sets are disjoint); once the projections have read them,
/// attention writes its output over the query rows.
#[derive(Default)]
pub struct Workspace {
    h: Vec<f32>,
    q: Vec<f32>,
    kv: Vec<f32>,
    mlp: Vec<f32>,
    /// How the blocks' linear layers multiply.
    pub precision: Precision,
}

impl Workspace {
    /// Sizes the buffers for `rows` token rows of width `hidden`.
    pub fn resize(&mut self, rows: usize, hidden: usize, mlp_hidden: usize) {
        for b in [&mut self.h, &mut self.q] {
            b.resize(rows * hidden, 0.0);
        }
        self.kv.resize(rows * 2 * hidden, 0.0);
        self.mlp.resize(MLP_CHUNK.min(rows) * mlp_hidden, 0.0);
    }
}

/// Layer-norm epsilon of the blocks' own (non-affine) norms.
const BLOCK_EPS: f32 = 1e-6;

/// Multi-head attention (`to_q`, `to_kv` with k first, `to_out`).
pub struct Attention {
    to_q: Linear,
    to_kv: Linear,
    to_out: Linear,
    heads: usize,
    hidden: usize,
}

impl Attention {
    pub fn load(path: &WeightPath, hidden: usize, heads: usize) -> Result<Self> {
        let inner = HEAD_DIM * heads;
        Ok(Self {
            to_q: Linear::load(&path.pp("to_q"), hidden, inner)?,
            to_kv: Linear::load(&path.pp("to_kv"), hidden, 2 * inner)?,
            to_out: Linear::load(&path.pp("to_out"), inner, hidden)?,
            heads,
            hidden,
        })
    }

    /// Queries from `ws.h` at `q_rows`, keys and values from `ws.h` at
    /// `kv_rows`; adds `to_out(attn)` to `x` at `q_rows`.
    #[allow(clippy::too_many_arguments)]
    fn forward(
        &self,
        x: &mut [f32],
        ws: &mut Workspace,
        q_rows: &[Range<usize>],
        kv_rows: &[Range<usize>],
        q_seqs: Seqs,
        kv_seqs: Seqs,
    ) {
        let hd = self.hidden;
        self.to_q.forward_rows(
            &ws.h,
            q_rows,
            &mut ws.q,
            Activation::None,
            false,
            ws.precision,
        );
        self.to_kv.forward_rows(
            &ws.h,
            kv_rows,
            &mut ws.kv,
            Activation::None,
            false,
            ws.precision,
        );
        let args = AttnArgs::fused_kv(&ws.q, &ws.kv, self.heads, HEAD_DIM, q_seqs, kv_seqs);
        // `h` is read by the projections only: the output reuses its rows.
        attention_at(&args, &mut ws.h, hd, ws.precision);
        self.to_out
            .forward_rows(&ws.h, q_rows, x, Activation::None, true, ws.precision);
    }

    fn packed_bytes(&self) -> usize {
        self.to_q.packed_bytes() + self.to_kv.packed_bytes() + self.to_out.packed_bytes()
    }
}

/// `fc1 -> GELU (tanh form) -> fc2`, as a residual update.
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    pub fn load(path: &WeightPath, dim: usize, hidden: usize) -> Result<Self> {
        Ok(Self {
            fc1: Linear::load(&path.pp("fc1"), dim, hidden)?,
            fc2: Linear::load(&path.pp("fc2"), hidden, dim)?,
        })
    }

    /// `x += mlp(LN(x))` on `rows`, a chunk at a time.
    fn forward_residual(
        &self,
        x: &mut [f32],
        ws: &mut Workspace,
        rows: &[Range<usize>],
        hd: usize,
    ) {
        let mh = self.fc1.out_features;
        for r in rows {
            let mut s = r.start;
            while s < r.end {
                let n = MLP_CHUNK.min(r.end - s);
                let h = &mut ws.h[s * hd..(s + n) * hd];
                layer_norm(&x[s * hd..(s + n) * hd], h, hd, BLOCK_EPS, None);
                self.fc1.forward_into(
                    h,
                    hd,
                    n,
                    &mut ws.mlp,
                    mh,
                    Activation::GeluTanh,
                    false,
                    ws.precision,
                );
                self.fc2.forward_into(
                    &ws.mlp,
                    mh,
                    n,
                    &mut x[s * hd..],
                    hd,
                    Activation::None,
                    true,
                    ws.precision,
                );
                s += n;
            }
        }
    }

    fn packed_bytes(&self) -> usize {
        self.fc1.packed_bytes() + self.fc2.packed_bytes()
    }
}

/// Layer norm (no affine) of `rows` of `x` into the same rows of `out`.
fn norm_rows(x: &[f32], out: &mut [f32], rows: &[Range<usize>], hd: usize) {
    for r in rows {
        let span = r.start * hd..r.end * hd;
        layer_norm(&x[span.clone()], &mut out[span], hd, BLOCK_EPS, None);
    }
}

/// Self-attention block: x += attn(LN(x)); x += mlp(LN(x)).
pub struct AttnBlock {
    attn: Attention,
    mlp: Mlp,
    hidden: usize,
}

impl AttnBlock {
    pub fn load(path: &WeightPath, hidden: usize, heads: usize, mlp_hidden: usize) -> Result<Self> {
        Ok(Self {
            attn: Attention::load(&path.pp("attn"), hidden, heads)?,
            mlp: Mlp::load(&path.pp("mlp"), hidden, mlp_hidden)?,
            hidden,
        })
    }

    /// Updates the `rows` of `x`; each sequence of `seqs` lies within them.
    pub fn forward(&self, x: &mut [f32], ws: &mut Workspace, rows: &[Range<usize>], seqs: Seqs) {
        let hd = self.hidden;
        norm_rows(x, &mut ws.h, rows, hd);
        self.attn.forward(x, ws, rows, rows, seqs, seqs);
        self.mlp.forward_residual(x, ws, rows, hd);
    }

    /// Bytes of packed weights held.
    pub fn packed_bytes(&self) -> usize {
        self.attn.packed_bytes() + self.mlp.packed_bytes()
    }
}

/// Cross-attention block: x += attn(LN(x), LN_affine(ctx)); x += mlp(LN(x)).
pub struct CrossAttnBlock {
    norm_context: LayerNormAffine,
    attn: Attention,
    mlp: Mlp,
    hidden: usize,
}

impl CrossAttnBlock {
    pub fn load(path: &WeightPath, hidden: usize, heads: usize, mlp_hidden: usize) -> Result<Self> {
        Ok(Self {
            norm_context: LayerNormAffine::load(&path.pp("norm_context"), hidden, 1e-5)?,
            attn: Attention::load(&path.pp("cross_attn"), hidden, heads)?,
            mlp: Mlp::load(&path.pp("mlp"), hidden, mlp_hidden)?,
            hidden,
        })
    }

    /// Updates `x` at `q_rows`, attending (sequences `q_seqs` to `kv_seqs`)
    /// to the rows `kv_rows` of the same tensor, which must not overlap them
    /// (both sets' normalised rows share `ws.h`).
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        x: &mut [f32],
        ws: &mut Workspace,
        q_rows: &[Range<usize>],
        kv_rows: &[Range<usize>],
        q_seqs: Seqs,
        kv_seqs: Seqs,
    ) {
        let hd = self.hidden;
        norm_rows(x, &mut ws.h, q_rows, hd);
        for r in kv_rows {
            let span = r.start * hd..r.end * hd;
            self.norm_context.forward(&x[span.clone()], &mut ws.h[span]);
        }
        self.attn.forward(x, ws, q_rows, kv_rows, q_seqs, kv_seqs);
        self.mlp.forward_residual(x, ws, q_rows, hd);
    }

    /// Bytes of packed weights held.
    pub fn packed_bytes(&self) -> usize {
        self.attn.packed_bytes() + self.mlp.packed_bytes()
    }
}
