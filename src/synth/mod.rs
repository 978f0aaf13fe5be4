//! Synthetic multi-view scenes with exact ground truth (`mvtap synth`).
//!
//! A Kubric-like generator in pure Rust: a textured ground plane and
//! backdrop dome, 3-10 rigid textured objects (boxes, spheres, cylinders)
//! moving smoothly and passing in front of each other, seen by V calibrated
//! cameras on a hemisphere around the scene centre. Every frame of every
//! view is rasterised with a z-buffer, perspective-correct solid textures,
//! Lambert plus ambient shading and supersampling. N physical surface
//! points are tracked exactly: their 3D positions, projections and
//! visibility in every view and frame, and one query per view.
//!
//! # Conventions
//! * World: z up, ground plane z = 0, lengths in world units.
//! * Cameras: OpenCV (x right, y down, z forward); extrinsics are 4x4
//!   world-to-camera `[R | t; 0 0 0 1]`; intrinsics
//!   `[[f, 0, cx], [0, f, cy], [0, 0, 1]]` in pixels.
//! * Pixel (i, j) covers [j - 0.5, j + 0.5] x [i - 0.5, i + 0.5]: pixel
//!   centres sit at integer coordinates; points are (x, y), x right, y down.
//! * A query frame equal to T marks a point never visible in that view.
//!
//! # Determinism
//! All random draws come from seeded SplitMix64 streams in a fixed order,
//! transcendental functions from `libm`, and parallel work (rayon, feature
//! `threads`) only maps independent frames and image bands; so the same
//! parameters give byte-identical output on any machine and thread count.

mod camera;
mod raster;
mod rng;
mod scene;
mod sensor;
mod shadow;
mod texture;
mod truth;

pub use camera::{Extrinsic, ViewRig, TARGET};
pub use scene::{Object, Pose, Shape, DOME_RADIUS, GROUND_POINT_RADIUS};
pub use texture::{Pattern, Texture};

use glam::{DMat3, DVec2};
use serde::{Deserialize, Serialize};

use raster::{FrameGeometry, LitFrame};
use rng::Rng;
use scene::World;
use sensor::{add_sensor_noise, CameraResponse};
use shadow::ShadowMap;

/// Errors of the generator.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// The parameters are out of range or inconsistent.
    #[error("synth: {0}")]
    Params(String),
    /// Writing the scene failed.
    #[error("synth: {path}: {reason}")]
    Write {
        /// File being written.
        path: std::path::PathBuf,
        /// What went wrong.
        reason: String,
    },
}

/// How each view's query frame is chosen for a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QueryMode {
    /// The first frame at which the point is visible in the view (TAP-Vid
    /// "first" protocol).
    #[default]
    First,
    /// A uniformly random frame among those where it is visible.
    Random,
}

