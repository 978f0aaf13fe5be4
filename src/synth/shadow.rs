//! Cast shadows from the sun ([`SynthParams::shadows`](super::SynthParams)):
//! per frame, an orthographic height map of the objects along the light
//! direction (the ground and the backdrop cast none), looked up with a
//! bilinear percentage-closer filter so shadow edges are one texel soft.
//!
//! Heights are `dot(p, light)`: larger is nearer the sun. A surface point
//! is in shadow where some object surface above the same map texel lies
//! more than [`BIAS`] higher, which keeps lit faces free of self-shadowing
//! ("acne") from the map's discretisation.

use glam::{DVec2, DVec3};

use super::scene::{Pose, World, FIRST_OBJECT};

/// Side of a map texel in world units (a 256-pixel view of the scene sees
/// about 0.04 units per pixel, so shadow edges stay sharper than a pixel).
const TEXEL: f64 = 0.02;
/// Height margin (world units) before a point counts as shadowed.
const BIAS: f64 = 0.04;
/// Largest map side in texels (bounds the memory on huge object spreads).
const MAX_SIDE: usize = 2048;

/// The objects' height map along the light at one frame.
pub(crate) struct ShadowMap {
    /// Map axes, both orthogonal to the light (unit, world).
    u: DVec3,
    v: DVec3,
    light: DVec3,
    /// Map coordinates of texel (0, 0)'s centre.
    origin: DVec2,
    texel: f64,
    cols: usize,
    rows: usize,
    /// Highest object surface over each texel centre; `-inf` where none.
    height: Vec<f32>,
}

impl ShadowMap {
    /// Rasterises every object triangle of `world` at `poses` into the map.
    pub fn build(world: &World, poses: &[Pose]) -> Self {
        let light = world.light;
        let helper = if light.z.abs() < 0.9 {
            DVec3::Z
        } else {
            DVec3::X
        };
        let u = helper.cross(light).normalize();
        let v = light.cross(u);
        let to_map = |p: DVec3| (DVec2::new(p.dot(u), p.dot(v)), p.dot(light));
        let tris: Vec<[(DVec2, f64); 3]> = world
            .meshes
            .iter()
            .zip(poses)
            .skip(FIRST_OBJECT)
            .flat_map(|(mesh, pose)| {
                mesh.tris
                    .iter()
                    .map(move |t| std::array::from_fn(|i| to_map(pose.apply(t.v[i]))))
            })
            .collect();
        let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        for t in &tris {
            for (q, _) in t {
                lo = lo.min(*q);
                hi = hi.max(*q);
            }
        }
        if tris.is_empty() {
            (lo, hi) = (DVec2::ZERO, DVec2::ZERO);
        }
        let span = (hi - lo).max_element();
        let texel = TEXEL.max(span / (MAX_SIDE - 2) as f64);
        let origin = lo - DVec2::splat(texel);
        let cols = ((hi.x - origin.x) / texel).ceil() as usize + 2;
        let rows = ((hi.y - origin.y) / texel).ceil() as usize + 2;
        let mut map = Self {
            u,
            v,
            light,
            origin,
            texel,
            cols,
            rows,
            height: vec![f32::NEG_INFINITY; cols * rows],
        };
        for t in &tris {
            map.rasterise(t);
        }
        map
    }

    /// Keeps the triangle's height at every texel centre it covers.
    fn rasterise(&mut self, t: &[(DVec2, f64); 3]) {
        let p: [DVec2; 3] = t.map(|(q, _)| (q - self.origin) / self.texel);
        let area = (p[1] - p[0]).perp_dot(p[2] - p[0]);
        if area.abs() < 1e-12 {
            return; // edge-on to the light: covers nothing
        }
        let lo = p[0].min(p[1]).min(p[2]);
        let hi = p[0].max(p[1]).max(p[2]);
        let (c0, c1) = (lo.x.ceil().max(0.0) as usize, hi.x.floor() as usize);
        let (r0, r1) = (lo.y.ceil().max(0.0) as usize, hi.y.floor() as usize);
        for r in r0..=r1.min(self.rows - 1) {
            for c in c0..=c1.min(self.cols - 1) {
                let q = DVec2::new(c as f64, r as f64);
                let l0 = (p[2] - p[1]).perp_dot(q - p[1]) / area;
                let l1 = (p[0] - p[2]).perp_dot(q - p[2]) / area;
                let l2 = 1.0 - l0 - l1;
                if l0 < 0.0 || l1 < 0.0 || l2 < 0.0 {
                    continue;
                }
                let h = (l0 * t[0].1 + l1 * t[1].1 + l2 * t[2].1) as f32;
                let cell = &mut self.height[r * self.cols + c];
                if h > *cell {
                    *cell = h;
                }
            }
        }
    }

