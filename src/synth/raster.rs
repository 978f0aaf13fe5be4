//! The renderer: triangle rasterisation with a z-buffer, near-plane
//! clipping, back-face culling, perspective-correct interpolation of the
//! local surface position (which drives the solid textures and smooth
//! normals), Lambert plus ambient shading and S x S supersampling.
//!
//! Triangles are binned into 16 x 16 pixel tiles in scene order; each tile
//! is rasterised on its own (in parallel with the `threads` feature), in
//! bin order with a strict depth test, so the image does not depend on the
//! thread count. The same coverage and depth routine answers the ground
//! truth's depth queries at arbitrary sub-pixel points.

use glam::{DMat3, DVec2, DVec3};

use super::camera::Extrinsic;
use super::scene::{Pose, Shading, World};
use super::shadow::ShadowMap;

/// Near clipping plane (world units along the optical axis).
pub const NEAR: f64 = 0.05;
/// Tile side in pixels.
const TILE: usize = 16;

#[derive(Debug, Clone)]
struct ScreenTri {
    p: [DVec2; 3],
    /// 1 / z at each vertex.
    iz: [f64; 3],
    /// Local position / z at each vertex.
    az: [DVec3; 3],
    inv_area: f64,
    lo: DVec2,
    hi: DVec2,
    surface: u32,
    shading: Shading,
    /// World face normal.
    normal: DVec3,
}

fn edge(a: DVec2, b: DVec2, p: DVec2) -> f64 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

impl ScreenTri {
    /// Barycentrics (screen space) and depth at `q` if `q` is covered.
    #[inline]
    fn eval(&self, q: DVec2) -> Option<([f64; 3], f64)> {
        let l0 = edge(self.p[1], self.p[2], q) * self.inv_area;
        let l1 = edge(self.p[2], self.p[0], q) * self.inv_area;
        let l2 = edge(self.p[0], self.p[1], q) * self.inv_area;
        if l0 < 0.0 || l1 < 0.0 || l2 < 0.0 {
            return None;
        }
        let iz = l0 * self.iz[0] + l1 * self.iz[1] + l2 * self.iz[2];
        Some(([l0, l1, l2], 1.0 / iz))
    }

    /// Perspective-correct local position at barycentrics `l`, depth `z`.
    fn local(&self, l: [f64; 3], z: f64) -> DVec3 {
        (self.az[0] * l[0] + self.az[1] * l[1] + self.az[2] * l[2]) * z
    }
}

/// What lights one frame: the world, every surface's pose at that frame and,
/// with shadows on, the objects' shadow map (which darkens the sunlit term
/// where it is cast).
pub(crate) struct LitFrame<'a> {
    pub world: &'a World,
    pub poses: &'a [Pose],
    pub shadow: Option<&'a ShadowMap>,
}

/// One view at one frame, projected and binned, ready to render or query.
pub(crate) struct FrameGeometry {
    width: usize,
    height: usize,
    tiles_x: usize,
    tiles_y: usize,
    tris: Vec<ScreenTri>,
    bins: Vec<Vec<u32>>,
}

#[derive(Clone, Copy)]
struct ClipVert {
    cam: DVec3,
    local: DVec3,
}

