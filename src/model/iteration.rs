//! One window's refinement iterations: correlation features, motion and
//! time embeddings, the camera embedding, the refiner, and the update of
//! coordinates and logits.

use std::ops::Range;

use kernels::gemm::Precision;
use kernels::par::for_each_chunk_with;

use super::camera::{normalized_camera_to_world, plucker};
use super::correlation::correlation_volumes;
use super::embeddings::{motion_encoding, resample_time_embedding};
use super::features::{FramePyramid, SampleScratch};
use super::refiner::{RefinerScratch, REFINER_OUT};
use super::{timed, Model, Observer};
use crate::config::{CORR_EMB, MOTION_DIM};
use crate::error::Result;
use crate::geometry::PinholeCamera;

/// Rows of correlation volumes embedded per GEMM (bounds scratch memory).
const CORR_CHUNK_ROWS: usize = 512;
/// Rows (point-frames) of refiner input built and embedded at a time: the
/// input is 1,110 values wide, so this bounds its buffer to ~4.5 MB
/// whatever the number of points. (The unit tests run one point at a time,
/// so that the golden fixtures' few points cross run boundaries.)
#[cfg(not(test))]
const INPUT_ROWS: usize = 1024;
#[cfg(test)]
const INPUT_ROWS: usize = 1;

/// Fixed inputs of one window.
pub(super) struct WindowContext<'a> {
    /// `[V][S]` pyramids (view-major).
    pub(super) pyramids: &'a [&'a FramePyramid],
    /// `[V][N][levels][side^2][C]`, zero for masked queries.
    pub(super) track_feats: &'a [f32],
    /// `[S][V]` cameras (frame-major), when the camera embedding is on.
    pub(super) cameras: Option<&'a [PinholeCamera]>,
    pub(super) views: usize,
    pub(super) frames: usize,
    pub(super) points: usize,
    pub(super) index: usize,
    pub(super) first_view: usize,
    /// How the correlation volumes, the correlation MLP and the refiner
    /// multiply.
    pub(super) precision: Precision,
}

/// What the iterations update: `[V][S][N][2]` feature-unit coordinates and
/// `[V][S][N]` logits.
pub(super) struct WindowState<'a> {
    pub(super) coords: &'a mut [f32],
    pub(super) vis: &'a mut [f32],
    pub(super) conf: &'a mut [f32],
}

