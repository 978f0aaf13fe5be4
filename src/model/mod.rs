//! The network, reading top-down like the paper: [`encoder`] → [`features`]
//! (L2-normalised pyramid) → [`correlation`] → [`embeddings`] and
//! [`camera`] → [`refiner`], iterated inside [`windowing`]'s windows.
//!
//! Everything here runs at the resolution it is given ("native"); resizing
//! to the model resolution is the tracker's job. Coordinates inside are
//! feature units (pixels / stride), converted to pixels at the boundary.

pub mod blocks;
pub mod camera;
pub mod correlation;
pub mod embeddings;
pub mod encoder;
pub mod features;
pub mod layers;
pub mod params;
pub mod refiner;
pub mod windowing;

use std::collections::HashMap;

use kernels::norm::L2Guard;
use kernels::par::for_each_chunk;
use kernels::sample::Padding;

use crate::config::{Family, ModelConfig, PaddingMode, CORR_EMB, MOTION_DIM};
use crate::error::Result;
use crate::weights::{Tensor, WeightStore};
use camera::{normalized_camera_to_world, plucker, Camera, CameraEmbedding};
use correlation::{correlation_volume, sample_support, CorrMlp};
use embeddings::{motion_encoding, resample_time_embedding};
use encoder::Encoder;
use features::FramePyramid;
use refiner::{Refiner, REFINER_OUT};

/// Supplies the frames the model runs on.
pub trait FrameSource: Sync {
    /// Writes frame `t` of `view` as `[H][W][3]` RGB values in 0..=255.
    fn frame(&self, view: usize, t: usize, out: &mut [f32]);
}

/// What the tracker reports while it runs.
#[derive(Debug, Clone, Copy)]
pub enum Progress {
    /// One more frame of one view went through the encoder.
    FrameEncoded,
    /// One more window is done (of `total` for this pass).
    WindowDone { total: usize },
}

/// Receives intermediate tensors (for tests and debugging) and progress.
/// Stage keys follow the fixtures' `expected.npz` names.
pub trait Observer {
    /// Whether stage tensors should be assembled at all (they cost copies).
    fn wants_stages(&self) -> bool {
        false
    }
    /// The raw encoder output `[C][H/4][W/4]` of frame `frame` of `view`.
    fn encoder_output(&mut self, _view: usize, _frame: usize, _shape: [usize; 3], _data: &[f32]) {}
    /// A stage tensor; `first_view` is the first view it covers (CoTracker3
    /// runs views one at a time).
    fn stage(&mut self, _key: &str, _first_view: usize, _shape: &[usize], _data: &[f32]) {}
    /// Progress events.
    fn progress(&mut self, _event: Progress) {}
}

/// An observer that ignores everything.
pub struct NoObserver;
impl Observer for NoObserver {}

/// A scene at the resolution the model runs at.
pub struct ModelInput<'a> {
    pub frames: &'a dyn FrameSource,
    pub views: usize,
    pub num_frames: usize,
    /// Frame height and width in pixels (divisible by the stride).
    pub height: usize,
    pub width: usize,
    /// `[V][N][3]` queries (t, x, y), x and y in pixels.
    pub queries: &'a [f32],
    pub num_points: usize,
    /// `[V][T]` cameras (view-major), required when the camera embedding is on.
    pub cameras: Option<&'a [Camera]>,
    pub iters: usize,
}

/// Raw results: pixels and logits.
pub struct ModelOutput {
    /// `[V][T][N][2]` (x, y) pixels.
    pub tracks: Vec<f32>,
    /// `[V][T][N]` visibility logits.
    pub vis_logits: Vec<f32>,
    /// `[V][T][N]` confidence logits.
    pub conf_logits: Vec<f32>,
}

/// The whole network, built from weights.
pub struct Model {
    pub config: ModelConfig,
    encoder: Encoder,
    corr_mlp: CorrMlp,
    time_emb: Tensor,
    camera: Option<CameraEmbedding>,
    refiner: Refiner,
}

