//! Folders of `mvtap synth` scenes: one npz per scene with `video` u8
//! (V, T, H, W, 3), `queries` (V, N, 3), `intrinsics` (V, T, 3, 3),
//! `extrinsics` (V, T, 4, 4), `gt_tracks` (V, T, N, 2), `gt_visibility`
//! (V, T, N) (and `gt_points3d`, unused here). The scene's own queries are
//! kept; with `resize` the video, queries, tracks and intrinsics are
//! rescaled; `num_points` draws a seeded subset; `views` samples views.

use std::path::{Path, PathBuf};

use super::{
    choose_views, draw_points, entries, expect_shape, layout, resize_frames, take_points,
    take_views, DatasetError, LoadOptions,
};
use crate::eval::scene::{load_ground_truth, BenchmarkScene, GroundTruth};
use crate::io::npz::NpzReader;

/// The `*.npz` files of `root`, sorted by name.
pub fn list(root: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    Ok(entries(root, false)?
        .into_iter()
        .filter(|n| n.ends_with(".npz"))
        .map(|n| root.join(n))
        .collect())
}

/// Reads and prepares one scene file.
pub fn load(path: &Path, options: &LoadOptions) -> Result<BenchmarkScene, DatasetError> {
    let gt = load_ground_truth(path)?;
    let (all_v, t, n, h, w) = (gt.views, gt.frames, gt.points, gt.height, gt.width);
    let mut npz = NpzReader::open(path)?;
    let video = npz.read_u8("video")?;
    expect_shape(path, "video", &video.shape, &[all_v, t, h, w, 3])?;
    if t == 0 {
        return Err(layout(path, "the scene has no frames"));
    }
    // Cameras are optional (the metric fixtures have none): identity
    // matrices stand in, and view sampling then refuses to run.
    let has_cameras = npz.contains("intrinsics") && npz.contains("extrinsics");
    let (k, e) = if has_cameras {
        let k = npz.read_f64("intrinsics")?;
        expect_shape(path, "intrinsics", &k.shape, &[all_v, t, 3, 3])?;
        let e = npz.read_f64("extrinsics")?;
        expect_shape(path, "extrinsics", &e.shape, &[all_v, t, 4, 4])?;
        (k.data, e.data)
    } else if options.views.is_some() {
        return Err(layout(
            path,
            "view sampling needs `intrinsics` and `extrinsics`",
        ));
    } else {
        let eye = |m: usize| (0..m * m).map(move |i| if i % (m + 1) == 0 { 1.0 } else { 0.0 });
        (
            (0..all_v * t).flat_map(|_| eye(3)).collect(),
            (0..all_v * t).flat_map(|_| eye(4)).collect(),
        )
    };
    let sel = choose_views(path, &e, all_v, t, options)?;
    let v = sel.len();
    let (oh, ow) = options.resize.unwrap_or((h, w));
    let (sx, sy) = (ow as f64 / w as f64, oh as f64 / h as f64);
    let video = resize_frames(
        &take_views(&video.data, t * h * w * 3, &sel),
        v * t,
        h,
        w,
        oh,
        ow,
    );
    let mut intr = take_views(&k, t * 9, &sel);
    for m in intr.chunks_exact_mut(9) {
        for j in 0..3 {
            m[j] *= sx;
            m[3 + j] *= sy;
        }
    }
    let scale = |xy: &[f32], per: usize, off: usize| -> Vec<f32> {
        xy.iter()
            .enumerate()
            .map(|(i, &x)| match (i % per).checked_sub(off) {
                Some(0) => (x as f64 * sx) as f32,
                Some(1) => (x as f64 * sy) as f32,
                _ => x,
            })
            .collect()
    };
    let tracks = scale(&take_views(&gt.tracks, t * n * 2, &sel), 2, 0);
    let queries = scale(&take_views(&gt.queries, n * 3, &sel), 3, 1);
    let visible = take_views(&gt.visible, t * n, &sel);
    let pts = draw_points(n, options.num_points, options.seed);
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    Ok(BenchmarkScene {
        name,
        video,
        intrinsics: intr.into_iter().map(|x| x as f32).collect(),
        extrinsics: take_views(&e, t * 16, &sel)
            .into_iter()
            .map(|x| x as f32)
            .collect(),
        gt: GroundTruth {
            views: v,
            frames: t,
            points: pts.len(),
            height: oh,
            width: ow,
            queries: take_points(&queries, v, n, 3, &pts),
            tracks: take_points(&tracks, v * t, n, 2, &pts),
            visible: take_points(&visible, v * t, n, 1, &pts),
        },
    })
}