/// Parameters of a synthetic scene. Angles in degrees, lengths in world
/// units; `[lo, hi]` pairs are ranges sampled uniformly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SynthParams {
    /// Seed of every random draw.
    pub seed: u64,
    /// Number of cameras V (1-64).
    pub views: usize,
    /// Number of frames T (1-10000).
    pub frames: usize,
    /// Image height H in pixels (at least 16).
    pub height: usize,
    /// Image width W in pixels (at least 16).
    pub width: usize,
    /// Number of tracked points N (1 to H * W).
    pub points: usize,
    /// Fewest rigid objects.
    pub min_objects: usize,
    /// Most rigid objects.
    pub max_objects: usize,
    /// Horizontal field of view range.
    pub fov_deg: [f64; 2],
    /// Camera distance range from the scene centre [`TARGET`].
    pub radius: [f64; 2],
    /// Angle range between consecutive views, seen from the scene centre.
    pub view_spacing_deg: [f64; 2],
    /// Camera elevation range above the ground plane.
    pub elevation_deg: [f64; 2],
    /// Whether cameras orbit slowly about the vertical during the clip.
    pub moving_cameras: bool,
    /// With `moving_cameras`, the largest azimuth a camera sweeps over the
    /// clip (each view sweeps 0.5-1 times this, in a random direction).
    pub camera_orbit_deg: f64,
    /// Supersampling factor S: S x S samples per pixel (1-8).
    pub supersample: usize,
    /// Ambient light fraction in [0, 1]; the rest is Lambertian.
    pub ambient: f64,
    /// Relative depth tolerance of the occlusion test: a point at camera
    /// depth Z is hidden when a surface lies in front at depth below
    /// Z / (1 + tolerance).
    pub depth_tolerance: f64,
    /// Fraction of points drawn on objects (the rest on the ground).
    pub object_point_fraction: f64,
    /// How query frames are chosen.
    pub query_mode: QueryMode,
    /// Size multiplier of every object (1: the default 0.3-0.9 unit half
    /// extents and radii).
    pub object_scale: f64,
    /// Frequency multiplier of the object and ground textures (above 1:
    /// finer patterns).
    pub texture_scale: f64,
    /// Multiplier of every object's spin over the clip (1: the default
    /// 0.3-3 radians; above 1: faster rotation, so surfaces turn away from
    /// the cameras sooner); 0 stops every object turning.
    pub spin_scale: f64,
    /// Illumination flicker: frame t of view v is rendered with every
    /// colour multiplied by `1 + flicker * sin(2.1 t + 1.3 v)` (clipped to
    /// [0, 255]); 0 turns it off.
    pub flicker: f64,
    /// Sensor noise, in grey levels at mid-grey: every colour sample at
    /// level `l` gets Gaussian noise of standard deviation `noise *
    /// sqrt((16 + l) / 144)` (read noise plus shot noise), drawn from the
    /// seed per view and frame, then rounded and clipped; 0 turns it off.
    pub noise: f64,
    /// Whether the objects cast shadows from the sun (onto the ground and
    /// onto each other); shadowed surfaces keep only the ambient light.
    pub shadows: bool,
    /// Strength in [0, 1] of each camera's own colour response (0: off):
    /// a gain of up to 1 +- 0.25 s, white balance 1 +- 0.1 s per channel,
    /// vignetting of 0.2 s to 0.4 s at the corners, a tone-curve exponent
    /// 1 +- 0.2 s, all drawn per view, and a per-frame exposure jitter of
    /// up to 6 s percent.
    pub camera_response: f64,
    /// Share in [0, 1] of the surfaces (the ground and each object) given a
    /// photograph-like texture: no fine grain and 0.3-1 times the base
    /// frequency, so there are regions of smooth or constant colour where a
    /// tracking window sees little texture (0: none).
    pub flat_textures: f64,
}

impl Default for SynthParams {
    fn default() -> Self {
        Self {
            seed: 0,
            views: 4,
            frames: 24,
            height: 256,
            width: 256,
            points: 256,
            min_objects: 3,
            max_objects: 10,
            fov_deg: [45.0, 65.0],
            radius: [10.0, 12.0],
            view_spacing_deg: [10.0, 45.0],
            elevation_deg: [15.0, 65.0],
            moving_cameras: false,
            camera_orbit_deg: 20.0,
            supersample: 3,
            ambient: 0.4,
            depth_tolerance: 1e-4,
            object_point_fraction: 0.7,
            query_mode: QueryMode::First,
            object_scale: 1.0,
            texture_scale: 1.0,
            spin_scale: 1.0,
            flicker: 0.0,
            noise: 0.0,
            shadows: false,
            camera_response: 0.0,
            flat_textures: 0.0,
        }
    }
}

fn check_range(name: &str, r: [f64; 2], lo: f64, hi: f64) -> Result<(), SynthError> {
    if !(r[0].is_finite() && r[1].is_finite() && lo <= r[0] && r[0] <= r[1] && r[1] <= hi) {
        return Err(SynthError::Params(format!(
            "{name} must be an increasing range within [{lo}, {hi}], got {r:?}"
        )));
    }
    Ok(())
}