/// Rows of correlation volumes embedded per GEMM (bounds scratch memory).
const CORR_CHUNK_ROWS: usize = 512;

impl Model {
    /// Builds the network described by `config` from `weights`.
    pub fn load(weights: &WeightStore, config: &ModelConfig) -> Result<Self> {
        config.validate()?;
        let root = weights.root();
        let d = config.input_dim();
        Ok(Self {
            config: config.clone(),
            encoder: Encoder::load(&root.pp("fnet"), config.latent_dim, config.stride)?,
            corr_mlp: CorrMlp::load(&root.pp("corr_mlp"), config.support())?,
            time_emb: root.get("time_emb", &[1, config.window_len, d])?,
            camera: if config.uses_camera() {
                Some(CameraEmbedding::load(&root, d)?)
            } else {
                None
            },
            refiner: Refiner::load(&root.pp("updateformer"), config)?,
        })
    }

    fn padding(&self) -> Padding {
        match self.config.padding_mode {
            PaddingMode::Border => Padding::Border,
            PaddingMode::Zeros => Padding::Zeros,
        }
    }

    fn l2_guard(&self) -> L2Guard {
        match self.config.family {
            Family::Mvtap => L2Guard::MaxNorm(1e-12),
            Family::Cotracker3Offline => L2Guard::MaxSquared(1e-12),
        }
    }

    /// Encodes frame `t` of `view` into its feature pyramid.
    fn encode(&self, input: &ModelInput, view: usize, t: usize, obs: &mut dyn Observer) -> FramePyramid {
        let (h, w) = (input.height, input.width);
        let mut hwc = vec![0f32; h * w * 3];
        input.frames.frame(view, t, &mut hwc);
        let mut chw = vec![0f32; 3 * h * w];
        for p in 0..h * w {
            for c in 0..3 {
                chw[c * h * w + p] = 2.0 * (hwc[p * 3 + c] / 255.0) - 1.0;
            }
        }
        let out = self.encoder.forward(&chw, h, w);
        let (c, h4, w4) = (self.config.latent_dim, h / self.config.stride, w / self.config.stride);
        obs.encoder_output(view, t, [c, h4, w4], &out);
        obs.progress(Progress::FrameEncoded);
        FramePyramid::new(&out, c, h4, w4, self.config.corr_levels, self.l2_guard())
    }

    /// Tracks every query through the video.
    pub fn forward(&self, input: &ModelInput, obs: &mut dyn Observer) -> Result<ModelOutput> {
        match self.config.family {
            Family::Mvtap => self.forward_windows(input, obs),
            Family::Cotracker3Offline => self.forward_offline(input, obs),
        }
    }

    /// Track features `[levels][side^2][C]` of one query (x, y in feature units).
    fn track_features(&self, pyr: &FramePyramid, x: f32, y: f32, out: &mut [f32]) {
        let cfg = &self.config;
        let g = cfg.support() * cfg.support();
        let c = cfg.latent_dim;
        for l in 0..cfg.corr_levels {
            let s = 1.0 / (1u32 << l) as f32;
            sample_support(pyr, l, x * s, y * s, cfg.corr_radius, self.padding(), &mut out[l * g * c..(l + 1) * g * c]);
        }
    }