    /// Fraction of sunlight reaching world point `p`, in [0, 1]: the
    /// bilinear blend of the lit tests at the four nearest texel centres.
    pub fn lit(&self, p: DVec3) -> f64 {
        let q = (DVec2::new(p.dot(self.u), p.dot(self.v)) - self.origin) / self.texel;
        let h = p.dot(self.light) + BIAS;
        let (fx, fy) = (q.x.floor(), q.y.floor());
        let (ax, ay) = (q.x - fx, q.y - fy);
        let mut lit = 0.0;
        for (dr, wy) in [(0, 1.0 - ay), (1, ay)] {
            for (dc, wx) in [(0, 1.0 - ax), (1, ax)] {
                let (c, r) = (fx as i64 + dc, fy as i64 + dr);
                let blocked = c >= 0
                    && r >= 0
                    && (c as usize) < self.cols
                    && (r as usize) < self.rows
                    && f64::from(self.height[r as usize * self.cols + c as usize]) > h;
                if !blocked {
                    lit += wx * wy;
                }
            }
        }
        lit
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::rng::Rng;
    use crate::synth::scene::{Mesh, Shape};
    use crate::synth::texture::Texture;

    /// A unit cube (half extent 0.5) floating at height 2 under a sun
    /// straight overhead, tilted 30 degrees towards +x.
    fn world() -> (World, Vec<Pose>) {
        let tilt = 30f64.to_radians();
        let light = DVec3::new(libm::sin(tilt), 0.0, libm::cos(tilt));
        let cube = Mesh::of_shape(&Shape::Box {
            half: [0.5, 0.5, 0.5],
        });
        let world = World {
            meshes: vec![Mesh::ground(), Mesh::dome(), cube],
            textures: vec![Texture::random(&mut Rng::new(0, 0), (1.0, 1.0)); 3],
            objects: Vec::new(),
            light,
            ambient: 0.4,
        };
        let poses = vec![
            Pose::IDENTITY,
            Pose::IDENTITY,
            Pose {
                rotation: glam::DMat3::IDENTITY,
                translation: DVec3::new(0.0, 0.0, 2.0),
            },
        ];
        (world, poses)
    }

    #[test]
    fn the_cube_shades_the_ground_along_the_light_only() {
        let (world, poses) = world();
        let map = ShadowMap::build(&world, &poses);
        // The ray from ground point p towards the sun meets the cube's
        // centre at height 2 when p = (-2 tan 30, 0, 0).
        let under = DVec3::new(-2.0 * 30f64.to_radians().tan(), 0.0, 0.0);
        assert_eq!(map.lit(under), 0.0);
        assert_eq!(map.lit(under + DVec3::new(0.0, 0.3, 0.0)), 0.0);
        // Beside the shadow, straight below the cube, and on its top face.
        assert_eq!(map.lit(under + DVec3::new(0.0, 1.0, 0.0)), 1.0);
        assert_eq!(map.lit(DVec3::new(0.8, 0.0, 0.0)), 1.0);
        assert_eq!(map.lit(DVec3::new(0.0, 0.0, 2.5)), 1.0);
        // Across the shadow's edge the light rises from 0 to 1 within a
        // few texels.
        let edge_y = 0.5;
        let at = |dy: f64| map.lit(under + DVec3::new(0.0, edge_y + dy, 0.0));
        assert_eq!(at(-3.0 * TEXEL), 0.0);
        assert_eq!(at(3.0 * TEXEL), 1.0);
    }
}