impl SynthParams {
    /// Checks every parameter; the message names the offending one.
    pub fn validate(&self) -> Result<(), SynthError> {
        let err = |m: String| Err(SynthError::Params(m));
        if self.views == 0 || self.views > 64 {
            return err(format!("views must be 1-64, got {}", self.views));
        }
        if self.frames == 0 || self.frames > 10_000 {
            return err(format!("frames must be 1-10000, got {}", self.frames));
        }
        if self.height < 16 || self.width < 16 || self.height > 8192 || self.width > 8192 {
            return err(format!(
                "image size {}x{} (HxW) is out of range: each side must be 16-8192 pixels",
                self.height, self.width
            ));
        }
        let pixels = self.height * self.width;
        if self.points == 0 || self.points > pixels {
            return err(format!(
                "points must be 1 to the pixels per view ({pixels} at {}x{}), got {}",
                self.height, self.width, self.points
            ));
        }
        let bytes = self.views as u128 * self.frames as u128 * pixels as u128 * 3;
        if bytes > 8 << 30 {
            return err(format!(
                "the video would take {:.1} GiB; keep views x frames x H x W x 3 under 8 GiB",
                bytes as f64 / (1u64 << 30) as f64
            ));
        }
        if self.min_objects == 0 || self.min_objects > self.max_objects || self.max_objects > 32 {
            return err(format!(
                "objects must satisfy 1 <= min <= max <= 32, got {}-{}",
                self.min_objects, self.max_objects
            ));
        }
        check_range("fov_deg", self.fov_deg, 1.0, 170.0)?;
        check_range("radius", self.radius, 2.0, 30.0)?;
        check_range("view_spacing_deg", self.view_spacing_deg, 0.0, 180.0)?;
        check_range("elevation_deg", self.elevation_deg, 0.0, 80.0)?;
        if !(self.camera_orbit_deg.is_finite() && self.camera_orbit_deg.abs() <= 360.0) {
            return err(format!(
                "camera_orbit_deg must be within [-360, 360], got {}",
                self.camera_orbit_deg
            ));
        }
        if self.supersample == 0 || self.supersample > 8 {
            return err(format!("supersample must be 1-8, got {}", self.supersample));
        }
        if !(0.0..=1.0).contains(&self.ambient) {
            return err(format!("ambient must be in [0, 1], got {}", self.ambient));
        }
        if !(0.0..=0.1).contains(&self.depth_tolerance) {
            return err(format!(
                "depth_tolerance must be in [0, 0.1], got {}",
                self.depth_tolerance
            ));
        }
        for (name, x) in [
            ("object_scale", self.object_scale),
            ("texture_scale", self.texture_scale),
        ] {
            if !(0.1..=10.0).contains(&x) {
                return err(format!("{name} must be in [0.1, 10], got {x}"));
            }
        }
        if !(0.0..=10.0).contains(&self.spin_scale) {
            return err(format!(
                "spin_scale must be in [0, 10], got {}",
                self.spin_scale
            ));
        }
        if !(0.0..=50.0).contains(&self.noise) {
            return err(format!(
                "noise must be in [0, 50] grey levels, got {}",
                self.noise
            ));
        }
        if !(0.0..=1.0).contains(&self.camera_response) {
            return err(format!(
                "camera_response must be in [0, 1], got {}",
                self.camera_response
            ));
        }
        if !(0.0..=1.0).contains(&self.flat_textures) {
            return err(format!(
                "flat_textures must be in [0, 1], got {}",
                self.flat_textures
            ));
        }
        if !(0.0..=0.9).contains(&self.flicker) {
            return err(format!("flicker must be in [0, 0.9], got {}", self.flicker));
        }
        if !(0.0..=1.0).contains(&self.object_point_fraction) {
            return err(format!(
                "object_point_fraction must be in [0, 1], got {}",
                self.object_point_fraction
            ));
        }
        Ok(())
    }
}

/// A generated scene: the arrays of the `mvtap track` npz plus ground truth.
/// All arrays are flat, row-major, with the shapes given.
#[derive(Debug, Clone)]
pub struct SynthScene {
    /// The parameters it was generated from.
    pub params: SynthParams,
    /// The objects, their shapes, textures and motion.
    pub objects: Vec<Object>,
    /// The cameras.
    pub cameras: Vec<ViewRig>,
    /// RGB frames, (V, T, H, W, 3).
    pub video: Vec<u8>,
    /// Per view and point (t, x, y), (V, N, 3); t = T where never visible
    /// (then x = y = 0).
    pub queries: Vec<f32>,
    /// Intrinsics K per view and frame, (V, T, 3, 3), row-major.
    pub intrinsics: Vec<f32>,
    /// World-to-camera extrinsics per view and frame, (V, T, 4, 4), row-major.
    pub extrinsics: Vec<f32>,
    /// Projection (x, y) in pixels, (V, T, N, 2). Points at or behind the
    /// near plane (depth <= 0.05) are projected as if at depth 0.05.
    pub gt_tracks: Vec<f32>,
    /// Visibility, (V, T, N): in front, inside the frame, facing the camera
    /// and not hidden (see [`SynthParams::depth_tolerance`]).
    pub gt_visibility: Vec<bool>,
    /// World position of each point at each frame, (T, N, 3).
    pub gt_points3d: Vec<f32>,
    /// Whether the point is never visible in the view, (V, N).
    pub query_unseen: Vec<bool>,
    /// Surface of each point, (N): 0 for the ground, k + 1 for object k.
    pub point_surface: Vec<u32>,
}