    /// MV-TAP: all views together, sliding windows.
    fn forward_windows(&self, input: &ModelInput, obs: &mut dyn Observer) -> Result<ModelOutput> {
        let cfg = &self.config;
        let (v_, t_, n_) = (input.views, input.num_frames, input.num_points);
        let s_ = cfg.window_len;
        let step = s_ / 2;
        let stride = cfg.stride as f32;
        let tf_len = cfg.corr_levels * cfg.support() * cfg.support() * cfg.latent_dim;
        let qframe: Vec<usize> = (0..v_ * n_).map(|i| input.queries[i * 3] as usize).collect();
        let qxy: Vec<[f32; 2]> = (0..v_ * n_)
            .map(|i| [input.queries[i * 3 + 1] / stride, input.queries[i * 3 + 2] / stride])
            .collect();
        let mut pred = vec![0f32; v_ * t_ * n_ * 2];
        let mut pred_vis = vec![0f32; v_ * t_ * n_];
        let mut pred_conf = vec![0f32; v_ * t_ * n_];
        let mut track_feats = vec![0f32; v_ * n_ * tf_len];
        let mut have_feats = vec![false; v_ * n_];
        let mut cache: HashMap<(usize, usize), FramePyramid> = HashMap::new();
        let starts = windowing::window_starts(t_, s_);
        for (w, &ind) in starts.iter().enumerate() {
            cache.retain(|&(_, f), _| f >= ind.min(t_ - 1));
            for v in 0..v_ {
                for s in 0..s_ {
                    let f = (ind + s).min(t_ - 1);
                    if !cache.contains_key(&(v, f)) {
                        let p = self.encode(input, v, f, obs);
                        cache.insert((v, f), p);
                    }
                }
            }
            // Track features of queries that become active in this window.
            for v in 0..v_ {
                for n in 0..n_ {
                    let i = v * n_ + n;
                    if !have_feats[i] && qframe[i] < ind + s_ {
                        // The query's frame is in this window or the last one
                        // (still cached); frames past T repeat frame T-1.
                        let f = qframe[i].min(t_ - 1);
                        if !cache.contains_key(&(v, f)) {
                            let p = self.encode(input, v, f, obs);
                            cache.insert((v, f), p);
                        }
                        let [x, y] = qxy[i];
                        self.track_features(&cache[&(v, f)], x, y, &mut track_feats[i * tf_len..(i + 1) * tf_len]);
                        have_feats[i] = true;
                    }
                }
            }
            // Window state: query positions with zero logits, or the previous
            // window's results for queries already tracked in the overlap.
            let mut coords = vec![0f32; v_ * s_ * n_ * 2];
            let mut vis = vec![0f32; v_ * s_ * n_];
            let mut conf = vec![0f32; v_ * s_ * n_];
            let overlap = s_ - step;
            for v in 0..v_ {
                for s in 0..s_ {
                    for n in 0..n_ {
                        let i = v * n_ + n;
                        let o = (v * s_ + s) * n_ + n;
                        if ind > 0 && qframe[i] < ind + overlap {
                            let f = ind + s.min(overlap - 1);
                            let p = (v * t_ + f) * n_ + n;
                            coords[o * 2] = pred[p * 2] / stride;
                            coords[o * 2 + 1] = pred[p * 2 + 1] / stride;
                            vis[o] = pred_vis[p];
                            conf[o] = pred_conf[p];
                        } else {
                            coords[o * 2] = qxy[i][0];
                            coords[o * 2 + 1] = qxy[i][1];
                        }
                    }
                }
            }
            let masked: Vec<bool> = (0..v_ * n_).map(|i| qframe[i] >= ind + s_).collect();
            let mut feats = track_feats.clone();
            for (i, m) in masked.iter().enumerate() {
                if *m {
                    feats[i * tf_len..(i + 1) * tf_len].fill(0.0);
                }
            }
            let pyrs: Vec<&FramePyramid> = (0..v_)
                .flat_map(|v| (0..s_).map(move |s| (v, (ind + s).min(t_ - 1))))
                .map(|k| &cache[&k])
                .collect();
            let cams: Option<Vec<Camera>> = input.cameras.map(|c| {
                (0..s_)
                    .flat_map(|s| (0..v_).map(move |v| c[v * t_ + (ind + s).min(t_ - 1)]))
                    .collect()
            });
            let mut state = WindowState {
                coords: &mut coords,
                vis: &mut vis,
                conf: &mut conf,
            };
            let ctx = WindowContext {
                pyramids: &pyrs,
                track_feats: &feats,
                cameras: cams.as_deref(),
                views: v_,
                frames: s_,
                points: n_,
                index: w,
                first_view: 0,
            };
            self.run_window(&ctx, &mut state, input.iters, obs)?;
            for v in 0..v_ {
                for s in 0..s_.min(t_ - ind) {
                    for n in 0..n_ {
                        let o = (v * s_ + s) * n_ + n;
                        let p = (v * t_ + ind + s) * n_ + n;
                        pred[p * 2] = coords[o * 2] * stride;
                        pred[p * 2 + 1] = coords[o * 2 + 1] * stride;
                        pred_vis[p] = vis[o];
                        pred_conf[p] = conf[o];
                    }
                }
            }
            obs.progress(Progress::WindowDone { total: starts.len() });
        }
        Ok(ModelOutput {
            tracks: pred,
            vis_logits: pred_vis,
            conf_logits: pred_conf,
        })
    }

