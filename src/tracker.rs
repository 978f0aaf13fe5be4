//! The public tracking API: a [`Tracker`] built from weights runs on a
//! [`Scene`] and returns [`Tracks`].
//!
//! Conventions: pixel centres are at integer coordinates (pixel (i, j)
//! covers [j-0.5, j+0.5] x [i-0.5, i+0.5]); points are (x, y), x right and
//! y down; intrinsics are pinhole K in pixels (only fx, fy, cx, cy are
//! read); extrinsics are 4x4 world-to-camera matrices [R | t].

use glam::DMat4;

use crate::config::{Family, ModelConfig};
use crate::error::{Error, Result};
use crate::model::camera::Camera;
use crate::model::{FrameSource, Model, ModelInput, NoObserver, Observer};
use crate::weights::WeightStore;

/// A multi-view video with its cameras and query points.
#[derive(Debug, Clone)]
pub struct Scene {
    /// `[V][T][H][W][3]` RGB bytes.
    pub video: Vec<u8>,
    /// `[V][N][3]` queries (t, x, y): frame index (truncated to an integer;
    /// `T` marks "not queried in this view") and pixel coordinates.
    pub queries: Vec<f32>,
    /// `[V][T][3][3]` pinhole intrinsics in pixels; required by MV-TAP with
    /// the camera embedding, optional otherwise.
    pub intrinsics: Option<Vec<f32>>,
    /// `[V][T][4][4]` world-to-camera extrinsics (row-major).
    pub extrinsics: Option<Vec<f32>>,
    pub views: usize,
    pub frames: usize,
    pub height: usize,
    pub width: usize,
    pub points: usize,
}

/// Tracking results, at the scene's own resolution.
#[derive(Debug, Clone)]
pub struct Tracks {
    /// `[V][T][N][2]` (x, y) pixels.
    pub tracks: Vec<f32>,
    /// `[V][T][N]` probability that the point is visible (sigmoid of the logit).
    pub visibility: Vec<f32>,
    /// `[V][T][N]` probability that the estimate is within a few pixels.
    pub confidence: Vec<f32>,
    pub views: usize,
    pub frames: usize,
    pub points: usize,
}

/// The resolution the model runs at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Resolution {
    /// The configuration's `model_resolution` (what the weights were trained
    /// at): frames are resized bilinearly (align_corners=True), queries and
    /// intrinsics scaled, results mapped back.
    #[default]
    Model,
    /// The frames as given; H and W must be divisible by the stride.
    Native,
    /// A chosen size (height, width), each divisible by the stride.
    Fixed { height: usize, width: usize },
}

impl std::str::FromStr for Resolution {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "model" => Ok(Resolution::Model),
            "native" => Ok(Resolution::Native),
            _ => {
                let (h, w) = s
                    .split_once('x')
                    .ok_or_else(|| format!("resolution `{s}` is not model, native or HxW"))?;
                let p = |v: &str| {
                    v.parse::<usize>()
                        .map_err(|_| format!("resolution `{s}` is not model, native or HxW"))
                };
                Ok(Resolution::Fixed {
                    height: p(h)?,
                    width: p(w)?,
                })
            }
        }
    }
}

/// Options of one tracking run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrackOptions {
    /// Refinement iterations per window (the released models use 4).
    pub iters: usize,
    pub resolution: Resolution,
}

impl Default for TrackOptions {
    fn default() -> Self {
        Self {
            iters: 4,
            resolution: Resolution::Model,
        }
    }
}

/// A tracker: the network and its configuration.
pub struct Tracker {
    model: Model,
}

/// Tolerance on R^T R = I and the last row of an extrinsic matrix.
const RIGID_TOL: f64 = 1e-3;

impl Tracker {
    /// Builds the network from a weight store (configuration from its
    /// metadata, else inferred from the tensor shapes).
    pub fn new(weights: &WeightStore) -> Result<Self> {
        let config = weights.config()?;
        Self::with_config(weights, &config)
    }

    /// Builds the network with an explicit configuration.
    pub fn with_config(weights: &WeightStore, config: &ModelConfig) -> Result<Self> {
        Ok(Self {
            model: Model::load(weights, config)?,
        })
    }