impl FrameGeometry {
    /// Transforms, culls, clips, projects and bins every surface of `world`
    /// at `poses` for the camera (`k`, `ext`) and a `width` x `height` image.
    pub fn build(
        world: &World,
        poses: &[Pose],
        ext: &Extrinsic,
        k: &DMat3,
        width: usize,
        height: usize,
    ) -> Self {
        let tiles_x = width.div_ceil(TILE);
        let tiles_y = height.div_ceil(TILE);
        let mut tris = Vec::new();
        let (fx, skew, cx) = (k.x_axis.x, k.y_axis.x, k.z_axis.x);
        let (fy, cy) = (k.y_axis.y, k.z_axis.y);
        let project = |c: DVec3| {
            let (x, y) = (c.x / c.z, c.y / c.z);
            DVec2::new(fx * x + skew * y + cx, fy * y + cy)
        };
        let (xmax_img, ymax_img) = (width as f64 - 0.5, height as f64 - 0.5);
        for (surface, (mesh, pose)) in world.meshes.iter().zip(poses).enumerate() {
            for t in &mesh.tris {
                let normal = pose.rotation * t.n;
                let v: [ClipVert; 3] = std::array::from_fn(|i| ClipVert {
                    cam: ext.to_camera(pose.apply(t.v[i])),
                    local: t.v[i],
                });
                let n_cam = ext.rotation * normal;
                if n_cam.dot(v[0].cam) >= 0.0 {
                    continue; // back-facing
                }
                // Clip against z >= NEAR (Sutherland-Hodgman, one plane).
                let mut poly: [ClipVert; 4] = [v[0]; 4];
                let mut n = 0;
                for i in 0..3 {
                    let (a, b) = (v[i], v[(i + 1) % 3]);
                    let (ina, inb) = (a.cam.z >= NEAR, b.cam.z >= NEAR);
                    if ina {
                        poly[n] = a;
                        n += 1;
                    }
                    if ina != inb {
                        let s = (NEAR - a.cam.z) / (b.cam.z - a.cam.z);
                        poly[n] = ClipVert {
                            cam: a.cam + (b.cam - a.cam) * s,
                            local: a.local + (b.local - a.local) * s,
                        };
                        n += 1;
                    }
                }
                for f in 1..n.saturating_sub(1) {
                    let c = [poly[0], poly[f], poly[f + 1]];
                    let p = c.map(|c| project(c.cam));
                    let area = edge(p[0], p[1], p[2]);
                    if !area.is_finite() || area.abs() < 1e-14 {
                        continue;
                    }
                    let lo = p[0].min(p[1]).min(p[2]);
                    let hi = p[0].max(p[1]).max(p[2]);
                    if hi.x < -0.5 || hi.y < -0.5 || lo.x > xmax_img || lo.y > ymax_img {
                        continue;
                    }
                    tris.push(ScreenTri {
                        p,
                        iz: c.map(|c| 1.0 / c.cam.z),
                        az: c.map(|c| c.local / c.cam.z),
                        inv_area: 1.0 / area,
                        lo,
                        hi,
                        surface: surface as u32,
                        shading: t.shading,
                        normal,
                    });
                }
            }
        }
        let mut bins = vec![Vec::new(); tiles_x * tiles_y];
        let pix = |v: f64, n: usize| ((v + 0.5).floor().max(0.0) as usize).min(n - 1);
        for (i, t) in tris.iter().enumerate() {
            let (j0, j1) = (pix(t.lo.x, width) / TILE, pix(t.hi.x, width) / TILE);
            let (i0, i1) = (pix(t.lo.y, height) / TILE, pix(t.hi.y, height) / TILE);
            for ty in i0..=i1 {
                for tx in j0..=j1 {
                    bins[ty * tiles_x + tx].push(i as u32);
                }
            }
        }
        Self {
            width,
            height,
            tiles_x,
            tiles_y,
            tris,
            bins,
        }
    }

    /// Image width in pixels.
    pub fn width(&self) -> f64 {
        self.width as f64
    }

    /// Image height in pixels.
    pub fn height(&self) -> f64 {
        self.height as f64
    }

    /// Depth (camera z) of the nearest front-facing surface through image
    /// point (x, y), or `None` outside the image or where nothing is hit.
    pub fn depth_at(&self, x: f64, y: f64) -> Option<f64> {
        if !(x >= -0.5 && y >= -0.5 && x < self.width as f64 - 0.5 && y < self.height as f64 - 0.5)
        {
            return None;
        }
        let j = ((x + 0.5).floor() as usize).min(self.width - 1);
        let i = ((y + 0.5).floor() as usize).min(self.height - 1);
        let q = DVec2::new(x, y);
        let mut best: Option<f64> = None;
        for &ti in &self.bins[(i / TILE) * self.tiles_x + j / TILE] {
            if let Some((_, z)) = self.tris[ti as usize].eval(q) {
                if best.is_none_or(|b| z < b) {
                    best = Some(z);
                }
            }
        }
        best
    }

    /// Renders the frame: `height * width * 3` bytes, RGB, row-major, with
    /// `ss * ss` samples per pixel on a regular grid.
    pub fn render(&self, lit: &LitFrame, ss: usize) -> Vec<u8> {
        let band = |ty: usize| -> Vec<u8> {
            let y0 = ty * TILE;
            let rows = TILE.min(self.height - y0);
            let mut out = vec![0u8; rows * self.width * 3];
            for tx in 0..self.tiles_x {
                self.render_tile(lit, ss, tx, ty, &mut out);
            }
            out
        };
        #[cfg(feature = "threads")]
        let bands: Vec<Vec<u8>> = {
            use rayon::prelude::*;
            (0..self.tiles_y).into_par_iter().map(band).collect()
        };
        #[cfg(not(feature = "threads"))]
        let bands: Vec<Vec<u8>> = (0..self.tiles_y).map(band).collect();
        bands.concat()
    }

