//! Multi-view geometry in f64: pinhole cameras, DLT triangulation with
//! RANSAC over views ([`triangulate`]) and the multi-view refinement of
//! tracks ([`refine`]).
//!
//! Conventions: pixel centres at integer coordinates, points (x, y);
//! extrinsics are world-to-camera `[R | t; 0 0 0 1]` (OpenCV axes: x
//! right, y down, z forward), intrinsics pinhole K in pixels (fx, fy, cx,
//! cy used, skew ignored); optional lens distortion ([`Distortion`], OpenCV's
//! model) applies in normalised image coordinates, so pixels are
//! undistorted before they become rays and reprojections are distorted.

pub mod distortion;
pub mod refine;
pub mod trajectory;
pub mod triangulate;

use glam::{DMat4, DVec2, DVec3, DVec4};

use crate::error::{Error, Result};
use crate::scene::Scene;
pub use distortion::Distortion;

/// A pinhole camera at one frame of one view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeCamera {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// World-to-camera transform.
    pub world_to_camera: DMat4,
    /// Lens distortion; `None` for a pinhole camera (the arithmetic is then
    /// exactly the pinhole one).
    pub distortion: Option<Distortion>,
}

impl PinholeCamera {
    /// From a row-major 3x3 K and a row-major 4x4 world-to-camera matrix.
    pub fn from_rows(k: &[f32], e: &[f32]) -> Self {
        let m: Vec<f64> = e.iter().map(|&v| v as f64).collect();
        Self {
            fx: k[0] as f64,
            fy: k[4] as f64,
            cx: k[2] as f64,
            cy: k[5] as f64,
            world_to_camera: DMat4::from_cols_slice(&m).transpose(),
            distortion: None,
        }
    }

    /// The same camera with distortion `[k1, k2, p1, p2, k3]` (all zero:
    /// none).
    pub fn with_distortion(self, coefficients: &[f32]) -> Self {
        let mut c = [0.0; 5];
        for (d, &s) in c.iter_mut().zip(coefficients) {
            *d = s as f64;
        }
        let d = Distortion::from_coefficients(c);
        Self {
            distortion: (!d.is_zero()).then_some(d),
            ..self
        }
    }

    /// The same camera with the image scaled by `sx` horizontally and `sy`
    /// vertically (fx, cx times sx; fy, cy times sy).
    pub fn scaled(self, sx: f64, sy: f64) -> Self {
        Self {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            ..self
        }
    }

    /// The world point in camera coordinates.
    pub fn to_camera(&self, x: DVec3) -> DVec3 {
        self.world_to_camera.transform_point3(x)
    }

    /// Pixel position and depth (camera z) of a world point; `None` when
    /// the point is not in front of the camera (depth <= 1e-9). With
    /// distortion the pixel is where the lens images the point.
    pub fn project(&self, x: DVec3) -> Option<(DVec2, f64)> {
        let c = self.to_camera(x);
        if c.z <= 1e-9 || !c.is_finite() {
            return None;
        }
        if let Some(d) = &self.distortion {
            let n = d.distort(DVec2::new(c.x / c.z, c.y / c.z));
            return Some((
                DVec2::new(self.fx * n.x + self.cx, self.fy * n.y + self.cy),
                c.z,
            ));
        }
        Some((
            DVec2::new(self.fx * c.x / c.z + self.cx, self.fy * c.y / c.z + self.cy),
            c.z,
        ))
    }

    /// Pixel to normalised image coordinates ((u - cx) / fx, (v - cy) / fy),
    /// undistorted when the camera has distortion (the ideal pinhole ray's).
    pub fn normalize(&self, uv: DVec2) -> DVec2 {
        let n = DVec2::new((uv.x - self.cx) / self.fx, (uv.y - self.cy) / self.fy);
        match &self.distortion {
            Some(d) => d.undistort(n),
            None => n,
        }
    }

    /// The 3x4 world-to-camera rows [R | t] as vectors.
    pub fn rows(&self) -> [DVec4; 3] {
        let m = self.world_to_camera.transpose();
        [m.x_axis, m.y_axis, m.z_axis]
    }

    /// Camera centre in world coordinates.
    pub fn centre(&self) -> DVec3 {
        self.world_to_camera.inverse().transform_point3(DVec3::ZERO)
    }

    /// The world point at `depth` along the ray through pixel `uv`.
    pub fn unproject(&self, uv: DVec2, depth: f64) -> DVec3 {
        let n = self.normalize(uv);
        let c = DVec3::new(n.x * depth, n.y * depth, depth);
        self.world_to_camera.inverse().transform_point3(c)
    }
}

/// The cameras of a scene, `[V][T]`.
#[derive(Debug, Clone)]
pub struct SceneCameras {
    /// Views V.
    pub views: usize,
    /// Frames T.
    pub frames: usize,
    /// `[V][T]` cameras.
    pub cameras: Vec<PinholeCamera>,
}

impl SceneCameras {
    /// The scene's cameras (with its distortion, if any); an
    /// [`Error::Camera`] when it has none.
    pub fn from_scene(scene: &Scene<'_>) -> Result<Self> {
        match (&scene.intrinsics, &scene.extrinsics) {
            (Some(k), Some(e)) => {
                let mut cams = Self::from_arrays(k, e, scene.views, scene.frames)?;
                if let Some(d) = &scene.distortion {
                    cams.set_distortion(d)?;
                }
                Ok(cams)
            }
            _ => Err(Error::Camera(
                "multi-view geometry needs the scene's intrinsics and extrinsics".into(),
            )),
        }
    }

    /// From `[V][T][3][3]` intrinsics and `[V][T][4][4]` extrinsics.
    pub fn from_arrays(k: &[f32], e: &[f32], views: usize, frames: usize) -> Result<Self> {
        if k.len() != views * frames * 9 || e.len() != views * frames * 16 {
            return Err(Error::Camera(format!(
                "cameras: {} intrinsic and {} extrinsic values for V={views} T={frames}",
                k.len(),
                e.len()
            )));
        }
        Ok(Self {
            views,
            frames,
            cameras: k
                .chunks_exact(9)
                .zip(e.chunks_exact(16))
                .map(|(k, e)| PinholeCamera::from_rows(k, e))
                .collect(),
        })
    }

    /// Sets every camera's distortion from `[V][T][5]` coefficients.
    pub fn set_distortion(&mut self, d: &[f32]) -> Result<()> {
        if d.len() != self.cameras.len() * 5 {
            return Err(Error::Camera(format!(
                "cameras: {} distortion values for V={} T={}, expected V*T*5",
                d.len(),
                self.views,
                self.frames
            )));
        }
        for (c, d) in self.cameras.iter_mut().zip(d.chunks_exact(5)) {
            *c = c.with_distortion(d);
        }
        Ok(())
    }

    /// The camera of `view` at `frame`.
    pub fn at(&self, view: usize, frame: usize) -> &PinholeCamera {
        &self.cameras[view * self.frames + frame]
    }
}
