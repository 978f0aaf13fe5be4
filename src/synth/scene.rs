//! The world: ground plane, backdrop dome, rigid objects and their motion.
//!
//! World frame: z up, ground plane z = 0, scene centre near the origin;
//! lengths in world units (think metres). Objects are triangle meshes in
//! their own local frame; a pose maps local to world as `x = R p + c`.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use super::rng::Rng;
use super::texture::{Pattern, Texture};
use super::SynthParams;

/// Radius of the backdrop dome around the origin (world units).
pub const DOME_RADIUS: f64 = 40.0;
/// Half side of the square ground plane (world units); reaches past the dome.
pub const GROUND_HALF: f64 = 60.0;
/// Radius of the ground disc on which ground-truth points are sampled.
pub const GROUND_POINT_RADIUS: f64 = 6.0;

/// A primitive shape, in its local frame (centred at the origin).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// Axis-aligned box with the given half extents (x, y, z).
    Box {
        /// Half extents along local (x, y, z), world units.
        half: [f64; 3],
    },
    /// Sphere (UV-tessellated, 24 x 12 facets).
    Sphere {
        /// Radius, world units.
        radius: f64,
    },
    /// Cylinder along local z (24 facets round).
    Cylinder {
        /// Radius, world units.
        radius: f64,
        /// Half of the height along local z, world units.
        half_height: f64,
    },
}

impl Shape {
    /// Radius of a ball around the local origin that holds the shape.
    pub fn bounding_radius(&self) -> f64 {
        match *self {
            Shape::Box { half } => DVec3::from_array(half).length(),
            Shape::Sphere { radius } => radius,
            Shape::Cylinder {
                radius,
                half_height,
            } => (radius * radius + half_height * half_height).sqrt(),
        }
    }

    /// Distance from the local origin to the lowest point along local -z.
    fn half_height(&self) -> f64 {
        match *self {
            Shape::Box { half } => half[2],
            Shape::Sphere { radius } => radius,
            Shape::Cylinder { half_height, .. } => half_height,
        }
    }
}

/// How a triangle's shading normal is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Shading {
    /// The face normal.
    Flat,
    /// Smooth sphere normal: the normalised local position.
    Sphere,
    /// Smooth cylinder side normal: the local position with z dropped.
    CylinderSide,
    /// No lighting (the backdrop).
    Unlit,
}

/// A triangle of a mesh in local coordinates, wound counter-clockwise seen
/// from the side its normal points to.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Tri {
    pub v: [DVec3; 3],
    /// Unit face normal (local frame), pointing to the visible side.
    pub n: DVec3,
    pub shading: Shading,
}

/// A triangle mesh in local coordinates.
#[derive(Debug, Clone, Default)]
pub(crate) struct Mesh {
    pub tris: Vec<Tri>,
}

impl Mesh {
    /// Adds a triangle, fixing its winding so the face normal points along
    /// `outward`; degenerate triangles are dropped.
    fn push(&mut self, a: DVec3, b: DVec3, c: DVec3, outward: DVec3, shading: Shading) {
        let n = (b - a).cross(c - a);
        let len = n.length();
        if len < 1e-12 {
            return;
        }
        let (v, n) = if n.dot(outward) >= 0.0 {
            ([a, b, c], n / len)
        } else {
            ([a, c, b], -n / len)
        };
        self.tris.push(Tri { v, n, shading });
    }

    fn quad(&mut self, a: DVec3, b: DVec3, c: DVec3, d: DVec3, outward: DVec3, s: Shading) {
        self.push(a, b, c, outward, s);
        self.push(a, c, d, outward, s);
    }