impl SynthScene {
    /// The tracker's input: this scene's frames (borrowed), queries and cameras.
    pub fn scene(&self) -> crate::scene::Scene<'_> {
        let p = &self.params;
        crate::scene::Scene {
            video: self.video.as_slice().into(),
            queries: self.queries.clone(),
            intrinsics: Some(self.intrinsics.clone()),
            extrinsics: Some(self.extrinsics.clone()),
            distortion: None,
            views: p.views,
            frames: p.frames,
            height: p.height,
            width: p.width,
            points: p.points,
        }
    }
}

/// Summary of a scene, written as JSON beside the npz.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SceneInfo {
    /// Generator name and version.
    pub generator: String,
    /// The parameters.
    pub params: SynthParams,
    /// Conventions of the arrays.
    pub conventions: String,
    /// Objects, shapes, textures and motion.
    pub objects: Vec<Object>,
    /// Cameras.
    pub cameras: Vec<ViewRig>,
    /// Points on the ground and on objects.
    pub ground_points: usize,
    /// Points on objects.
    pub object_points: usize,
    /// Per view: the points never visible there (query frame T).
    pub unseen_per_view: Vec<usize>,
    /// Fraction of (view, frame, point) samples visible.
    pub visible_fraction: f64,
    /// Fraction of samples in front and inside the frame but hidden or
    /// facing away (occluded).
    pub occluded_in_frame_fraction: f64,
}

/// Clip time in [0, 1] of frame `t` of `frames`.
fn clip_time(t: usize, frames: usize) -> f64 {
    if frames > 1 {
        t as f64 / (frames - 1) as f64
    } else {
        0.0
    }
}

/// Output of one (view, frame) job.
struct ViewFrame {
    image: Vec<u8>,
    tracks: Vec<DVec2>,
    visible: Vec<bool>,
}