    /// CoTracker3 offline: each view alone, the whole video one window.
    fn forward_offline(&self, input: &ModelInput, obs: &mut dyn Observer) -> Result<ModelOutput> {
        let cfg = &self.config;
        let (v_, t_, n_) = (input.views, input.num_frames, input.num_points);
        let stride = cfg.stride as f32;
        let tf_len = cfg.corr_levels * cfg.support() * cfg.support() * cfg.latent_dim;
        let mut out = ModelOutput {
            tracks: vec![0f32; v_ * t_ * n_ * 2],
            vis_logits: vec![0f32; v_ * t_ * n_],
            conf_logits: vec![0f32; v_ * t_ * n_],
        };
        for v in 0..v_ {
            let pyramids: Vec<FramePyramid> = (0..t_).map(|t| self.encode(input, v, t, obs)).collect();
            let mut feats = vec![0f32; n_ * tf_len];
            let mut coords = vec![0f32; t_ * n_ * 2];
            for n in 0..n_ {
                let q = &input.queries[(v * n_ + n) * 3..(v * n_ + n) * 3 + 3];
                let f = (q[0] as usize).min(t_ - 1);
                let (x, y) = (q[1] / stride, q[2] / stride);
                self.track_features(&pyramids[f], x, y, &mut feats[n * tf_len..(n + 1) * tf_len]);
                for t in 0..t_ {
                    coords[(t * n_ + n) * 2] = x;
                    coords[(t * n_ + n) * 2 + 1] = y;
                }
            }
            let mut vis = vec![0f32; t_ * n_];
            let mut conf = vec![0f32; t_ * n_];
            let pyrs: Vec<&FramePyramid> = pyramids.iter().collect();
            let ctx = WindowContext {
                pyramids: &pyrs,
                track_feats: &feats,
                cameras: None,
                views: 1,
                frames: t_,
                points: n_,
                index: 0,
                first_view: v,
            };
            let mut state = WindowState {
                coords: &mut coords,
                vis: &mut vis,
                conf: &mut conf,
            };
            self.run_window(&ctx, &mut state, input.iters, obs)?;
            for i in 0..t_ * n_ {
                out.tracks[(v * t_ * n_ + i) * 2] = coords[i * 2] * stride;
                out.tracks[(v * t_ * n_ + i) * 2 + 1] = coords[i * 2 + 1] * stride;
                out.vis_logits[v * t_ * n_ + i] = vis[i];
                out.conf_logits[v * t_ * n_ + i] = conf[i];
            }
            obs.progress(Progress::WindowDone { total: v_ });
        }
        Ok(out)
    }
}

/// Fixed inputs of one window.
struct WindowContext<'a> {
    /// `[V][S]` pyramids (view-major).
    pyramids: &'a [&'a FramePyramid],
    /// `[V][N][levels][side^2][C]`, zero for masked queries.
    track_feats: &'a [f32],
    /// `[S][V]` cameras (frame-major), when the camera embedding is on.
    cameras: Option<&'a [Camera]>,
    views: usize,
    frames: usize,
    points: usize,
    index: usize,
    first_view: usize,
}

