//! Ground truth: physical surface points, their projections, visibility
//! and queries.
//!
//! A point is a fixed position on a surface in that surface's local frame
//! (ground points are static, object points move with their object). In a
//! view at a frame it is *visible* when all of these hold:
//! 1. in front of the camera: camera depth Z > [`NEAR`] (0.05 units);
//! 2. inside the frame: -0.5 <= x < W - 0.5 and -0.5 <= y < H - 0.5;
//! 3. its surface faces the camera (normal towards the camera centre);
//! 4. not hidden: Z <= Z_s (1 + `depth_tolerance`), with Z_s the depth of
//!    the nearest rendered surface through the point's exact sub-pixel
//!    projection (the same coverage test the renderer uses).

use glam::{DMat3, DVec2, DVec3};

use super::camera::Extrinsic;
use super::raster::{FrameGeometry, NEAR};
use super::rng::Rng;
use super::scene::{Pose, World, FIRST_OBJECT, GROUND, GROUND_POINT_RADIUS};

/// A candidate ground-truth point.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Candidate {
    /// Surface index (see [`World::meshes`]).
    pub surface: usize,
    /// Position in the surface's local frame.
    pub local: DVec3,
    /// Unit outward normal in the local frame.
    pub normal: DVec3,
}

impl Candidate {
    pub fn world(&self, poses: &[Pose]) -> (DVec3, DVec3) {
        let p = &poses[self.surface];
        (p.apply(self.local), p.rotation * self.normal)
    }
}

/// Draws `count` candidates: a fraction `object_fraction` uniformly by area
/// on the objects' surfaces, the rest uniformly on the ground disc of
/// radius [`GROUND_POINT_RADIUS`].
pub(crate) fn sample_candidates(
    world: &World,
    count: usize,
    object_fraction: f64,
    rng: &mut Rng,
) -> Vec<Candidate> {
    // Cumulative areas over every object triangle.
    let mut cum = Vec::new();
    let mut owners = Vec::new();
    let mut total = 0.0;
    for (s, mesh) in world.meshes.iter().enumerate().skip(FIRST_OBJECT) {
        for (i, t) in mesh.tris.iter().enumerate() {
            total += 0.5 * (t.v[1] - t.v[0]).cross(t.v[2] - t.v[0]).length();
            cum.push(total);
            owners.push((s, i));
        }
    }
    (0..count)
        .map(|_| {
            if total > 0.0 && rng.chance(object_fraction) {
                let r = rng.f64() * total;
                let k = cum.partition_point(|&c| c <= r).min(cum.len() - 1);
                let (s, i) = owners[k];
                let t = &world.meshes[s].tris[i];
                let (r1, r2) = (rng.f64().sqrt(), rng.f64());
                let local = t.v[0] * (1.0 - r1) + t.v[1] * (r1 * (1.0 - r2)) + t.v[2] * (r1 * r2);
                Candidate {
                    surface: s,
                    local,
                    normal: t.n,
                }
            } else {
                let r = GROUND_POINT_RADIUS * rng.f64().sqrt();
                let a = rng.range(0.0, std::f64::consts::TAU);
                Candidate {
                    surface: GROUND,
                    local: DVec3::new(r * libm::cos(a), r * libm::sin(a), 0.0),
                    normal: DVec3::Z,
                }
            }
        })
        .collect()
}

/// Pixel coordinates of camera point `c` under `k`; points at or behind the
/// near plane are projected as if at depth [`NEAR`] (far outside the frame).
pub(crate) fn project(k: &DMat3, c: DVec3) -> DVec2 {
    let z = c.z.max(NEAR);
    let (x, y) = (c.x / z, c.y / z);
    DVec2::new(
        k.x_axis.x * x + k.y_axis.x * y + k.z_axis.x,
        k.y_axis.y * y + k.z_axis.y,
    )
}

/// Track position and visibility of world point `p` (unit normal `n`) in
/// one view at one frame.
pub(crate) fn observe(
    geom: &FrameGeometry,
    ext: &Extrinsic,
    k: &DMat3,
    (p, n): (DVec3, DVec3),
    tolerance: f64,
) -> (DVec2, bool) {
    let c = ext.to_camera(p);
    let uv = project(k, c);
    if c.z <= NEAR {
        return (uv, false);
    }
    if n.dot(ext.centre() - p) <= 0.0 {
        return (uv, false);
    }
    // depth_at is None outside the frame; inside, the point's own triangle
    // normally covers it, so None there means nothing is in front.
    let inside =
        uv.x >= -0.5 && uv.y >= -0.5 && uv.x < geom.width() - 0.5 && uv.y < geom.height() - 0.5;
    if !inside {
        return (uv, false);
    }
    let visible = match geom.depth_at(uv.x, uv.y) {
        Some(zs) => c.z <= zs * (1.0 + tolerance),
        None => true,
    };
    (uv, visible)
}

/// Chooses `n` of the candidates, preferring those visible in at least two
/// views (at any frame), then those visible in one, in candidate order.
/// `seen[m]` is the number of views in which candidate m is ever visible.
pub(crate) fn select(seen: &[usize], views: usize, n: usize) -> Vec<usize> {
    let want = views.min(2);
    let mut chosen: Vec<usize> = Vec::with_capacity(n);
    for class in 0..3 {
        for (m, &s) in seen.iter().enumerate() {
            if chosen.len() == n {
                break;
            }
            let c = if s >= want {
                0
            } else if s >= 1 {
                1
            } else {
                2
            };
            if c == class {
                chosen.push(m);
            }
        }
    }
    chosen.sort_unstable();
    chosen
}
