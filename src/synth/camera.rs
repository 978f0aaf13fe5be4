//! The camera rig: V pinhole cameras on a hemisphere around the scene
//! centre, chained so each view is a fixed random angle from the previous.
//!
//! Conventions (OpenCV): camera x right, y down, z forward; extrinsics map
//! world to camera, `x_cam = R x_world + t`; intrinsics
//! `K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]` with pixel centres at integer
//! coordinates, so the image spans [-0.5, W - 0.5] x [-0.5, H - 0.5] and
//! its centre is ((W - 1) / 2, (H - 1) / 2).

use glam::{DMat3, DMat4, DVec3, DVec4};
use serde::{Deserialize, Serialize};

use super::rng::Rng;
use super::scene::axis_angle;
use super::{SynthError, SynthParams};

/// The point every camera looks at (world units).
pub const TARGET: [f64; 3] = [0.0, 0.0, 0.75];

/// One view of the rig.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ViewRig {
    /// Unit direction from [`TARGET`] to the camera at the first frame.
    pub direction: [f64; 3],
    /// Distance from [`TARGET`] (world units).
    pub radius: f64,
    /// Horizontal field of view (degrees).
    pub fov_deg: f64,
    /// Focal length (pixels, fx = fy).
    pub focal: f64,
    /// Azimuth swept over the clip about the vertical through the target
    /// (radians; zero for a static camera).
    pub orbit: f64,
}

/// A world-to-camera rotation and translation.
#[derive(Debug, Clone, Copy)]
pub struct Extrinsic {
    /// Rows: camera x (right), y (down), z (forward) in world coordinates.
    pub rotation: DMat3,
    /// `-R C` for camera centre C.
    pub translation: DVec3,
}

impl Extrinsic {
    /// The camera looking from `centre` at `target` with world z up.
    pub fn look_at(centre: DVec3, target: DVec3) -> Self {
        let forward = (target - centre).normalize();
        let right = forward.cross(DVec3::Z).normalize();
        let down = forward.cross(right);
        let rotation = DMat3::from_cols(right, down, forward).transpose();
        Self {
            rotation,
            translation: -(rotation * centre),
        }
    }

    /// World point to camera coordinates.
    pub fn to_camera(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }

    /// The camera centre in world coordinates.
    pub fn centre(&self) -> DVec3 {
        -(self.rotation.transpose() * self.translation)
    }

    /// The 4x4 matrix [R | t; 0 0 0 1].
    pub fn matrix(&self) -> DMat4 {
        let r = self.rotation;
        DMat4::from_cols(
            r.x_axis.extend(0.0),
            r.y_axis.extend(0.0),
            r.z_axis.extend(0.0),
            DVec4::new(
                self.translation.x,
                self.translation.y,
                self.translation.z,
                1.0,
            ),
        )
    }
}

/// Elevation (radians) of a unit direction above the ground plane.
fn elevation(d: DVec3) -> f64 {
    libm::asin(d.z.clamp(-1.0, 1.0))
}

/// Builds the rig. View 0 has a random azimuth and elevation; view i + 1
/// lies at a random angle in `params.view_spacing_deg` from view i (as seen
/// from the target), in a random direction, within the elevation range.
pub(crate) fn random_rig(params: &SynthParams, rng: &mut Rng) -> Result<Vec<ViewRig>, SynthError> {
    let (el_lo, el_hi) = (
        params.elevation_deg[0].to_radians(),
        params.elevation_deg[1].to_radians(),
    );
    let az = rng.range(0.0, std::f64::consts::TAU);
    let el = rng.range(el_lo, el_hi);
    let mut dirs = vec![DVec3::new(
        libm::cos(el) * libm::cos(az),
        libm::cos(el) * libm::sin(az),
        libm::sin(el),
    )];
    for v in 1..params.views {
        let prev = dirs[v - 1];
        let mut next = None;
        for _ in 0..1000 {
            let angle = rng
                .range(params.view_spacing_deg[0], params.view_spacing_deg[1])
                .to_radians();
            let axis = rng.unit_vector().cross(prev);
            if axis.length() < 1e-6 {
                continue;
            }
            let d = axis_angle(axis.normalize(), angle) * prev;
            let e = elevation(d);
            if e >= el_lo && e <= el_hi {
                next = Some(d.normalize());
                break;
            }
        }
        let Some(d) = next else {
            return Err(SynthError::Params(format!(
                "could not place view {v} {:?} degrees from view {} within elevations {:?} degrees; \
                 widen --elevation or the view spacing",
                params.view_spacing_deg,
                v - 1,
                params.elevation_deg
            )));
        };
        dirs.push(d);
    }
    Ok(dirs
        .into_iter()
        .map(|direction| {
            let radius = rng.range(params.radius[0], params.radius[1]);
            let fov_deg = rng.range(params.fov_deg[0], params.fov_deg[1]);
            let focal = 0.5 * params.width as f64 / libm::tan(0.5 * fov_deg.to_radians());
            let orbit = if params.moving_cameras {
                let sign = if rng.chance(0.5) { 1.0 } else { -1.0 };
                sign * rng.range(0.5, 1.0) * params.camera_orbit_deg.to_radians()
            } else {
                0.0
            };
            ViewRig {
                direction: direction.to_array(),
                radius,
                fov_deg,
                focal,
                orbit,
            }
        })
        .collect())
}

impl ViewRig {
    /// Intrinsics for an image of `width` x `height` pixels.
    pub fn intrinsics(&self, width: usize, height: usize) -> DMat3 {
        DMat3::from_cols(
            DVec3::new(self.focal, 0.0, 0.0),
            DVec3::new(0.0, self.focal, 0.0),
            DVec3::new((width as f64 - 1.0) * 0.5, (height as f64 - 1.0) * 0.5, 1.0),
        )
    }

    /// Extrinsics at clip time `s` in [0, 1].
    pub fn extrinsic(&self, s: f64) -> Extrinsic {
        let d = axis_angle(DVec3::Z, self.orbit * s) * DVec3::from_array(self.direction);
        let target = DVec3::from_array(TARGET);
        Extrinsic::look_at(target + d * self.radius, target)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_is_opencv() {
        let e = Extrinsic::look_at(DVec3::new(-10.0, 0.0, 0.0), DVec3::ZERO);
        // Looking along +x with z up: right is -y, down is -z.
        let p = e.to_camera(DVec3::new(0.0, -1.0, 1.0));
        assert!((p - DVec3::new(1.0, -1.0, 10.0)).length() < 1e-12);
        assert!((e.centre() - DVec3::new(-10.0, 0.0, 0.0)).length() < 1e-12);
        assert!((e.rotation.determinant() - 1.0).abs() < 1e-12);
    }
}