/// What the iterations update: `[V][S][N][2]` feature-unit coordinates and
/// `[V][S][N]` logits.
struct WindowState<'a> {
    coords: &'a mut [f32],
    vis: &'a mut [f32],
    conf: &'a mut [f32],
}

impl Model {
    fn run_window(&self, ctx: &WindowContext, st: &mut WindowState, iters: usize, obs: &mut dyn Observer) -> Result<()> {
        let cfg = &self.config;
        let (v_, s_, n_) = (ctx.views, ctx.frames, ctx.points);
        let d = cfg.input_dim();
        let stride = cfg.stride as f32;
        let stages = obs.wants_stages();
        let w = ctx.index;
        let time_emb = resample_time_embedding(self.time_emb.data(), cfg.window_len, d, s_);
        let c2w = ctx.cameras.map(|c| normalized_camera_to_world(c, v_));
        if stages {
            let px: Vec<f32> = st.coords.iter().map(|c| c * stride).collect();
            obs.stage(&format!("window{w}_coords_in"), ctx.first_view, &[v_, s_, n_, 2], &px);
        }
        let rows = v_ * n_ * s_;
        let mut x = vec![0f32; rows * d];
        for it in 0..iters {
            self.correlation_features(ctx, st.coords, &mut x);
            // vis, conf logits and motion features; rows are (v, n, s).
            let (mw, mh) = (
                (cfg.model_resolution[1] / cfg.stride) as f64,
                (cfg.model_resolution[0] / cfg.stride) as f64,
            );
            for v in 0..v_ {
                for n in 0..n_ {
                    for s in 0..s_ {
                        let r = (v * n_ + n) * s_ + s;
                        let o = (v * s_ + s) * n_ + n;
                        let row = &mut x[r * d..(r + 1) * d];
                        row[0] = st.vis[o];
                        row[1] = st.conf[o];
                        let c = |ss: usize, k: usize| st.coords[((v * s_ + ss) * n_ + n) * 2 + k] as f64;
                        let mut m = [0f64; 4];
                        if s + 1 < s_ {
                            m[0] = (c(s, 0) - c(s + 1, 0)) / mw;
                            m[1] = (c(s, 1) - c(s + 1, 1)) / mh;
                        }
                        if s > 0 {
                            m[2] = (c(s, 0) - c(s - 1, 0)) / mw;
                            m[3] = (c(s, 1) - c(s - 1, 1)) / mh;
                        }
                        let off = 2 + cfg.corr_levels * CORR_EMB;
                        motion_encoding(m, &mut row[off..off + MOTION_DIM]);
                        for (a, b) in row.iter_mut().zip(&time_emb[s * d..(s + 1) * d]) {
                            *a += b;
                        }
                    }
                }
            }
            if let (Some(cam), Some(cams), Some(c2w)) = (&self.camera, ctx.cameras, &c2w) {
                let mut rays = vec![0f32; rows * 6];
                for v in 0..v_ {
                    for n in 0..n_ {
                        for s in 0..s_ {
                            let r = (v * n_ + n) * s_ + s;
                            let o = (v * s_ + s) * n_ + n;
                            let k = s * v_ + v;
                            let u = (st.coords[o * 2] * stride) as f64;
                            let vv = (st.coords[o * 2 + 1] * stride) as f64;
                            let p = plucker(&cams[k], &c2w[k], u, vv);
                            for (dst, src) in rays[r * 6..r * 6 + 6].iter_mut().zip(p) {
                                *dst = src as f32;
                            }
                        }
                    }
                }
                if stages {
                    obs.stage(&format!("plucker_w{w}_i{it}"), ctx.first_view, &[v_, n_, s_, 6], &rays);
                }
                let emb = cam.forward(&rays, rows);
                for (a, b) in x.iter_mut().zip(&emb) {
                    *a += b;
                }
            }
            if stages {
                obs.stage(&format!("refiner_in_w{w}_i{it}"), ctx.first_view, &[v_, n_, s_, d], &x);
            }
            let delta = self.refiner.forward(&x, v_, n_, s_);
            if stages {
                obs.stage(&format!("refiner_out_w{w}_i{it}"), ctx.first_view, &[v_, n_, s_, REFINER_OUT], &delta);
            }
            for v in 0..v_ {
                for n in 0..n_ {
                    for s in 0..s_ {
                        let r = (v * n_ + n) * s_ + s;
                        let o = (v * s_ + s) * n_ + n;
                        st.coords[o * 2] += delta[r * 4];
                        st.coords[o * 2 + 1] += delta[r * 4 + 1];
                        st.vis[o] += delta[r * 4 + 2];
                        st.conf[o] += delta[r * 4 + 3];
                    }
                }
            }
            if stages {
                let px: Vec<f32> = st.coords.iter().map(|c| c * stride).collect();
                obs.stage(&format!("window{w}_coords_i{it}"), ctx.first_view, &[v_, s_, n_, 2], &px);
                obs.stage(&format!("window{w}_vis_logit_i{it}"), ctx.first_view, &[v_, s_, n_], st.vis);
                obs.stage(&format!("window{w}_conf_logit_i{it}"), ctx.first_view, &[v_, s_, n_], st.conf);
            }
        }
        Ok(())
    }