    /// The mesh of a primitive shape.
    pub fn of_shape(shape: &Shape) -> Self {
        let mut m = Mesh::default();
        match *shape {
            Shape::Box { half } => {
                let h = DVec3::from_array(half);
                let corner = |sx: f64, sy: f64, sz: f64| DVec3::new(sx * h.x, sy * h.y, sz * h.z);
                for axis in 0..3 {
                    for sign in [-1.0, 1.0] {
                        let mut n = [0.0; 3];
                        n[axis] = sign;
                        let n = DVec3::from_array(n);
                        // Four corners of the face in cyclic order.
                        let (u, w) = ((axis + 1) % 3, (axis + 2) % 3);
                        let pt = |a: f64, b: f64| {
                            let mut s = [0.0; 3];
                            s[axis] = sign;
                            s[u] = a;
                            s[w] = b;
                            corner(s[0], s[1], s[2])
                        };
                        m.quad(
                            pt(-1.0, -1.0),
                            pt(1.0, -1.0),
                            pt(1.0, 1.0),
                            pt(-1.0, 1.0),
                            n,
                            Shading::Flat,
                        );
                    }
                }
            }
            Shape::Sphere { radius } => {
                let (nu, nv) = (24, 12);
                let p = |i: usize, j: usize| {
                    let phi = std::f64::consts::TAU * i as f64 / nu as f64;
                    let theta = std::f64::consts::PI * j as f64 / nv as f64;
                    let st = libm::sin(theta);
                    DVec3::new(
                        radius * st * libm::cos(phi),
                        radius * st * libm::sin(phi),
                        radius * libm::cos(theta),
                    )
                };
                for j in 0..nv {
                    for i in 0..nu {
                        let (a, b, c, d) = (p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1));
                        let centre = (a + b + c + d) * 0.25;
                        m.quad(a, b, c, d, centre, Shading::Sphere);
                    }
                }
            }
            Shape::Cylinder {
                radius,
                half_height,
            } => {
                let n = 24;
                let ring = |i: usize, z: f64| {
                    let phi = std::f64::consts::TAU * i as f64 / n as f64;
                    DVec3::new(radius * libm::cos(phi), radius * libm::sin(phi), z)
                };
                let (top, bottom) = (DVec3::Z * half_height, -DVec3::Z * half_height);
                for i in 0..n {
                    let (a, b) = (ring(i, -half_height), ring(i + 1, -half_height));
                    let (c, d) = (ring(i + 1, half_height), ring(i, half_height));
                    let out = DVec3::new(a.x + b.x, a.y + b.y, 0.0);
                    m.quad(a, b, c, d, out, Shading::CylinderSide);
                    m.push(top, d, c, DVec3::Z, Shading::Flat);
                    m.push(bottom, a, b, -DVec3::Z, Shading::Flat);
                }
            }
        }
        m
    }

    /// The ground square, z = 0, facing up (split into a grid so near-plane
    /// clipping never sees extreme triangles).
    pub fn ground() -> Self {
        let mut m = Mesh::default();
        let n = 8;
        let step = 2.0 * GROUND_HALF / n as f64;
        for i in 0..n {
            for j in 0..n {
                let x0 = -GROUND_HALF + i as f64 * step;
                let y0 = -GROUND_HALF + j as f64 * step;
                let p = |x: f64, y: f64| DVec3::new(x, y, 0.0);
                m.quad(
                    p(x0, y0),
                    p(x0 + step, y0),
                    p(x0 + step, y0 + step),
                    p(x0, y0 + step),
                    DVec3::Z,
                    Shading::Flat,
                );
            }
        }
        m
    }

    /// The backdrop: an upper hemisphere of radius [`DOME_RADIUS`] seen from
    /// inside (reaching slightly below the ground so no gap shows).
    pub fn dome() -> Self {
        let mut m = Mesh::default();
        let (nu, nv) = (48, 12);
        let p = |i: usize, j: usize| {
            let phi = std::f64::consts::TAU * i as f64 / nu as f64;
            // Elevation from -5 degrees to the zenith.
            let el = (-5.0 + 95.0 * j as f64 / nv as f64).to_radians();
            let ce = libm::cos(el);
            DOME_RADIUS * DVec3::new(ce * libm::cos(phi), ce * libm::sin(phi), libm::sin(el))
        };
        for j in 0..nv {
            for i in 0..nu {
                let (a, b, c, d) = (p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1));
                let centre = (a + b + c + d) * 0.25;
                m.quad(a, b, c, d, -centre, Shading::Unlit);
            }
        }
        m
    }
}

/// A rigid pose: `world = rotation * local + translation`.
#[derive(Debug, Clone, Copy)]
pub struct Pose {
    /// Rotation, local to world.
    pub rotation: DMat3,
    /// Position of the local origin in world units.
    pub translation: DVec3,
}

impl Pose {
    /// The identity pose (ground and backdrop).
    pub const IDENTITY: Pose = Pose {
        rotation: DMat3::IDENTITY,
        translation: DVec3::ZERO,
    };

    /// Maps a local point to the world.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }
}

/// Rotation by `angle` radians about unit `axis` (Rodrigues), with libm trig.
pub(crate) fn axis_angle(axis: DVec3, angle: f64) -> DMat3 {
    let (s, c) = (libm::sin(angle), libm::cos(angle));
    let k = axis;
    let cross = DMat3::from_cols(
        DVec3::new(0.0, k.z, -k.y),
        DVec3::new(-k.z, 0.0, k.x),
        DVec3::new(k.y, -k.x, 0.0),
    );
    let outer = DMat3::from_cols(k * k.x, k * k.y, k * k.z);
    DMat3::IDENTITY * c + cross * s + outer * (1.0 - c)
}