    /// Memory-maps a `.safetensors` file or a PyTorch checkpoint (`.pth`,
    /// `.pt`, `.ckpt`) and builds the tracker.
    #[cfg(feature = "mmap")]
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        Self::new(&crate::checkpoint::load_any(path)?)
    }

    /// The configuration in use.
    pub fn config(&self) -> &ModelConfig {
        &self.model.config
    }

    /// Tracks the scene's queries.
    pub fn track(&self, scene: &Scene, options: &TrackOptions) -> Result<Tracks> {
        self.track_with_observer(scene, options, &mut NoObserver)
    }

    /// Tracks, reporting progress and stage tensors to `observer`.
    pub fn track_with_observer(
        &self,
        scene: &Scene,
        options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> Result<Tracks> {
        let cfg = &self.model.config;
        scene.validate()?;
        if options.iters == 0 {
            return Err(Error::Input("iters must be at least 1".into()));
        }
        let (h, w) = match options.resolution {
            Resolution::Native => (scene.height, scene.width),
            Resolution::Model => (cfg.model_resolution[0], cfg.model_resolution[1]),
            Resolution::Fixed { height, width } => (height, width),
        };
        if h == 0 || w == 0 || h % cfg.stride != 0 || w % cfg.stride != 0 {
            return Err(Error::Input(format!(
                "the model runs at {h}x{w}, which must be positive and divisible by the stride {}{}",
                cfg.stride,
                if options.resolution == Resolution::Native {
                    " (use --resolution model or HxW to resize)"
                } else {
                    ""
                }
            )));
        }
        let min = self.model.min_frame_side();
        if h < min || w < min {
            return Err(Error::Input(format!(
                "the model runs at {h}x{w}, too small for {} pyramid levels: each side needs at least {min} pixels",
                cfg.corr_levels
            )));
        }
        // Scale factors of the align_corners=True resize: u' = u * s.
        let sx = if scene.width > 1 {
            (w as f64 - 1.0) / (scene.width as f64 - 1.0)
        } else {
            1.0
        };
        let sy = if scene.height > 1 {
            (h as f64 - 1.0) / (scene.height as f64 - 1.0)
        } else {
            1.0
        };
        let cameras = match (&scene.intrinsics, &scene.extrinsics) {
            (Some(k), Some(e)) => Some(scene_cameras(k, e, sx, sy)),
            _ if cfg.uses_camera() => {
                return Err(Error::Input(
                    "this MV-TAP model uses the camera embedding: the scene needs intrinsics and extrinsics".into(),
                ))
            }
            _ => None,
        };
        let mut queries = scene.queries.clone();
        for q in queries.chunks_exact_mut(3) {
            q[1] = (q[1] as f64 * sx) as f32;
            q[2] = (q[2] as f64 * sy) as f32;
        }
        let frames = ResizedFrames {
            scene,
            height: h,
            width: w,
        };
        let input = ModelInput {
            frames: &frames,
            views: scene.views,
            num_frames: scene.frames,
            height: h,
            width: w,
            queries: &queries,
            num_points: scene.points,
            cameras: if cfg.uses_camera() {
                cameras.as_deref()
            } else {
                None
            },
            iters: options.iters,
        };
        let out = self.model.forward(&input, observer)?;
        let mut tracks = out.tracks;
        for p in tracks.chunks_exact_mut(2) {
            p[0] = (p[0] as f64 / sx) as f32;
            p[1] = (p[1] as f64 / sy) as f32;
        }
        let sig = |x: &f32| kernels::activation::sigmoid(*x);
        Ok(Tracks {
            tracks,
            visibility: out.vis_logits.iter().map(sig).collect(),
            confidence: out.conf_logits.iter().map(sig).collect(),
            views: scene.views,
            frames: scene.frames,
            points: scene.points,
        })
    }

    /// Encoder FLOPs for one `h` x `w` frame (benchmarks).
    pub fn encoder_flops(&self, h: usize, w: usize) -> f64 {
        self.model.encoder_flops(h, w)
    }

    /// Bytes of weight copies packed for the kernels at load (counted in
    /// memory figures; f32 weights themselves stay memory-mapped).
    pub fn packed_bytes(&self) -> usize {
        self.model.packed_bytes()
    }

    /// The model family.
    pub fn family(&self) -> Family {
        self.model.config.family
    }
}

