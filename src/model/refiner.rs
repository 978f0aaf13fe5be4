//! The update transformer ("updateformer"): per layer, attention over time,
//! over views (MV-TAP), and over space through virtual tracks.
//!
//! Token layout: `[views][tokens][frames][hidden]`, the `num_virtual_tracks`
//! learned tokens after the N point tokens of every view. The time and space
//! blocks work in place on one view's rows of this tensor at a time; the
//! view blocks on a chunk of rows gathered from every view (see
//! [`super::blocks`]), so the workspace is one view's size.

use std::ops::Range;

use kernels::activation::Activation;
use kernels::attention::Seqs;
use kernels::gemm::Precision;

use super::blocks::{AttnBlock, CrossAttnBlock, Workspace};
use super::layers::Linear;
use crate::config::ModelConfig;
use crate::error::Result;
use crate::weights::{Tensor, WeightPath};

/// The refiner's token tensor and block workspace, kept between calls.
#[derive(Default)]
pub struct RefinerScratch {
    tokens: Vec<f32>,
    ws: Workspace,
    /// One view's refiner input while the tokens are embedded
    /// ([`RefinerScratch::take_input`]), then one chunk of the view blocks'
    /// rows gathered from every view: the two uses never overlap.
    gathered: Vec<f32>,
}

impl RefinerScratch {
    /// A buffer of `len` values for one view's refiner input, to hand back
    /// with [`RefinerScratch::put_input`] before
    /// [`Refiner::forward_embedded`]. Its old values are stale: the caller
    /// writes every value.
    pub fn take_input(&mut self, len: usize) -> Vec<f32> {
        let mut x = std::mem::take(&mut self.gathered);
        x.resize(len, 0.0);
        x
    }

    /// Returns the buffer of [`RefinerScratch::take_input`], for the
    /// forward pass to reuse.
    pub fn put_input(&mut self, x: Vec<f32>) {
        self.gathered = x;
    }
}

/// Output channels per point token and frame: dx, dy (feature units), dvis, dconf.
pub const REFINER_OUT: usize = 4;

pub struct Refiner {
    input_transform: Linear,
    virtual_tracks: Tensor,
    time_blocks: Vec<AttnBlock>,
    view_blocks: Vec<AttnBlock>,
    space_virtual2point_blocks: Vec<CrossAttnBlock>,
    space_virtual_blocks: Vec<AttnBlock>,
    space_point2virtual_blocks: Vec<CrossAttnBlock>,
    flow_head: Linear,
    vis_conf_head: Linear,
    hidden: usize,
    mlp_hidden: usize,
    num_virtual: usize,
}

impl Refiner {
    /// Loads `updateformer.*`.
    pub fn load(path: &WeightPath, cfg: &ModelConfig) -> Result<Self> {
        let (hd, heads, mh) = (cfg.hidden_size, cfg.num_heads, cfg.mlp_hidden());
        let attn = |name: &str, n: usize| -> Result<Vec<AttnBlock>> {
            (0..n)
                .map(|i| AttnBlock::load(&path.pp(name).pp(i), hd, heads, mh))
                .collect()
        };
        let cross = |name: &str, n: usize| -> Result<Vec<CrossAttnBlock>> {
            (0..n)
                .map(|i| CrossAttnBlock::load(&path.pp(name).pp(i), hd, heads, mh))
                .collect()
        };
        let view_depth = if cfg.uses_view_blocks() {
            cfg.view_depth
        } else {
            0
        };
        Ok(Self {
            input_transform: Linear::load(&path.pp("input_transform"), cfg.input_dim(), hd)?,
            virtual_tracks: path.get("virual_tracks", &[1, cfg.num_virtual_tracks, 1, hd])?,
            time_blocks: attn("time_blocks", cfg.time_depth)?,
            view_blocks: attn("view_blocks", view_depth)?,
            space_virtual2point_blocks: cross("space_virtual2point_blocks", cfg.space_depth)?,
            space_virtual_blocks: attn("space_virtual_blocks", cfg.space_depth)?,
            space_point2virtual_blocks: cross("space_point2virtual_blocks", cfg.space_depth)?,
            flow_head: Linear::load(&path.pp("flow_head"), hd, 2)?,
            vis_conf_head: Linear::load(&path.pp("vis_conf_head"), hd, 2)?,
            hidden: hd,
            mlp_hidden: mh,
            num_virtual: cfg.num_virtual_tracks,
        })
    }

