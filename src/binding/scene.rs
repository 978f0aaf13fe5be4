//! A scene from flat arrays a binding borrows from its caller.

use crate::error::{Error, Result};
use crate::io::grid::grid_queries;
use crate::scene::Scene;

/// A multi-view scene as flat row-major arrays, borrowed from a caller
/// (a C program, a JS page, numpy). [`SceneArrays::scene`] checks every
/// size against the arrays' lengths — products that overflow included —
/// before the library reads a byte, then the scene's values.
#[derive(Debug, Clone, Copy)]
pub struct SceneArrays<'a> {
    /// Views V.
    pub views: usize,
    /// Frames T per view.
    pub frames: usize,
    /// Frame height H in pixels.
    pub height: usize,
    /// Frame width W in pixels.
    pub width: usize,
    /// `[V][T][H][W][3]` RGB bytes (borrowed, never copied).
    pub video: &'a [u8],
    /// `[V][N][3]` queries (t, x, y) in pixels, t the frame (`T`: not
    /// queried in this view); N is `len / (3 V)`. `None`: a grid of
    /// `grid_size` x `grid_size` points on frame 0 of every view.
    pub queries: Option<&'a [f32]>,
    /// Side of the query grid used when `queries` is `None`.
    pub grid_size: usize,
    /// Pinhole intrinsics `[V][T][3][3]`, or `[V][3][3]` for cameras that
    /// do not move (repeated over the frames); given with `extrinsics`.
    pub intrinsics: Option<&'a [f32]>,
    /// World-to-camera extrinsics `[V][T][4][4]`, or `[V][4][4]`.
    pub extrinsics: Option<&'a [f32]>,
}

impl<'a> SceneArrays<'a> {
    /// The arrays of a scene without cameras.
    pub fn new(
        views: usize,
        frames: usize,
        height: usize,
        width: usize,
        video: &'a [u8],
        queries: Option<&'a [f32]>,
    ) -> Self {
        Self {
            views,
            frames,
            height,
            width,
            video,
            queries,
            grid_size: 0,
            intrinsics: None,
            extrinsics: None,
        }
    }

    /// The library's scene over these arrays (the video borrowed, the
    /// small arrays copied), every size and value checked; errors name the array
    /// and the sizes ([`Error::Shape`], [`Error::Camera`], ...).
    pub fn scene(&self) -> Result<Scene<'a>> {
        let (v, t, h, w) = (self.views, self.frames, self.height, self.width);
        if v == 0 || t == 0 || h == 0 || w == 0 {
            return Err(Error::Shape(format!(
                "empty scene: V={v} T={t} H={h} W={w}"
            )));
        }
        let video_len = array_len("video", "V*T*H*W*3", &[v, t, h, w, 3])?;
        if self.video.len() != video_len {
            return Err(Error::Shape(format!(
                "video has {} bytes, expected V*T*H*W*3 = {v}*{t}*{h}*{w}*3",
                self.video.len()
            )));
        }
        let queries = match self.queries {
            Some(q) => {
                if q.len() % (3 * v) != 0 || q.is_empty() {
                    return Err(Error::Shape(format!(
                        "queries have {} values, expected V*N*3 = {v}*N*3 with N >= 1",
                        q.len()
                    )));
                }
                q.to_vec()
            }
            None if self.grid_size == 0 => {
                return Err(Error::Input(
                    "no queries: give query points or a grid size of at least 1".into(),
                ))
            }
            None => {
                let points = array_len("grid", "grid_size^2", &[self.grid_size, self.grid_size])?;
                // The grid is made here, so its size is bounded like an
                // array's: every view's grid is a set of points of its own.
                array_len("queries", "V*V*grid_size^2*3", &[v, v, points, 3])?;
                grid_queries(self.grid_size, v, t, 0, h, w).map_err(Error::Input)?
            }
        };
        let points = queries.len() / (3 * v);
        let intrinsics = self.camera("intrinsics", self.intrinsics, 9)?;
        let extrinsics = self.camera("extrinsics", self.extrinsics, 16)?;
        let scene = Scene {
            video: self.video.into(),
            queries,
            intrinsics,
            extrinsics,
            distortion: None,
            views: v,
            frames: t,
            height: h,
            width: w,
            points,
        };
        scene.validate()?;
        Ok(scene)
    }

    /// A camera array per frame, repeated over the frames when given per view.
    fn camera(&self, what: &str, values: Option<&[f32]>, size: usize) -> Result<Option<Vec<f32>>> {
        let Some(values) = values else {
            return Ok(None);
        };
        let (v, t) = (self.views, self.frames);
        let side = if size == 9 { 3 } else { 4 };
        let per_frame = array_len(what, "V*T*k", &[v, t, size])?;
        if values.len() == per_frame {
            return Ok(Some(values.to_vec()));
        }
        if values.len() == v * size {
            let mut out = Vec::with_capacity(per_frame);
            for view in values.chunks_exact(size) {
                for _ in 0..t {
                    out.extend_from_slice(view);
                }
            }
            return Ok(Some(out));
        }
        Err(Error::Camera(format!(
            "{what} have {} values, expected V*T*{size} = {v}*{t}*{size} ({v}x{t}x{side}x{side}) or V*{size} = {v}*{size} ({v}x{side}x{side})",
            values.len()
        )))
    }
}