/// Cameras `[V][T]` with intrinsics scaled to the model resolution.
fn scene_cameras(k: &[f32], e: &[f32], sx: f64, sy: f64) -> Vec<Camera> {
    k.chunks_exact(9)
        .zip(e.chunks_exact(16))
        .map(|(k, e)| {
            let m: Vec<f64> = e.iter().map(|&v| v as f64).collect();
            Camera {
                fx: k[0] as f64 * sx,
                fy: k[4] as f64 * sy,
                cx: k[2] as f64 * sx,
                cy: k[5] as f64 * sy,
                world_to_camera: DMat4::from_cols_slice(&m).transpose(),
            }
        })
        .collect()
}

/// Frames resized one at a time from the scene's bytes.
struct ResizedFrames<'a> {
    scene: &'a Scene,
    height: usize,
    width: usize,
}

impl FrameSource for ResizedFrames<'_> {
    fn frame(&self, view: usize, t: usize, out: &mut [f32]) {
        let s = self.scene;
        let n = s.height * s.width * 3;
        let src = &s.video[(view * s.frames + t) * n..(view * s.frames + t + 1) * n];
        if (self.height, self.width) == (s.height, s.width) {
            for (o, &b) in out.iter_mut().zip(src) {
                *o = b as f32;
            }
        } else {
            kernels::resize::resize_bilinear_u8_hwc(
                src,
                s.height,
                s.width,
                3,
                self.height,
                self.width,
                out,
            );
        }
    }
}

