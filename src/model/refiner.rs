//! The update transformer ("updateformer"): per layer, attention over time,
//! over views (MV-TAP), and over space through virtual tracks.
//!
//! Token layout: `[views][tokens][frames][hidden]`, the `num_virtual_tracks`
//! learned tokens after the N point tokens of every view.

use super::blocks::{AttnBlock, CrossAttnBlock};
use super::layers::Linear;
use crate::config::ModelConfig;
use crate::error::Result;
use crate::weights::{Tensor, WeightPath};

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
            num_virtual: cfg.num_virtual_tracks,
        })
    }

    /// Runs the transformer on `x` (`[views][n][frames][input_dim]`) and
    /// returns `[views][n][frames][4]` (dx, dy, dvis, dconf).
    pub fn forward(&self, x: &[f32], views: usize, n: usize, frames: usize) -> Vec<f32> {
        let hd = self.hidden;
        let nt = n + self.num_virtual;
        let (v_, s_) = (views, frames);
        let mut proj = Vec::new();
        self.input_transform.forward(x, v_ * n * s_, &mut proj);
        let mut tokens = vec![0f32; v_ * nt * s_ * hd];
        let vt = self.virtual_tracks.data();
        for v in 0..v_ {
            let dst = &mut tokens[v * nt * s_ * hd..(v + 1) * nt * s_ * hd];
            dst[..n * s_ * hd].copy_from_slice(&proj[v * n * s_ * hd..(v + 1) * n * s_ * hd]);
            for k in 0..self.num_virtual {
                for s in 0..s_ {
                    let row = ((n + k) * s_ + s) * hd;
                    dst[row..row + hd].copy_from_slice(&vt[k * hd..(k + 1) * hd]);
                }
            }
        }
        let tok = |v: usize, t: usize, s: usize| ((v * nt + t) * s_ + s) * hd;
        let mut gather = Vec::new();
        let mut points = Vec::new();
        let mut virt = Vec::new();
        for layer in 0..self.time_blocks.len() {
            // Time: each (view, token) is a contiguous sequence of frames.
            self.time_blocks[layer].forward(&mut tokens, v_ * nt, s_);

            // Views: sequences over v for every (token, frame).
            if let Some(block) = self.view_blocks.get(layer) {
                gather.resize(nt * s_ * v_ * hd, 0.0);
                for t in 0..nt {
                    for s in 0..s_ {
                        for v in 0..v_ {
                            let g = ((t * s_ + s) * v_ + v) * hd;
                            gather[g..g + hd]
                                .copy_from_slice(&tokens[tok(v, t, s)..tok(v, t, s) + hd]);
                        }
                    }
                }
                block.forward(&mut gather, nt * s_, v_);
                for t in 0..nt {
                    for s in 0..s_ {
                        for v in 0..v_ {
                            let g = ((t * s_ + s) * v_ + v) * hd;
                            tokens[tok(v, t, s)..tok(v, t, s) + hd]
                                .copy_from_slice(&gather[g..g + hd]);
                        }
                    }
                }
            }

            // Space: per (view, frame), virtual <- points, virtual self, points <- virtual.
            let nv = self.num_virtual;
            points.resize(v_ * s_ * n * hd, 0.0);
            virt.resize(v_ * s_ * nv * hd, 0.0);
            for v in 0..v_ {
                for s in 0..s_ {
                    let b = v * s_ + s;
                    for t in 0..nt {
                        let src = &tokens[tok(v, t, s)..tok(v, t, s) + hd];
                        if t < n {
                            points[(b * n + t) * hd..(b * n + t + 1) * hd].copy_from_slice(src);
                        } else {
                            let k = t - n;
                            virt[(b * nv + k) * hd..(b * nv + k + 1) * hd].copy_from_slice(src);
                        }
                    }
                }
            }
            let batch = v_ * s_;
            self.space_virtual2point_blocks[layer].forward(&mut virt, &points, batch, nv, n);
            self.space_virtual_blocks[layer].forward(&mut virt, batch, nv);
            self.space_point2virtual_blocks[layer].forward(&mut points, &virt, batch, n, nv);
            for v in 0..v_ {
                for s in 0..s_ {
                    let b = v * s_ + s;
                    for t in 0..nt {
                        let dst = tok(v, t, s);
                        if t < n {
                            tokens[dst..dst + hd]
                                .copy_from_slice(&points[(b * n + t) * hd..(b * n + t + 1) * hd]);
                        } else {
                            let k = t - n;
                            tokens[dst..dst + hd]
                                .copy_from_slice(&virt[(b * nv + k) * hd..(b * nv + k + 1) * hd]);
                        }
                    }
                }
            }
        }

        // Heads on the point tokens only.
        let mut pt = vec![0f32; v_ * n * s_ * hd];
        for v in 0..v_ {
            pt[v * n * s_ * hd..(v + 1) * n * s_ * hd]
                .copy_from_slice(&tokens[tok(v, 0, 0)..tok(v, 0, 0) + n * s_ * hd]);
        }
        let rows = v_ * n * s_;
        let mut flow = Vec::new();
        let mut visconf = Vec::new();
        self.flow_head.forward(&pt, rows, &mut flow);
        self.vis_conf_head.forward(&pt, rows, &mut visconf);
        let mut out = vec![0f32; rows * REFINER_OUT];
        for r in 0..rows {
            out[r * 4] = flow[r * 2];
            out[r * 4 + 1] = flow[r * 2 + 1];
            out[r * 4 + 2] = visconf[r * 2];
            out[r * 4 + 3] = visconf[r * 2 + 1];
        }
        out
    }
}