    fn render_tile(&self, lit: &LitFrame, ss: usize, tx: usize, ty: usize, out: &mut [u8]) {
        let (px0, py0) = (tx * TILE, ty * TILE);
        let cols = TILE.min(self.width - px0);
        let rows = TILE.min(self.height - py0);
        let (sw, sh) = (cols * ss, rows * ss);
        let inv_ss = 1.0 / ss as f64;
        // Sample (a, b) of the tile sits at x = px0 - 0.5 + (a + 0.5) / ss.
        let ox = px0 as f64 - 0.5;
        let oy = py0 as f64 - 0.5;
        let sample = |a: usize, b: usize| {
            DVec2::new(
                ox + (a as f64 + 0.5) * inv_ss,
                oy + (b as f64 + 0.5) * inv_ss,
            )
        };
        let mut depth = vec![f64::INFINITY; sw * sh];
        let mut id = vec![u32::MAX; sw * sh];
        let range = |lo: f64, hi: f64, origin: f64, n: usize| -> Option<(usize, usize)> {
            let a = ((lo - origin) * ss as f64 - 0.5).ceil().max(0.0);
            let b = ((hi - origin) * ss as f64 - 0.5).floor();
            if b < 0.0 || a > (n - 1) as f64 || a > b {
                return None;
            }
            Some((a as usize, (b as usize).min(n - 1)))
        };
        for &ti in &self.bins[ty * self.tiles_x + tx] {
            let t = &self.tris[ti as usize];
            let (Some((a0, a1)), Some((b0, b1))) =
                (range(t.lo.x, t.hi.x, ox, sw), range(t.lo.y, t.hi.y, oy, sh))
            else {
                continue;
            };
            for b in b0..=b1 {
                for a in a0..=a1 {
                    if let Some((_, z)) = t.eval(sample(a, b)) {
                        let s = b * sw + a;
                        if z < depth[s] {
                            depth[s] = z;
                            id[s] = ti;
                        }
                    }
                }
            }
        }
        let norm = 1.0 / (ss * ss) as f64;
        for r in 0..rows {
            for c in 0..cols {
                let mut sum = DVec3::ZERO;
                for b in r * ss..(r + 1) * ss {
                    for a in c * ss..(c + 1) * ss {
                        let ti = id[b * sw + a];
                        if ti != u32::MAX {
                            sum += self.shade(lit, ti, sample(a, b));
                        }
                    }
                }
                let rgb = sum * norm;
                let o = (r * self.width + px0 + c) * 3;
                for (k, v) in rgb.to_array().into_iter().enumerate() {
                    out[o + k] = (v * 255.0).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
    }

    /// Shaded colour of triangle `ti` at image point `q` (which it covers).
    fn shade(&self, lit: &LitFrame, ti: u32, q: DVec2) -> DVec3 {
        let (world, poses) = (lit.world, lit.poses);
        let t = &self.tris[ti as usize];
        // The sample was covered in the depth pass; clamp in case of
        // rounding on the edge.
        let (l, z) = t
            .eval(q)
            .unwrap_or(([1.0 / 3.0; 3], 3.0 / (t.iz[0] + t.iz[1] + t.iz[2])));
        let local = t.local(l, z);
        let surface = t.surface as usize;
        let albedo = world.textures[surface].albedo(local);
        let rot = poses[surface].rotation;
        let n = match t.shading {
            Shading::Unlit => return albedo,
            Shading::Flat => t.normal,
            Shading::Sphere => (rot * local).normalize_or(t.normal),
            Shading::CylinderSide => {
                (rot * DVec3::new(local.x, local.y, 0.0)).normalize_or(t.normal)
            }
        };
        let mut lambert = n.dot(world.light).max(0.0);
        if let (Some(map), true) = (lit.shadow, lambert > 0.0) {
            lambert *= map.lit(poses[surface].apply(local));
        }
        albedo * (world.ambient + (1.0 - world.ambient) * lambert)
    }
}