/// Generates a scene. Deterministic in `params`.
pub fn generate(params: &SynthParams) -> Result<SynthScene, SynthError> {
    params.validate()?;
    let (v_n, t_n, h, w, n) = (
        params.views,
        params.frames,
        params.height,
        params.width,
        params.points,
    );
    let world = World::random(params, &mut Rng::new(params.seed, 1));
    let cameras = camera::random_rig(params, &mut Rng::new(params.seed, 2))?;
    let mut point_rng = Rng::new(params.seed, 3);
    let m = (3 * n).max(n + 64);
    let cands = truth::sample_candidates(&world, m, params.object_point_fraction, &mut point_rng);
    let poses: Vec<Vec<Pose>> = (0..t_n).map(|t| world.poses(clip_time(t, t_n))).collect();
    let ks: Vec<DMat3> = cameras.iter().map(|c| c.intrinsics(w, h)).collect();
    let exts: Vec<Vec<Extrinsic>> = cameras
        .iter()
        .map(|c| (0..t_n).map(|t| c.extrinsic(clip_time(t, t_n))).collect())
        .collect();

    let mut response_rng = Rng::new(params.seed, 4);
    let responses: Vec<CameraResponse> = (0..v_n)
        .map(|_| CameraResponse::random(params.camera_response, &mut response_rng))
        .collect();

    let job = |j: usize| -> ViewFrame {
        let (v, t) = (j / t_n, j % t_n);
        let geom = FrameGeometry::build(&world, &poses[t], &exts[v][t], &ks[v], w, h);
        let shadow = params.shadows.then(|| ShadowMap::build(&world, &poses[t]));
        let lit = LitFrame {
            world: &world,
            poses: &poses[t],
            shadow: shadow.as_ref(),
        };
        let mut image = geom.render(&lit, params.supersample);
        if params.flicker != 0.0 {
            let gain = 1.0 + params.flicker * libm::sin(2.1 * t as f64 + 1.3 * v as f64);
            for px in &mut image {
                *px = (*px as f64 * gain).round().clamp(0.0, 255.0) as u8;
            }
        }
        if params.camera_response > 0.0 {
            let mut exposure_rng = Rng::new(params.seed, 1_000_000_000 + j as u64);
            responses[v].apply(&mut image, w, h, &mut exposure_rng);
        }
        if params.noise > 0.0 {
            add_sensor_noise(
                &mut image,
                params.noise,
                &mut Rng::new(params.seed, 1000 + j as u64),
            );
        }
        let (tracks, visible) = cands
            .iter()
            .map(|c| {
                truth::observe(
                    &geom,
                    &exts[v][t],
                    &ks[v],
                    c.world(&poses[t]),
                    params.depth_tolerance,
                )
            })
            .unzip();
        ViewFrame {
            image,
            tracks,
            visible,
        }
    };
    #[cfg(feature = "threads")]
    let frames: Vec<ViewFrame> = {
        use rayon::prelude::*;
        (0..v_n * t_n).into_par_iter().map(job).collect()
    };
    #[cfg(not(feature = "threads"))]
    let frames: Vec<ViewFrame> = (0..v_n * t_n).map(job).collect();

    // Choose points seen in several views.
    let seen: Vec<usize> = (0..m)
        .map(|c| {
            (0..v_n)
                .filter(|&v| (0..t_n).any(|t| frames[v * t_n + t].visible[c]))
                .count()
        })
        .collect();
    let chosen = truth::select(&seen, v_n, n);

    let mut video = Vec::with_capacity(v_n * t_n * h * w * 3);
    let mut gt_tracks = Vec::with_capacity(v_n * t_n * n * 2);
    let mut gt_visibility = Vec::with_capacity(v_n * t_n * n);
    let mut intrinsics = Vec::with_capacity(v_n * t_n * 9);
    let mut extrinsics = Vec::with_capacity(v_n * t_n * 16);
    for v in 0..v_n {
        for t in 0..t_n {
            let f = &frames[v * t_n + t];
            video.extend_from_slice(&f.image);
            for &c in &chosen {
                gt_tracks.push(f.tracks[c].x as f32);
                gt_tracks.push(f.tracks[c].y as f32);
                gt_visibility.push(f.visible[c]);
            }
            // glam matrices are column-major; the npz wants rows.
            intrinsics.extend(ks[v].transpose().to_cols_array().map(|x| x as f32));
            extrinsics.extend(
                exts[v][t]
                    .matrix()
                    .transpose()
                    .to_cols_array()
                    .map(|x| x as f32),
            );
        }
    }
    let mut gt_points3d = Vec::with_capacity(t_n * n * 3);
    for pose in &poses {
        for &c in &chosen {
            let (p, _) = cands[c].world(pose);
            gt_points3d.extend(p.to_array().map(|x| x as f32));
        }
    }
    let mut query_rng = Rng::new(params.seed, 4);
    let mut queries = Vec::with_capacity(v_n * n * 3);
    let mut query_unseen = Vec::with_capacity(v_n * n);
    for v in 0..v_n {
        for (i, _) in chosen.iter().enumerate() {
            let vis_t: Vec<usize> = (0..t_n)
                .filter(|&t| gt_visibility[(v * t_n + t) * n + i])
                .collect();
            let t = match (vis_t.is_empty(), params.query_mode) {
                (true, _) => None,
                (false, QueryMode::First) => Some(vis_t[0]),
                (false, QueryMode::Random) => Some(vis_t[query_rng.below(vis_t.len())]),
            };
            match t {
                Some(t) => {
                    let o = ((v * t_n + t) * n + i) * 2;
                    queries.extend([t as f32, gt_tracks[o], gt_tracks[o + 1]]);
                    query_unseen.push(false);
                }
                None => {
                    queries.extend([t_n as f32, 0.0, 0.0]);
                    query_unseen.push(true);
                }
            }
        }
    }
    let point_surface = chosen
        .iter()
        .map(|&c| (cands[c].surface as u32).saturating_sub(1))
        .collect();
    Ok(SynthScene {
        params: params.clone(),
        objects: world.objects.clone(),
        cameras,
        video,
        queries,
        intrinsics,
        extrinsics,
        gt_tracks,
        gt_visibility,
        gt_points3d,
        query_unseen,
        point_surface,
    })
}

