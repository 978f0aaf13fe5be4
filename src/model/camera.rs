//! The Plücker-ray camera embedding of MV-TAP.
//!
//! Per window, the S x V cameras (ordered frame-major: index s * V + v) are
//! normalised as the reference does, then every track's current estimate
//! becomes a ray (d, o x d) in the normalised world; `cam_proj`, an L2
//! normalisation and a LayerNorm map it to the refiner's input width.
//! Geometry is in f64.

use glam::{DMat4, DVec3, DVec4};
use kernels::gemm::Precision;
use kernels::norm::{l2_normalize_rows, L2Guard};

use super::layers::{LayerNormAffine, Linear};
use crate::error::Result;
use crate::geometry::PinholeCamera;
use crate::weights::WeightPath;

/// Normalises cameras (frame-major, `views` per frame) and returns their
/// camera-to-world matrices.
pub fn normalized_camera_to_world(cams: &[PinholeCamera], views: usize) -> Vec<DMat4> {
    // 1. Express every camera relative to its frame's view-0 camera.
    let w2c: Vec<DMat4> = cams
        .iter()
        .enumerate()
        .map(|(i, c)| cams[i / views * views].world_to_camera.inverse() * c.world_to_camera)
        .collect();
    let mut c2w: Vec<DMat4> = w2c.iter().map(|m| m.inverse()).collect();
    // 2. Centre on the mean of the cameras near the per-coordinate median.
    let centres: Vec<DVec3> = c2w.iter().map(|m| m.w_axis.truncate()).collect();
    let median = DVec3::new(
        lower_median(centres.iter().map(|c| c.x)),
        lower_median(centres.iter().map(|c| c.y)),
        lower_median(centres.iter().map(|c| c.z)),
    );
    let dists: Vec<f64> = centres.iter().map(|c| (*c - median).length()).collect();
    let limit = (quantile_linear(&dists, 0.97) * 10.0).min(1e6);
    let kept: Vec<DVec3> = centres
        .iter()
        .zip(&dists)
        .filter(|(_, d)| **d <= limit)
        .map(|(c, _)| *c)
        .collect();
    let mean = if kept.is_empty() {
        DVec3::ZERO
    } else {
        kept.iter().copied().sum::<DVec3>() / kept.len() as f64
    };
    for m in c2w.iter_mut() {
        let t = m.w_axis.truncate() - mean;
        m.w_axis = DVec4::new(t.x, t.y, t.z, m.w_axis.w);
    }
    // 3. Scale so that the first camera sits at distance 2.
    let d0 = c2w[0].w_axis.truncate().length();
    let factor = if d0 <= 1e-5 { 2.0 } else { 2.0 / d0 };
    c2w.iter()
        .map(|m| {
            let mut w2c = m.inverse();
            let t = w2c.w_axis.truncate() * factor;
            w2c.w_axis = DVec4::new(t.x, t.y, t.z, w2c.w_axis.w);
            w2c.inverse()
        })
        .collect()
}

/// torch.median: the lower of the two middle values for an even count.
fn lower_median(values: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    v[(v.len() - 1) / 2]
}