impl Scene {
    /// Checks shapes, values and cameras; every problem is an `Error::Input`.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Input(m));
        let (v, t, h, w, n) = (
            self.views,
            self.frames,
            self.height,
            self.width,
            self.points,
        );
        if v == 0 || t == 0 || h == 0 || w == 0 || n == 0 {
            return bad(format!("empty scene: V={v} T={t} H={h} W={w} N={n}"));
        }
        let need = v.checked_mul(t).and_then(|x| x.checked_mul(h * w * 3));
        if need != Some(self.video.len()) {
            return bad(format!(
                "video has {} bytes, expected V*T*H*W*3 = {v}*{t}*{h}*{w}*3",
                self.video.len()
            ));
        }
        if self.queries.len() != v * n * 3 {
            return bad(format!(
                "queries have {} values, expected V*N*3 = {v}*{n}*3",
                self.queries.len()
            ));
        }
        for (i, q) in self.queries.chunks_exact(3).enumerate() {
            let (view, point) = (i / n, i % n);
            if !q.iter().all(|x| x.is_finite()) {
                return bad(format!(
                    "query {point} of view {view} has a non-finite value {q:?}"
                ));
            }
            if q[0] < 0.0 || q[0].trunc() as usize > t {
                return bad(format!(
                    "query {point} of view {view} is at frame {}, outside [0, {t}] ({t} marks not queried)",
                    q[0]
                ));
            }
            let inside =
                q[1] >= -0.5 && q[1] <= w as f32 - 0.5 && q[2] >= -0.5 && q[2] <= h as f32 - 0.5;
            if (q[0].trunc() as usize) < t && !inside {
                return bad(format!(
                    "query {point} of view {view} at ({}, {}) lies outside the {w}x{h} frame",
                    q[1], q[2]
                ));
            }
        }
        match (&self.intrinsics, &self.extrinsics) {
            (None, None) => Ok(()),
            (Some(k), Some(e)) => self.validate_cameras(k, e),
            _ => bad("intrinsics and extrinsics must be given together".into()),
        }
    }

    fn validate_cameras(&self, k: &[f32], e: &[f32]) -> Result<()> {
        let bad = |m: String| Err(Error::Input(m));
        let (v, t) = (self.views, self.frames);
        if k.len() != v * t * 9 {
            return bad(format!(
                "intrinsics have {} values, expected V*T*3*3 = {v}*{t}*9",
                k.len()
            ));
        }
        if e.len() != v * t * 16 {
            return bad(format!(
                "extrinsics have {} values, expected V*T*4*4 = {v}*{t}*16",
                e.len()
            ));
        }
        for (i, kk) in k.chunks_exact(9).enumerate() {
            let (view, frame) = (i / t, i % t);
            if !kk.iter().all(|x| x.is_finite()) || kk[0] == 0.0 || kk[4] == 0.0 {
                return bad(format!(
                    "intrinsics of view {view} frame {frame} are singular or non-finite: {kk:?}"
                ));
            }
        }
        for (i, m) in e.chunks_exact(16).enumerate() {
            let (view, frame) = (i / t, i % t);
            let at = |r: usize, c: usize| m[r * 4 + c] as f64;
            if !m.iter().all(|x| x.is_finite()) {
                return bad(format!(
                    "extrinsics of view {view} frame {frame} are not finite"
                ));
            }
            let last_ok = at(3, 0).abs() < RIGID_TOL
                && at(3, 1).abs() < RIGID_TOL
                && at(3, 2).abs() < RIGID_TOL
                && (at(3, 3) - 1.0).abs() < RIGID_TOL;
            let mut err: f64 = 0.0;
            for a in 0..3 {
                for b in 0..3 {
                    let dotp: f64 = (0..3).map(|r| at(r, a) * at(r, b)).sum();
                    err = err.max((dotp - if a == b { 1.0 } else { 0.0 }).abs());
                }
            }
            let det = at(0, 0) * (at(1, 1) * at(2, 2) - at(1, 2) * at(2, 1))
                - at(0, 1) * (at(1, 0) * at(2, 2) - at(1, 2) * at(2, 0))
                + at(0, 2) * (at(1, 0) * at(2, 1) - at(1, 1) * at(2, 0));
            if !last_ok || err > RIGID_TOL || det <= 0.0 {
                return bad(format!(
                    "extrinsics of view {view} frame {frame} are not a rigid world-to-camera transform [R|t; 0 0 0 1] (|R^T R - I| = {err:.2e}, det R = {det:.3})"
                ));
            }
        }
        Ok(())
    }

    /// Reads a scene npz (`video` u8 (V,T,H,W,3), `queries` (V,N,3),
    /// optional `intrinsics` (V,T,3,3) and `extrinsics` (V,T,4,4)).
    #[cfg(feature = "npz")]
    pub fn from_npz(path: &std::path::Path) -> Result<Self> {
        let mut z = crate::io::npz::NpzReader::open(path)?;
        let video = z.read_u8("video")?;
        let queries = z.read_f32("queries")?;
        let shape_err = |m: String| Error::Input(format!("{}: {m}", path.display()));
        let [v, t, h, w, c]: [usize; 5] = video.shape.as_slice().try_into().map_err(|_| {
            shape_err(format!(
                "video has shape {:?}, expected (V,T,H,W,3)",
                video.shape
            ))
        })?;
        if c != 3 {
            return Err(shape_err(format!(
                "video has {c} channels, expected 3 (RGB)"
            )));
        }
        if queries.shape.len() != 3 || queries.shape[0] != v || queries.shape[2] != 3 {
            return Err(shape_err(format!(
                "queries have shape {:?}, expected ({v},N,3)",
                queries.shape
            )));
        }
        let n = queries.shape[1];
        let mut cams = [None, None];
        for (slot, (name, tail)) in cams
            .iter_mut()
            .zip([("intrinsics", [3usize, 3]), ("extrinsics", [4, 4])])
        {
            if z.contains(name) {
                let a = z.read_f32(name)?;
                if a.shape != [v, t, tail[0], tail[1]] {
                    return Err(shape_err(format!(
                        "{name} have shape {:?}, expected ({v},{t},{},{})",
                        a.shape, tail[0], tail[1]
                    )));
                }
                *slot = Some(a.data);
            }
        }
        let [intrinsics, extrinsics] = cams;
        let scene = Scene {
            video: video.data,
            queries: queries.data,
            intrinsics,
            extrinsics,
            views: v,
            frames: t,
            height: h,
            width: w,
            points: n,
        };
        scene.validate().map_err(|e| shape_err(e.to_string()))?;
        Ok(scene)
    }
}

impl Tracks {
    /// Writes `tracks` (V,T,N,2), `visibility` and `confidence` (V,T,N) as f32.
    #[cfg(feature = "npz")]
    pub fn write_npz(&self, path: &std::path::Path) -> Result<()> {
        let (v, t, n) = (self.views, self.frames, self.points);
        let mut z = crate::io::npz::NpzWriter::create(path)?;
        z.add_f32("tracks", &[v, t, n, 2], &self.tracks)?;
        z.add_f32("visibility", &[v, t, n], &self.visibility)?;
        z.add_f32("confidence", &[v, t, n], &self.confidence)?;
        z.finish()?;
        Ok(())
    }
}