    /// Embeds the input `x` (`[pts][frames][input_dim]`) of view `v`'s
    /// points `pts` (of `n`) as their point tokens in `scratch`, sized for
    /// `views` views; the run that ends at point `n` also writes the view's
    /// virtual tokens. Call it for every run of points of every view, then
    /// [`Refiner::forward_embedded`].
    #[allow(clippy::too_many_arguments)]
    pub fn embed_view(
        &self,
        x: &[f32],
        v: usize,
        pts: Range<usize>,
        views: usize,
        n: usize,
        frames: usize,
        scratch: &mut RefinerScratch,
        precision: Precision,
    ) {
        let hd = self.hidden;
        let nt = n + self.num_virtual;
        let view_rows = nt * frames;
        let tokens = &mut scratch.tokens;
        // Every row is overwritten: point rows by input_transform, virtual
        // rows by their learned tokens.
        tokens.resize(views * view_rows * hd, 0.0);
        self.input_transform.forward_into(
            x,
            self.input_transform.in_features,
            pts.len() * frames,
            &mut tokens[(v * view_rows + pts.start * frames) * hd..],
            hd,
            Activation::None,
            false,
            precision,
        );
        if pts.end < n {
            return;
        }
        let vt = self.virtual_tracks.data();
        for k in 0..self.num_virtual {
            for s in 0..frames {
                let row = v * view_rows + (n + k) * frames + s;
                tokens[row * hd..(row + 1) * hd].copy_from_slice(&vt[k * hd..(k + 1) * hd]);
            }
        }
    }

    /// Runs the transformer on the tokens [`Refiner::embed_view`] wrote for
    /// every view and returns `[views][n][frames][4]` (dx, dy, dvis,
    /// dconf). `scratch` is reused across calls of the same size (a
    /// window's iterations), so its buffers are allocated once. The
    /// transformer's linear layers multiply at `precision`; the two heads,
    /// which produce the coordinate and logit updates, stay exact.
    pub fn forward_embedded(
        &self,
        views: usize,
        n: usize,
        frames: usize,
        scratch: &mut RefinerScratch,
        precision: Precision,
    ) -> Vec<f32> {
        let hd = self.hidden;
        let nv = self.num_virtual;
        let nt = n + nv;
        let (v_, s_) = (views, frames);
        let view_rows = nt * s_;
        let RefinerScratch {
            tokens,
            ws,
            gathered,
        } = scratch;
        assert_eq!(
            tokens.len(),
            v_ * view_rows * hd,
            "refiner: views not embedded"
        );
        // The blocks run one view's rows at a time (and the view blocks one
        // chunk of token-frames of every view at a time), so the workspace
        // holds one view's rows, not all of them: W2's refiner needed ~140 MB
        // of workspace for all rows at once. Every row's arithmetic is the
        // same either way (the GEMMs, norms and attention sequences do not
        // depend on which other rows are in the call). The view blocks'
        // chunks gather half a view's rows in all (their copy shares its
        // buffer with the refiner input's runs, ~4.5 MB).
        let chunk = (view_rows / (2 * v_)).max(1);
        ws.resize(view_rows.max(v_ * chunk), hd, self.mlp_hidden);
        ws.precision = precision;
        gathered.resize(v_ * chunk * hd, 0.0);
        let view_span = |v: usize| v * view_rows * hd..(v + 1) * view_rows * hd;
        // Within one view: time sequences are contiguous runs of frames per
        // token; space sequences are, for every frame, the point (or
        // virtual) tokens.
        let time = Seqs::contiguous(nt, s_);
        let space = |offset: usize, len: usize| Seqs {
            count: s_,
            len,
            inner: s_,
            outer_stride: 0,
            inner_stride: 1,
            offset,
            step: s_,
        };
        let (point_seqs, virt_seqs) = (space(0, n), space(n * s_, nv));
        let (all_rows, points, virt) = (0..view_rows, 0..n * s_, n * s_..view_rows);
        let one = std::slice::from_ref;
        let (all_rows, points, virt) = (one(&all_rows), one(&points), one(&virt));
        for layer in 0..self.time_blocks.len() {
            for v in 0..v_ {
                self.time_blocks[layer].forward(&mut tokens[view_span(v)], ws, all_rows, time);
            }
            if let Some(block) = self.view_blocks.get(layer) {
                // Rows r0..r0 + len of every view, gathered view after view:
                // the sequence of row i is that row in each view.
                for r0 in (0..view_rows).step_by(chunk) {
                    let len = chunk.min(view_rows - r0);
                    let buf = &mut gathered[..v_ * len * hd];
                    for v in 0..v_ {
                        let src = (v * view_rows + r0) * hd;
                        buf[v * len * hd..(v + 1) * len * hd]
                            .copy_from_slice(&tokens[src..src + len * hd]);
                    }
                    let across_views = Seqs {
                        count: len,
                        len: v_,
                        inner: len,
                        outer_stride: 0,
                        inner_stride: 1,
                        offset: 0,
                        step: len,
                    };
                    let rows = 0..v_ * len;
                    block.forward(buf, ws, one(&rows), across_views);
                    for v in 0..v_ {
                        let dst = (v * view_rows + r0) * hd;
                        tokens[dst..dst + len * hd]
                            .copy_from_slice(&buf[v * len * hd..(v + 1) * len * hd]);
                    }
                }
            }
            for v in 0..v_ {
                let view = &mut tokens[view_span(v)];
                self.space_virtual2point_blocks[layer]
                    .forward(view, ws, virt, points, virt_seqs, point_seqs);
                self.space_virtual_blocks[layer].forward(view, ws, virt, virt_seqs);
                self.space_point2virtual_blocks[layer]
                    .forward(view, ws, points, virt, point_seqs, virt_seqs);
            }
        }

        let points: Vec<Range<usize>> = (0..v_)
            .map(|v| v * view_rows..v * view_rows + n * s_)
            .collect();
        // Heads on the point tokens only; rows (v, n, s) in order.
        let mut out = vec![0f32; v_ * n * s_ * REFINER_OUT];
        for (v, r) in points.iter().enumerate() {
            let pt = &tokens[r.start * hd..r.end * hd];
            let o = &mut out[v * n * s_ * REFINER_OUT..];
            self.flow_head.forward_into(
                pt,
                hd,
                n * s_,
                o,
                REFINER_OUT,
                Activation::None,
                false,
                Precision::Exact,
            );
            self.vis_conf_head.forward_into(
                pt,
                hd,
                n * s_,
                &mut o[2..],
                REFINER_OUT,
                Activation::None,
                false,
                Precision::Exact,
            );
        }
        out
    }