/// One rigid object and its motion over the clip.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Object {
    /// The primitive.
    pub shape: Shape,
    /// Its texture (in local coordinates).
    pub texture: Texture,
    /// Whether it rests on the ground (spinning about vertical only).
    pub grounded: bool,
    /// Position at the first frame (world units).
    pub start: [f64; 3],
    /// Position at the last frame, before the wobble (world units).
    pub end: [f64; 3],
    /// Amplitude of the sinusoidal wobble per axis (world units).
    pub wobble: [f64; 3],
    /// Wobble cycles over the clip.
    pub wobble_cycles: f64,
    /// Wobble phase per axis (radians).
    pub wobble_phase: [f64; 3],
    /// Initial orientation as an axis (unit) and angle (radians).
    pub initial_axis: [f64; 3],
    /// Initial rotation angle (radians).
    pub initial_angle: f64,
    /// Spin axis (unit, world frame).
    pub spin_axis: [f64; 3],
    /// Total spin over the clip (radians).
    pub spin: f64,
}

impl Object {
    /// Pose at clip time `s` in [0, 1] (0 = first frame, 1 = last).
    pub fn pose(&self, s: f64) -> Pose {
        let start = DVec3::from_array(self.start);
        let end = DVec3::from_array(self.end);
        let w = std::f64::consts::TAU * self.wobble_cycles * s;
        let wobble = DVec3::new(
            self.wobble[0] * libm::sin(w + self.wobble_phase[0]),
            self.wobble[1] * libm::sin(w + self.wobble_phase[1]),
            self.wobble[2] * libm::sin(w + self.wobble_phase[2]),
        );
        let r0 = axis_angle(DVec3::from_array(self.initial_axis), self.initial_angle);
        let spin = axis_angle(DVec3::from_array(self.spin_axis), self.spin * s);
        Pose {
            rotation: spin * r0,
            translation: start + (end - start) * s + wobble,
        }
    }
}

/// Everything static about a scene: surfaces, their textures and motion.
#[derive(Debug, Clone)]
pub(crate) struct World {
    /// Surfaces: 0 = ground, 1 = dome, 2.. = objects (index - 2).
    pub meshes: Vec<Mesh>,
    pub textures: Vec<Texture>,
    pub objects: Vec<Object>,
    /// Unit direction towards the light (world).
    pub light: DVec3,
    pub ambient: f64,
}

/// Index of the ground surface.
pub(crate) const GROUND: usize = 0;
/// Index of the first object surface.
pub(crate) const FIRST_OBJECT: usize = 2;

impl World {
    /// A random world for `params`, drawn from `rng`.
    pub fn random(params: &SynthParams, rng: &mut Rng) -> Self {
        let mut ground_tex = Texture::with_pattern(
            rng,
            Pattern::Checker,
            (0.4 * params.texture_scale, 0.7 * params.texture_scale),
            (0.1, 0.5),
            (0.3, 0.9),
        );
        let dome_tex =
            Texture::with_pattern(rng, Pattern::Noise, (0.05, 0.1), (0.1, 0.5), (0.4, 0.95));
        let count = rng.int_in(params.min_objects, params.max_objects);
        let mut objects = Vec::with_capacity(count);
        for _ in 0..count {
            objects.push(random_object(
                rng,
                params.object_scale,
                params.texture_scale,
                params.spin_scale,
            ));
        }
        // Photograph-like surfaces, drawn from their own stream so that
        // `flat_textures` 0 leaves every other draw (and scene) as it was.
        if params.flat_textures > 0.0 {
            let mut flat_rng = Rng::new(params.seed, 5);
            let mut flatten = |t: &mut Texture| {
                let flat = flat_rng.chance(params.flat_textures);
                let factor = flat_rng.range(0.3, 1.0);
                if flat {
                    t.flatten(factor);
                }
            };
            flatten(&mut ground_tex);
            for o in &mut objects {
                flatten(&mut o.texture);
            }
        }
        let mut meshes = vec![Mesh::ground(), Mesh::dome()];
        let mut textures = vec![ground_tex, dome_tex];
        for o in &objects {
            meshes.push(Mesh::of_shape(&o.shape));
            textures.push(o.texture.clone());
        }
        // Sun 40-70 degrees above the horizon, from a random azimuth.
        let (az, el) = (
            rng.range(0.0, std::f64::consts::TAU),
            rng.range(40f64.to_radians(), 70f64.to_radians()),
        );
        let light = DVec3::new(
            libm::cos(el) * libm::cos(az),
            libm::cos(el) * libm::sin(az),
            libm::sin(el),
        );
        Self {
            meshes,
            textures,
            objects,
            light,
            ambient: params.ambient,
        }
    }