    /// Writes the `corr_levels * 256` correlation features of every (v, n, s)
    /// row of `x` (columns 2..).
    fn correlation_features(&self, ctx: &WindowContext, coords: &[f32], x: &mut [f32]) {
        let cfg = &self.config;
        let (v_, s_, n_) = (ctx.views, ctx.frames, ctx.points);
        let d = cfg.input_dim();
        let side = cfg.support();
        let g = side * side;
        let vol = g * g;
        let c = cfg.latent_dim;
        let tf_len = cfg.corr_levels * g * c;
        let rows = v_ * n_ * s_;
        let padding = self.padding();
        let mut volumes = vec![0f32; CORR_CHUNK_ROWS.min(rows) * vol];
        let mut emb = Vec::new();
        for l in 0..cfg.corr_levels {
            let scale = 1.0 / (1u32 << l) as f32;
            let mut r0 = 0;
            while r0 < rows {
                let nr = CORR_CHUNK_ROWS.min(rows - r0);
                let vols = &mut volumes[..nr * vol];
                for_each_chunk(vols, vol * 8, |chunk_i, chunk| {
                    let mut target = vec![0f32; g * c];
                    for (j, out) in chunk.chunks_exact_mut(vol).enumerate() {
                        let r = r0 + chunk_i * 8 + j;
                        let (v, n, s) = (r / (n_ * s_), (r / s_) % n_, r % s_);
                        let o = (v * s_ + s) * n_ + n;
                        let pyr = ctx.pyramids[v * s_ + s];
                        let (cx, cy) = (coords[o * 2] * scale, coords[o * 2 + 1] * scale);
                        sample_support(pyr, l, cx, cy, cfg.corr_radius, padding, &mut target);
                        let tf = &ctx.track_feats[(v * n_ + n) * tf_len + l * g * c..][..g * c];
                        correlation_volume(&target, tf, c, side, out);
                    }
                });
                self.corr_mlp.forward(vols, nr, &mut emb);
                for j in 0..nr {
                    let r = r0 + j;
                    let dst = &mut x[r * d + 2 + l * CORR_EMB..r * d + 2 + (l + 1) * CORR_EMB];
                    dst.copy_from_slice(&emb[j * CORR_EMB..(j + 1) * CORR_EMB]);
                }
                r0 += nr;
            }
        }
    }
}