    /// FLOPs of one [`Refiner::forward`] on `views` x `n` points x `frames`
    /// (linear layers and attention products; 2 per multiply-add).
    pub fn flops(&self, views: usize, n: usize, frames: usize) -> f64 {
        let (hd, mh) = (self.hidden as f64, self.mlp_hidden as f64);
        let p = (views * n * frames) as f64;
        let q = (views * self.num_virtual * frames) as f64;
        let all = p + q;
        // Projections of a block: q on `xr` rows, kv on `cr` rows, out and
        // MLP on `xr` rows.
        let block =
            |xr: f64, cr: f64| 2.0 * hd * (xr * hd + cr * 2.0 * hd + xr * hd + 2.0 * xr * mh);
        let attn = |seqs: f64, lq: f64, lk: f64| 4.0 * seqs * lq * lk * hd;
        let (v, s, nt) = (views as f64, frames as f64, (n + self.num_virtual) as f64);
        let nv = self.num_virtual as f64;
        let time = block(all, all) + attn(v * nt, s, s);
        let view = block(all, all) + attn(nt * s, v, v);
        let space = block(q, p)
            + attn(v * s, nv, n as f64)
            + block(q, q)
            + attn(v * s, nv, nv)
            + block(p, q)
            + attn(v * s, n as f64, nv);
        let layers = self.time_blocks.len() as f64;
        2.0 * p * self.input_transform.in_features as f64 * hd
            + layers * (time + space)
            + self.view_blocks.len() as f64 * view
            + 2.0 * p * hd * 4.0
    }

    /// Bytes of packed weights held.
    pub fn packed_bytes(&self) -> usize {
        let blocks: usize = self
            .time_blocks
            .iter()
            .chain(&self.view_blocks)
            .chain(&self.space_virtual_blocks)
            .map(AttnBlock::packed_bytes)
            .sum::<usize>()
            + self
                .space_virtual2point_blocks
                .iter()
                .chain(&self.space_point2virtual_blocks)
                .map(CrossAttnBlock::packed_bytes)
                .sum::<usize>();
        blocks
            + self.input_transform.packed_bytes()
            + self.flow_head.packed_bytes()
            + self.vis_conf_head.packed_bytes()
    }
}