    /// Poses of every surface at clip time `s` (ground and dome: identity).
    pub fn poses(&self, s: f64) -> Vec<Pose> {
        let mut p = vec![Pose::IDENTITY, Pose::IDENTITY];
        p.extend(self.objects.iter().map(|o| o.pose(s)));
        p
    }
}

/// A random object; `scale` multiplies its size, `tex_scale` its
/// texture frequency and `spin_scale` its spin over the clip (all 1 in the
/// default generator).
fn random_object(rng: &mut Rng, scale: f64, tex_scale: f64, spin_scale: f64) -> Object {
    let s = scale;
    let shape = match rng.below(3) {
        0 => Shape::Box {
            half: [
                rng.range(0.3 * s, 0.9 * s),
                rng.range(0.3 * s, 0.9 * s),
                rng.range(0.3 * s, 0.9 * s),
            ],
        },
        1 => Shape::Sphere {
            radius: rng.range(0.35 * s, 0.9 * s),
        },
        _ => Shape::Cylinder {
            radius: rng.range(0.25 * s, 0.7 * s),
            half_height: rng.range(0.3 * s, 0.9 * s),
        },
    };
    let texture = Texture::random(rng, (1.2 * tex_scale, 3.0 * tex_scale));
    let grounded = rng.chance(0.5);
    let br = shape.bounding_radius();
    // Start on a ring, head through the middle so paths cross.
    let a0 = rng.range(0.0, std::f64::consts::TAU);
    let r0 = rng.range(1.5, 4.5);
    let a1 = a0 + std::f64::consts::PI + rng.range(-1.0, 1.0);
    let r1 = rng.range(0.5, 3.0);
    let z = if grounded {
        shape.half_height() + 1e-3
    } else {
        br + rng.range(0.2, 1.8)
    };
    let start = [r0 * libm::cos(a0), r0 * libm::sin(a0), z];
    let end = [r1 * libm::cos(a1), r1 * libm::sin(a1), z];
    let wob = rng.range(0.0, 0.6);
    let wobble = if grounded {
        [wob, wob * rng.f64(), 0.0]
    } else {
        [
            wob,
            wob * rng.f64(),
            (z - br - 0.05).clamp(0.0, 0.5) * rng.f64(),
        ]
    };
    let (initial_axis, spin_axis) = if grounded {
        (DVec3::Z, DVec3::Z)
    } else {
        (rng.unit_vector(), rng.unit_vector())
    };
    let sign = if rng.chance(0.5) { 1.0 } else { -1.0 };
    Object {
        shape,
        texture,
        grounded,
        start,
        end,
        wobble,
        wobble_cycles: rng.range(0.3, 1.2),
        wobble_phase: [
            rng.range(0.0, std::f64::consts::TAU),
            rng.range(0.0, std::f64::consts::TAU),
            rng.range(0.0, std::f64::consts::TAU),
        ],
        initial_axis: initial_axis.to_array(),
        initial_angle: rng.range(0.0, std::f64::consts::TAU),
        spin_axis: spin_axis.to_array(),
        spin: sign * rng.range(0.3, 3.0) * spin_scale,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meshes_are_closed_and_outward() {
        let shapes = [
            Shape::Box {
                half: [0.5, 0.3, 0.7],
            },
            Shape::Sphere { radius: 0.6 },
            Shape::Cylinder {
                radius: 0.4,
                half_height: 0.5,
            },
        ];
        for s in shapes {
            let m = Mesh::of_shape(&s);
            // Divergence theorem: sum over faces of (centroid . n) area = 3 V > 0,
            // and the vector area of a closed surface is zero.
            let mut vol3 = 0.0;
            let mut vec_area = DVec3::ZERO;
            for t in &m.tris {
                let a = 0.5 * (t.v[1] - t.v[0]).cross(t.v[2] - t.v[0]);
                let c = (t.v[0] + t.v[1] + t.v[2]) / 3.0;
                vol3 += c.dot(a);
                vec_area += a;
                assert!((a.normalize() - t.n).length() < 1e-9);
            }
            assert!(vol3 > 0.0, "{s:?} faces inward");
            assert!(vec_area.length() < 1e-9, "{s:?} is not closed");
        }
        let r = axis_angle(DVec3::new(0.0, 0.6, 0.8), 1.1);
        assert!((r * r.transpose() - DMat3::IDENTITY).abs_diff_eq(DMat3::ZERO, 1e-12));
    }
}