/// `factors` multiplied: the length of the array `what` (its `formula`
/// says how it is formed, `V*T*H*W*3`), or [`Error::SizeOverflow`] when the
/// product leaves the address space (every factor is a caller's number; on
/// wasm32 `usize` is 32 bits). Bindings that form slices from pointers
/// use it for their lengths.
pub fn array_len(what: &str, formula: &str, factors: &[usize]) -> Result<usize> {
    factors
        .iter()
        .try_fold(1usize, |acc, &f| acc.checked_mul(f))
        .filter(|&n| n <= isize::MAX as usize / 4)
        .ok_or_else(|| Error::SizeOverflow {
            what: what.to_string(),
            formula: formula.to_string(),
            product: factors
                .iter()
                .map(|f| f.to_string())
                .collect::<Vec<_>>()
                .join("*"),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_checked_before_reading() {
        let video = vec![0u8; 2 * 3 * 8 * 8 * 3];
        let q = [0.0f32, 1.0, 1.0, 0.0, 2.0, 2.0];
        let ok = SceneArrays::new(2, 3, 8, 8, &video, Some(&q));
        assert_eq!(ok.scene().unwrap().points, 1);
        let e = SceneArrays::new(2, 3, 8, 8, &video[1..], Some(&q))
            .scene()
            .unwrap_err();
        assert!(e.to_string().starts_with("input: video has"), "{e}");
        let e = SceneArrays::new(usize::MAX, 3, 8, 8, &video, Some(&q))
            .scene()
            .unwrap_err();
        assert!(e.to_string().contains("overflows"), "{e}");
        let e = SceneArrays::new(2, 3, 8, 8, &video, Some(&q[..5]))
            .scene()
            .unwrap_err();
        assert!(e.to_string().contains("queries have 5 values"), "{e}");
        let e = SceneArrays::new(2, 3, 8, 8, &video, None)
            .scene()
            .unwrap_err();
        assert!(e.to_string().contains("no queries"), "{e}");
        let grid = SceneArrays {
            grid_size: usize::MAX,
            ..SceneArrays::new(2, 3, 8, 8, &video, None)
        };
        assert!(grid.scene().unwrap_err().to_string().contains("overflows"));
        let grid = SceneArrays {
            grid_size: 3,
            ..SceneArrays::new(2, 3, 8, 8, &video, None)
        };
        // Each view gets its own grid, queried in that view only.
        assert_eq!(grid.scene().unwrap().points, 2 * 9);
    }

    #[test]
    fn static_cameras_repeat_over_the_frames() {
        let video = vec![0u8; 2 * 3 * 8 * 8 * 3];
        let q = [0.0f32, 1.0, 1.0, 0.0, 2.0, 2.0];
        let k = [4.0f32, 0.0, 4.0, 0.0, 4.0, 4.0, 0.0, 0.0, 1.0];
        let e = [
            1.0f32, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 5.0, 0.0, 0.0, 0.0, 1.0,
        ];
        let ks: Vec<f32> = k.iter().chain(&k).copied().collect();
        let es: Vec<f32> = e.iter().chain(&e).copied().collect();
        let arrays = SceneArrays {
            intrinsics: Some(&ks),
            extrinsics: Some(&es),
            ..SceneArrays::new(2, 3, 8, 8, &video, Some(&q))
        };
        let scene = arrays.scene().unwrap();
        let k_all = scene.intrinsics.unwrap();
        assert_eq!(k_all.len(), 2 * 3 * 9);
        assert!(k_all.chunks_exact(9).all(|c| c == k));
        let short = SceneArrays {
            intrinsics: Some(&ks[..10]),
            ..arrays
        };
        let err = short.scene().unwrap_err().to_string();
        assert!(err.contains("intrinsics have 10 values"), "{err}");
    }
}