impl SynthScene {
    /// Frame `t` of view `v`: H * W * 3 bytes, RGB, row-major.
    pub fn frame(&self, v: usize, t: usize) -> &[u8] {
        let size = self.params.height * self.params.width * 3;
        let o = (v * self.params.frames + t) * size;
        &self.video[o..o + size]
    }

    /// The JSON summary.
    pub fn info(&self) -> SceneInfo {
        let (v_n, t_n, n) = (self.params.views, self.params.frames, self.params.points);
        let ground_points = self.point_surface.iter().filter(|&&s| s == 0).count();
        let unseen_per_view = (0..v_n)
            .map(|v| {
                self.query_unseen[v * n..(v + 1) * n]
                    .iter()
                    .filter(|&&u| u)
                    .count()
            })
            .collect();
        let total = (v_n * t_n * n) as f64;
        let visible = self.gt_visibility.iter().filter(|&&b| b).count() as f64;
        let (w, h) = (self.params.width as f32, self.params.height as f32);
        let mut occluded = 0usize;
        for (s, &vis) in self.gt_visibility.iter().enumerate() {
            let (x, y) = (self.gt_tracks[2 * s], self.gt_tracks[2 * s + 1]);
            let inside = x >= -0.5 && y >= -0.5 && x < w - 0.5 && y < h - 0.5;
            // Track coordinates of points behind the camera are far outside.
            if inside && !vis {
                occluded += 1;
            }
        }
        SceneInfo {
            generator: format!("mvtap synth {}", env!("CARGO_PKG_VERSION")),
            params: self.params.clone(),
            conventions: "OpenCV cameras (x right, y down, z forward); extrinsics world-to-camera \
                          4x4; pixel centres at integers; points (x, y); queries (t, x, y), t = T \
                          where never visible; world z up, ground z = 0"
                .to_string(),
            objects: self.objects.clone(),
            cameras: self.cameras.clone(),
            ground_points,
            object_points: n - ground_points,
            unseen_per_view,
            visible_fraction: visible / total,
            occluded_in_frame_fraction: occluded as f64 / total,
        }
    }

    /// Writes the JSON summary to `path`.
    pub fn write_json(&self, path: impl AsRef<std::path::Path>) -> Result<(), SynthError> {
        let path = path.as_ref();
        let text = serde_json::to_string_pretty(&self.info()).map_err(|e| SynthError::Write {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        std::fs::write(path, text + "\n").map_err(|e| SynthError::Write {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }

    /// Writes the npz of `mvtap track` (`video`, `queries`, `intrinsics`,
    /// `extrinsics`) plus `gt_tracks`, `gt_visibility`, `gt_points3d` and
    /// `query_unseen` (V, N).
    #[cfg(feature = "npz")]
    pub fn write_npz(&self, path: impl AsRef<std::path::Path>) -> Result<(), SynthError> {
        let path = path.as_ref();
        let wrap = |e: crate::io::npz::NpzError| SynthError::Write {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        let p = &self.params;
        let (v, t, h, w, n) = (p.views, p.frames, p.height, p.width, p.points);
        let mut z = crate::io::npz::NpzWriter::create(path).map_err(wrap)?;
        z.add_u8("video", &[v, t, h, w, 3], &self.video)
            .map_err(wrap)?;
        z.add_f32("queries", &[v, n, 3], &self.queries)
            .map_err(wrap)?;
        z.add_f32("intrinsics", &[v, t, 3, 3], &self.intrinsics)
            .map_err(wrap)?;
        z.add_f32("extrinsics", &[v, t, 4, 4], &self.extrinsics)
            .map_err(wrap)?;
        z.add_f32("gt_tracks", &[v, t, n, 2], &self.gt_tracks)
            .map_err(wrap)?;
        z.add_bool("gt_visibility", &[v, t, n], &self.gt_visibility)
            .map_err(wrap)?;
        z.add_f32("gt_points3d", &[t, n, 3], &self.gt_points3d)
            .map_err(wrap)?;
        z.add_bool("query_unseen", &[v, n], &self.query_unseen)
            .map_err(wrap)?;
        z.finish().map_err(wrap)
    }
}