impl Model {
    pub(super) fn run_window(
        &self,
        ctx: &WindowContext,
        st: &mut WindowState,
        iters: usize,
        obs: &mut dyn Observer,
    ) -> Result<()> {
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
            obs.stage(
                &format!("window{w}_coords_in"),
                ctx.first_view,
                &[v_, s_, n_, 2],
                &px,
            );
        }
        let rows = v_ * n_ * s_;
        // The refiner's input is built and embedded a run of points of one
        // view at a time (rows (n, s) of those points): W2's whole input
        // was 85 MB, one view's 21 MB. The full tensor is assembled only for
        // observers that want the stages.
        let view_rows = n_ * s_;
        let run = (INPUT_ROWS / s_).max(1);
        let mut stage_x = if stages {
            vec![0f32; rows * d]
        } else {
            Vec::new()
        };
        let mut stage_rays = if stages && self.camera.is_some() && ctx.cameras.is_some() {
            vec![0f32; rows * 6]
        } else {
            Vec::new()
        };
        let mut scratch = RefinerScratch::default();
        for it in 0..iters {
            for v in 0..v_ {
                // At least one run per view, empty without points: it also
                // writes the view's virtual tokens.
                for n0 in (0..n_.max(1)).step_by(run) {
                    let pts = n0..(n0 + run).min(n_);
                    let at = v * view_rows + n0 * s_;
                    // view_input writes every value of x (logits, correlation,
                    // motion columns; then adds time and camera embeddings).
                    let mut x = scratch.take_input(pts.len() * s_ * d);
                    self.view_input(
                        ctx,
                        st,
                        v,
                        pts.clone(),
                        &time_emb,
                        c2w.as_deref(),
                        &mut x,
                        obs,
                    );
                    if stages {
                        stage_x[at * d..at * d + x.len()].copy_from_slice(&x);
                        if !stage_rays.is_empty() {
                            let rays = self.view_rays(ctx, st, v, pts.clone(), c2w.as_deref());
                            stage_rays[at * 6..at * 6 + rays.len()].copy_from_slice(&rays);
                        }
                    }
                    timed(obs, "refiner", || {
                        self.refiner.embed_view(
                            &x,
                            v,
                            pts.clone(),
                            v_,
                            n_,
                            s_,
                            &mut scratch,
                            ctx.precision,
                        )
                    });
                    scratch.put_input(x);
                }
            }
            if stages {
                if !stage_rays.is_empty() {
                    obs.stage(
                        &format!("plucker_w{w}_i{it}"),
                        ctx.first_view,
                        &[v_, n_, s_, 6],
                        &stage_rays,
                    );
                }
                obs.stage(
                    &format!("refiner_in_w{w}_i{it}"),
                    ctx.first_view,
                    &[v_, n_, s_, d],
                    &stage_x,
                );
            }
            let delta = timed(obs, "refiner", || {
                self.refiner
                    .forward_embedded(v_, n_, s_, &mut scratch, ctx.precision)
            });
            obs.work("refiner", self.refiner.flops(v_, n_, s_));
            if stages {
                obs.stage(
                    &format!("refiner_out_w{w}_i{it}"),
                    ctx.first_view,
                    &[v_, n_, s_, REFINER_OUT],
                    &delta,
                );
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
                obs.stage(
                    &format!("window{w}_coords_i{it}"),
                    ctx.first_view,
                    &[v_, s_, n_, 2],
                    &px,
                );
                obs.stage(
                    &format!("window{w}_vis_logit_i{it}"),
                    ctx.first_view,
                    &[v_, s_, n_],
                    st.vis,
                );
                obs.stage(
                    &format!("window{w}_conf_logit_i{it}"),
                    ctx.first_view,
                    &[v_, s_, n_],
                    st.conf,
                );
            }
        }
        Ok(())
    }

    /// Writes the refiner input of view `v`'s points `pts` into `x`
    /// (`[pts][S][input_dim]`): logits, correlation features, motion and
    /// time embeddings, and the camera embedding when the model has one.
    #[allow(clippy::too_many_arguments)]
    fn view_input(
        &self,
        ctx: &WindowContext,
        st: &WindowState,
        v: usize,
        pts: Range<usize>,
        time_emb: &[f32],
        c2w: Option<&[glam::DMat4]>,
        x: &mut [f32],
        obs: &mut dyn Observer,
    ) {
        let cfg = &self.config;
        let (s_, n_) = (ctx.frames, ctx.points);
        let d = cfg.input_dim();
        timed(obs, "correlation", || {
            self.correlation_features(ctx, v, pts.clone(), st.coords, x)
        });
        obs.work(
            "correlation",
            (pts.len() * s_ * cfg.corr_levels) as f64
                * self.corr_mlp.flops_per_volume(cfg.latent_dim),
        );
        // vis, conf logits and motion features; rows are (n, s).
        let (mw, mh) = (
            (cfg.model_resolution[1] / cfg.stride) as f64,
            (cfg.model_resolution[0] / cfg.stride) as f64,
        );
        for n in pts.clone() {
            for s in 0..s_ {
                let r = (n - pts.start) * s_ + s;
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
        if let (Some(cam), Some(_)) = (&self.camera, ctx.cameras) {
            #[cfg(not(target_arch = "wasm32"))]
            let cam_start = std::time::Instant::now();
            let rays = self.view_rays(ctx, st, v, pts.clone(), c2w);
            cam.add_to(&rays, pts.len() * s_, x);
            #[cfg(not(target_arch = "wasm32"))]
            obs.timing("camera", cam_start.elapsed().as_secs_f64());
        }
    }

    /// The Plücker rays `[pts][S][6]` of the current coordinates of view
    /// `v`'s points `pts`.
    fn view_rays(
        &self,
        ctx: &WindowContext,
        st: &WindowState,
        v: usize,
        pts: Range<usize>,
        c2w: Option<&[glam::DMat4]>,
    ) -> Vec<f32> {
        let (v_, s_, n_) = (ctx.views, ctx.frames, ctx.points);
        let stride = self.config.stride as f32;
        let (Some(cams), Some(c2w)) = (ctx.cameras, c2w) else {
            return Vec::new();
        };
        let mut rays = vec![0f32; pts.len() * s_ * 6];
        for n in pts.clone() {
            for s in 0..s_ {
                let r = (n - pts.start) * s_ + s;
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
        rays
    }

    /// Writes the `corr_levels * 256` correlation features of view `v`'s
    /// points `pts` into their (n, s) rows of `x` (columns 2..).
    fn correlation_features(
        &self,
        ctx: &WindowContext,
        v: usize,
        pts: Range<usize>,
        coords: &[f32],
        x: &mut [f32],
    ) {
        let cfg = &self.config;
        let (s_, n_) = (ctx.frames, ctx.points);
        let d = cfg.input_dim();
        let side = cfg.support();
        let g = side * side;
        let vol = g * g;
        let c = cfg.latent_dim;
        let tf_len = cfg.corr_levels * g * c;
        let rows = pts.len() * s_;
        let padding = self.padding();
        // Whole runs of frames per chunk (rows are (v, n, s)).
        let chunk_rows = (CORR_CHUNK_ROWS / s_).max(1) * s_;
        let mut volumes = vec![0f32; chunk_rows.min(rows) * vol];
        let mut emb = Vec::new();
        for l in 0..cfg.corr_levels {
            let scale = 1.0 / (1u32 << l) as f32;
            let mut r0 = 0;
            while r0 < rows {
                let nr = chunk_rows.min(rows - r0);
                let vols = &mut volumes[..nr * vol];
                // Rows are (n, s): each run of s_ rows shares one query's
                // track features, so one GEMM per run (targets of every frame
                // against the packed track features).
                debug_assert_eq!(r0 % s_, 0);
                // One targets buffer per worker, not per run: every value is
                // written by sample_grid before the GEMM reads it.
                let new_targets = || (vec![0f32; s_ * g * c], SampleScratch::default());
                for_each_chunk_with(vols, vol * s_, new_targets, |scratch, run, chunk| {
                    let (targets, sampling) = scratch;
                    let n = pts.start + (r0 + run * s_) / s_;
                    for s in 0..s_ {
                        let o = (v * s_ + s) * n_ + n;
                        let pyr = ctx.pyramids[v * s_ + s];
                        let (cx, cy) = (coords[o * 2] * scale, coords[o * 2 + 1] * scale);
                        let t = &mut targets[s * g * c..(s + 1) * g * c];
                        pyr.sample_grid(l, cx, cy, cfg.corr_radius, padding, sampling, t);
                    }
                    let tf = &ctx.track_feats[(v * n_ + n) * tf_len + l * g * c..][..g * c];
                    correlation_volumes(targets, tf, c, g, chunk, ctx.precision);
                });
                self.corr_mlp.forward(vols, nr, &mut emb, ctx.precision);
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

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use crate::config::ModelConfig;
    use crate::io::npz::NpzReader;
    use crate::weights::{formula::formula_store, load_safetensors_file};
    use crate::{Resolution, Scene, TrackOptions, Tracker};

    /// The golden cases end to end with the refiner input built one point
    /// at a time (`INPUT_ROWS` is 1 here): the same tracks as the
    /// reference's, within the golden tests' tolerance.
    #[test]
    fn refiner_input_built_a_point_at_a_time_gives_the_golden_tracks() {
        for name in ["mvtap_tiny", "mvtap_full", "cotracker3_full"] {
            let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("fixtures")
                .join(name);
            let json: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(dir.join("case.json")).unwrap())
                    .unwrap();
            let config: ModelConfig = serde_json::from_value(json["config"].clone()).unwrap();
            let weights = match json["weights"].as_str().unwrap() {
                "formula" => formula_store(&config).unwrap(),
                file => load_safetensors_file(&dir.join(file)).unwrap(),
            };
            let scene = Scene::from_npz(&dir.join("input.npz")).unwrap();
            let options = TrackOptions {
                iters: json["iters"].as_u64().unwrap() as usize,
                resolution: Resolution::Native,
                ..Default::default()
            };
            let out = Tracker::with_config(&weights, &config)
                .unwrap()
                .track(&scene, &options)
                .unwrap();
            let want = NpzReader::open(dir.join("expected.npz"))
                .unwrap()
                .read_f32("tracks")
                .unwrap();
            assert_eq!(out.tracks.len(), want.data.len(), "{name}");
            let worst = out
                .tracks
                .iter()
                .zip(&want.data)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            // tests/common's TRACK_TOL.
            assert!(
                worst <= 2e-3,
                "{name}: tracks {worst} px from the reference"
            );
        }
    }
}