/// torch.quantile with linear interpolation.
fn quantile_linear(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let pos = q * (v.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
}

/// The Plücker ray (d, o x d) through pixel (u, v) of a camera with
/// normalised camera-to-world `c2w`. With lens distortion the pixel is
/// undistorted first (the ray is the one the lens imaged at (u, v)).
pub fn plucker(cam: &PinholeCamera, c2w: &DMat4, u: f64, v: f64) -> [f64; 6] {
    let n = cam.normalize(glam::DVec2::new(u, v));
    let dir_cam = DVec3::new(n.x, n.y, 1.0).normalize();
    let d = c2w.transform_vector3(dir_cam);
    let o = c2w.w_axis.truncate();
    let m = o.cross(d);
    [d.x, d.y, d.z, m.x, m.y, m.z]
}

/// `cam_proj` (Linear 6 -> D), L2 normalisation, `cam_norm` (LayerNorm).
pub struct CameraEmbedding {
    cam_proj: Linear,
    cam_norm: LayerNormAffine,
    dim: usize,
}

impl CameraEmbedding {
    pub fn load(root: &WeightPath, dim: usize) -> Result<Self> {
        Ok(Self {
            cam_proj: Linear::load(&root.pp("cam_proj"), 6, dim)?,
            cam_norm: LayerNormAffine::load(&root.pp("cam_norm"), dim, 1e-5)?,
            dim,
        })
    }

    /// Bytes of packed weights held.
    pub fn packed_bytes(&self) -> usize {
        self.cam_proj.packed_bytes()
    }

    /// Adds the embedding of `rows` Plücker rays (`[rows][6]`) to `x`
    /// (`[rows][dim]`), a chunk of rows at a time so that no rows x dim
    /// temporary is held.
    pub fn add_to(&self, rays: &[f32], rows: usize, x: &mut [f32]) {
        const CHUNK: usize = 1024;
        let d = self.dim;
        let mut p = Vec::new();
        let mut out = vec![0f32; CHUNK.min(rows) * d];
        for r0 in (0..rows).step_by(CHUNK) {
            let n = CHUNK.min(rows - r0);
            self.cam_proj
                .forward(&rays[r0 * 6..(r0 + n) * 6], n, &mut p, Precision::Exact);
            l2_normalize_rows(&mut p, d, L2Guard::MaxNorm(1e-12));
            let out = &mut out[..n * d];
            self.cam_norm.forward(&p, out);
            for (a, b) in x[r0 * d..(r0 + n) * d].iter_mut().zip(out.iter()) {
                *a += b;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(world_to_camera: DMat4) -> PinholeCamera {
        PinholeCamera {
            fx: 100.0,
            fy: 100.0,
            cx: 32.0,
            cy: 24.0,
            world_to_camera,
            distortion: None,
        }
    }

    /// Two frames of three views around the origin.
    fn rig() -> Vec<PinholeCamera> {
        (0..6)
            .map(|i| {
                let turn = DMat4::from_rotation_y(0.3 * (i % 3) as f64 + 0.05 * (i / 3) as f64);
                let shift = DMat4::from_translation(DVec3::new(0.2 * i as f64, -0.1, 3.0));
                camera(shift * turn)
            })
            .collect()
    }

    #[test]
    fn normalisation_ignores_the_world_scale_and_puts_camera_0_at_distance_2() {
        let cams = rig();
        let a = normalized_camera_to_world(&cams, 3);
        assert!((a[0].w_axis.truncate().length() - 2.0).abs() < 1e-9);
        // Every frame's view 0 is the reference of its frame: all the same.
        assert!(a[0].abs_diff_eq(a[3], 1e-9), "{:?} vs {:?}", a[0], a[3]);
        // The same rig in other units (every translation times 7): the
        // scale is normalised away.
        let scaled: Vec<PinholeCamera> = cams
            .iter()
            .map(|c| {
                let mut m = c.world_to_camera;
                let t = m.w_axis.truncate() * 7.0;
                m.w_axis = DVec4::new(t.x, t.y, t.z, 1.0);
                camera(m)
            })
            .collect();
        let b = normalized_camera_to_world(&scaled, 3);
        for (i, (p, q)) in a.iter().zip(&b).enumerate() {
            assert!(p.abs_diff_eq(*q, 1e-9), "camera {i}: {p:?} vs {q:?}");
        }
    }

    #[test]
    fn median_and_quantile_follow_torch() {
        // torch.median takes the lower middle value of an even count.
        assert_eq!(lower_median([4.0, 1.0, 3.0, 2.0].into_iter()), 2.0);
        assert_eq!(lower_median([5.0, 1.0, 3.0].into_iter()), 3.0);
        // torch.quantile interpolates linearly between order statistics.
        assert_eq!(quantile_linear(&[0.0, 10.0, 20.0], 0.75), 15.0);
        assert_eq!(quantile_linear(&[3.0], 0.97), 3.0);
    }

    #[test]
    fn plucker_ray_of_the_principal_point_is_the_optical_axis() {
        let c2w = DMat4::from_translation(DVec3::new(1.0, 2.0, 3.0));
        let cam = camera(c2w.inverse());
        let r = plucker(&cam, &c2w, 32.0, 24.0);
        // Direction +z; moment o x d = (2, -1, 0).
        let want = [0.0, 0.0, 1.0, 2.0, -1.0, 0.0];
        for (g, w) in r.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{r:?}");
        }
    }
}
