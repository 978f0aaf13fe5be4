//! Transformer blocks of the refiner: attention, MLP, self- and
//! cross-attention blocks. Activations are `[batch][len][hidden]`.

use kernels::activation::gelu_tanh;
use kernels::attention::{attention, AttnInputs, AttnShape};
use kernels::par::for_each_chunk;
use kernels::vec::add_assign;

use super::layers::{layer_norm_plain, LayerNormAffine, Linear};
use crate::config::HEAD_DIM;
use crate::error::Result;
use crate::weights::WeightPath;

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

    /// Attends `batch` sequences of `lq` rows of `x` to `lk` rows of `ctx`;
    /// returns `to_out(attn)` as `[batch][lq][hidden]` in `out`.
    pub fn forward(
        &self,
        x: &[f32],
        ctx: &[f32],
        batch: usize,
        lq: usize,
        lk: usize,
        out: &mut Vec<f32>,
    ) {
        let hd = self.hidden;
        let mut q = Vec::new();
        let mut kv = Vec::new();
        self.to_q.forward(x, batch * lq, &mut q);
        self.to_kv.forward(ctx, batch * lk, &mut kv);
        let mut o = vec![0f32; batch * lq * hd];
        let shape = AttnShape {
            lq,
            lk,
            heads: self.heads,
            head_dim: HEAD_DIM,
        };
        for_each_chunk(&mut o, (lq * hd).max(1), |b, ob| {
            let kvb = &kv[b * lk * 2 * hd..(b + 1) * lk * 2 * hd];
            let inputs = AttnInputs {
                q: &q[b * lq * hd..(b + 1) * lq * hd],
                q_stride: hd,
                k: kvb,
                v: &kvb[hd..],
                kv_stride: 2 * hd,
            };
            let mut scores = Vec::with_capacity(lk);
            attention(&inputs, shape, ob, hd, &mut scores);
        });
        self.to_out.forward(&o, batch * lq, out);
    }
}

/// `fc1 -> GELU (tanh form) -> fc2`.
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

    pub fn forward(&self, x: &[f32], rows: usize, out: &mut Vec<f32>) {
        let mut h = Vec::new();
        self.fc1.forward(x, rows, &mut h);
        gelu_tanh(&mut h);
        self.fc2.forward(&h, rows, out);
    }
}

/// Layer-norm epsilon of the blocks' own (non-affine) norms.
const BLOCK_EPS: f32 = 1e-6;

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

    /// Updates `x` (`[batch][len][hidden]`) in place.
    pub fn forward(&self, x: &mut [f32], batch: usize, len: usize) {
        let rows = batch * len;
        let mut h = Vec::new();
        let mut y = Vec::new();
        layer_norm_plain(x, &mut h, self.hidden, BLOCK_EPS);
        self.attn.forward(&h, &h, batch, len, len, &mut y);
        add_assign(x, &y);
        layer_norm_plain(x, &mut h, self.hidden, BLOCK_EPS);
        self.mlp.forward(&h, rows, &mut y);
        add_assign(x, &y);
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

    /// Updates `x` (`[batch][lq][hidden]`) attending to `ctx` (`[batch][lk][hidden]`).
    pub fn forward(&self, x: &mut [f32], ctx: &[f32], batch: usize, lq: usize, lk: usize) {
        let mut h = Vec::new();
        let mut c = vec![0f32; ctx.len()];
        let mut y = Vec::new();
        layer_norm_plain(x, &mut h, self.hidden, BLOCK_EPS);
        self.norm_context.forward(ctx, &mut c);
        self.attn.forward(&h, &c, batch, lq, lk, &mut y);
        add_assign(x, &y);
        layer_norm_plain(x, &mut h, self.hidden, BLOCK_EPS);
        self.mlp.forward(&h, batch * lq, &mut y);
        add_assign(x, &y);
    }
}
