//! Scenes with known geometry for the KLT, triangulation and lifting tests:
//! a textured ground plane (world z = 0) translating over time, seen by
//! cameras on a circle looking at the origin, with optional image-space
//! occluders. Ground truth is exact: the projections of known 3D points.
#![allow(dead_code, clippy::needless_range_loop)]

use glam::{DMat3, DMat4, DVec2, DVec3};
use mvtap::geometry::PinholeCamera;
use mvtap::Scene;

/// A look-at camera (OpenCV axes) at `centre`, focal `f`, principal point
/// at the image centre of a `size` x `size` image.
pub fn look_at(centre: DVec3, target: DVec3, f: f64, size: usize) -> PinholeCamera {
    let fwd = (target - centre).normalize();
    let right = fwd.cross(DVec3::Z).normalize();
    let down = fwd.cross(right);
    let r = DMat3::from_cols(right, down, fwd).transpose();
    let t = -(r * centre);
    let mut m = DMat4::from_mat3(r);
    m.w_axis = t.extend(1.0);
    let c = (size as f64 - 1.0) / 2.0;
    PinholeCamera {
        fx: f,
        fy: f,
        cx: c,
        cy: c,
        world_to_camera: m,
        distortion: None,
    }
}

/// Smooth, well-textured intensity in [0, 1] on the plane.
pub fn texture(x: f64, y: f64) -> f64 {
    let s = (7.1 * x + 1.3).sin() * (5.3 * y - 0.7).cos()
        + 0.7 * (11.7 * x + 9.1 * y).sin()
        + 0.5 * (3.3 * x - 13.9 * y + 2.0).cos()
        + 0.4 * (17.0 * x * y + 1.0).sin();
    0.5 + 0.19 * s
}

/// A different texture for occluders.
pub fn occluder_texture(x: f64, y: f64) -> f64 {
    0.5 + 0.3 * (0.9 * x).sin() * (0.7 * y).cos()
}

/// An image-space occluder: a square of side `side` px in `view`, over
/// `frames`, centred on the projection of point `point`.
#[derive(Clone)]
pub struct Occluder {
    pub view: usize,
    pub frames: std::ops::Range<usize>,
    pub point: usize,
    pub side: f64,
}

pub struct PlaneScene {
    pub scene: Scene<'static>,
    pub cameras: Vec<PinholeCamera>,
    /// `[N]` world points at t = 0.
    pub points: Vec<DVec3>,
    /// Plane velocity per frame (world units).
    pub velocity: DVec3,
    /// `[V][T][N][2]` exact projections.
    pub gt: Vec<f32>,
    /// `[V][T][N]` visible (not under an occluder, inside the frame).
    pub visible: Vec<bool>,
    /// `[V][T][H][W]` camera depth of the plane (world z = 0) per pixel.
    pub depth: Vec<f32>,
}

impl PlaneScene {
    pub fn point_at(&self, p: usize, t: usize) -> DVec3 {
        self.points[p] + self.velocity * t as f64
    }
}

/// Builds the scene. Cameras sit on a circle of radius 4 at height 3,
/// `spread_deg` apart; the plane moves by `velocity` per frame; queries are
/// at frame 0 in every view.
pub fn plane_scene(
    views: usize,
    frames: usize,
    size: usize,
    spread_deg: f64,
    velocity: DVec3,
    occluders: &[Occluder],
) -> PlaneScene {
    let cameras: Vec<PinholeCamera> = (0..views)
        .map(|v| {
            let a = (v as f64 * spread_deg - 0.5 * spread_deg * (views as f64 - 1.0)).to_radians();
            look_at(
                DVec3::new(4.0 * a.cos(), 4.0 * a.sin(), 3.0),
                DVec3::ZERO,
                size as f64 * 1.1,
                size,
            )
        })
        .collect();
    // Points on a grid near the centre.
    let g = 4;
    let points: Vec<DVec3> = (0..g * g)
        .map(|i| {
            DVec3::new(
                -0.45 + 0.3 * (i % g) as f64 + 0.037 * i as f64 % 0.05,
                -0.45 + 0.3 * (i / g) as f64,
                0.0,
            )
        })
        .collect();
    let n = points.len();
    let (h, w) = (size, size);
    let mut video = vec![0u8; views * frames * h * w * 3];
    let mut depth = vec![0f32; views * frames * h * w];
    let mut gt = vec![0f32; views * frames * n * 2];
    let mut visible = vec![true; views * frames * n];
    for v in 0..views {
        let cam = &cameras[v];
        let inv = cam.world_to_camera.inverse();
        let centre = inv.transform_point3(DVec3::ZERO);
        for t in 0..frames {
            let shift = velocity * t as f64;
            for p in 0..n {
                let (uv, _) = cam.project(points[p] + shift).expect("in front");
                let i = (v * frames + t) * n + p;
                gt[2 * i] = uv.x as f32;
                gt[2 * i + 1] = uv.y as f32;
                visible[i] =
                    uv.x >= 0.0 && uv.y >= 0.0 && uv.x <= w as f64 - 1.0 && uv.y <= h as f64 - 1.0;
            }
            let occ: Vec<(DVec2, f64)> = occluders
                .iter()
                .filter(|o| o.view == v && o.frames.contains(&t))
                .map(|o| {
                    let i = (v * frames + t) * n + o.point;
                    (
                        DVec2::new(gt[2 * i] as f64, gt[2 * i + 1] as f64),
                        o.side / 2.0,
                    )
                })
                .collect();
            for p in 0..n {
                let i = (v * frames + t) * n + p;
                let q = DVec2::new(gt[2 * i] as f64, gt[2 * i + 1] as f64);
                if occ
                    .iter()
                    .any(|(c, r)| (q - *c).abs().max_element() <= *r + 0.5)
                {
                    visible[i] = false;
                }
            }
            for y in 0..h {
                for x in 0..w {
                    let px = DVec2::new(x as f64, y as f64);
                    let value = if let Some((c, _)) = occ
                        .iter()
                        .find(|(c, r)| (px - *c).abs().max_element() <= *r)
                    {
                        occluder_texture(px.x - c.x + 3.0 * t as f64, px.y - c.y)
                    } else {
                        // 2x2 supersampling of the plane texture.
                        let mut acc = 0.0;
                        for (ox, oy) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)]
                        {
                            let d = inv.transform_vector3(DVec3::new(
                                (x as f64 + ox - cam.cx) / cam.fx,
                                (y as f64 + oy - cam.cy) / cam.fy,
                                1.0,
                            ));
                            let s = -centre.z / d.z;
                            let hit = centre + d * s - shift;
                            acc += texture(hit.x, hit.y);
                        }
                        acc / 4.0
                    };
                    let d = inv.transform_vector3(DVec3::new(
                        (x as f64 - cam.cx) / cam.fx,
                        (y as f64 - cam.cy) / cam.fy,
                        1.0,
                    ));
                    depth[((v * frames + t) * h + y) * w + x] = (-centre.z / d.z) as f32;
                    let b = (value.clamp(0.0, 1.0) * 255.0).round() as u8;
                    let o = (((v * frames + t) * h + y) * w + x) * 3;
                    video[o..o + 3].copy_from_slice(&[b, b, b]);
                }
            }
        }
    }
    let mut queries = vec![0f32; views * n * 3];
    for v in 0..views {
        for p in 0..n {
            let i = v * frames * n + p;
            queries[(v * n + p) * 3..][..3].copy_from_slice(&[0.0, gt[2 * i], gt[2 * i + 1]]);
        }
    }
    let mut intr = Vec::new();
    let mut extr = Vec::new();
    for cam in &cameras {
        for _ in 0..frames {
            intr.extend_from_slice(&[
                cam.fx as f32,
                0.0,
                cam.cx as f32,
                0.0,
                cam.fy as f32,
                cam.cy as f32,
                0.0,
                0.0,
                1.0,
            ]);
            let m = cam.world_to_camera.transpose().to_cols_array();
            extr.extend(m.iter().map(|&x| x as f32));
        }
    }
    let scene = Scene {
        video: video.into(),
        queries,
        intrinsics: Some(intr),
        extrinsics: Some(extr),
        distortion: None,
        views,
        frames,
        height: h,
        width: w,
        points: n,
    };
    PlaneScene {
        scene,
        cameras,
        points,
        velocity,
        gt,
        visible,
        depth,
    }
}

/// Mean and max pixel error of `tracks` against the ground truth over the
/// entries selected by `pick(view, frame, point)`.
pub fn errors(
    ps: &PlaneScene,
    tracks: &[f32],
    pick: impl Fn(usize, usize, usize) -> bool,
) -> (f64, f64, usize) {
    let s = &ps.scene;
    let (mut sum, mut max, mut count) = (0.0f64, 0.0f64, 0usize);
    for v in 0..s.views {
        for t in 0..s.frames {
            for p in 0..s.points {
                if !pick(v, t, p) {
                    continue;
                }
                let i = (v * s.frames + t) * s.points + p;
                let e = (((tracks[2 * i] - ps.gt[2 * i]) as f64).powi(2)
                    + ((tracks[2 * i + 1] - ps.gt[2 * i + 1]) as f64).powi(2))
                .sqrt();
                sum += e;
                max = max.max(e);
                count += 1;
            }
        }
    }
    (sum / count.max(1) as f64, max, count)
}
