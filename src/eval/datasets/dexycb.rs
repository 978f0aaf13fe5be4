//! DexYCB multi-view, as upstream's `data/dexycb.py` reads it:
//!
//! ```text
//! <root>/<seq>/tracks_3d.npz          tracks_2d (V, T, N, 2) px, tracks_2d_visibilities (V, T, N)
//! <root>/<seq>/view_XX/rgb/*.png      T frames per view, sorted by frame number
//! <root>/<seq>/view_XX/intrinsics_extrinsics.npz
//!                                     intrinsics (3, 3) or larger (top-left 3x3 used),
//!                                     extrinsics (4, 4) world-to-camera
//! ```
//! Views are `view_*` folders sorted by the number after the last `_`.

use std::path::Path;

use super::{
    choose_views, expect_shape, layout, numbered_dirs, numbered_images, prepare, read_views_of,
    repeat_frames, sequence_name, take_views, DatasetError, LoadOptions, Raw,
};
use crate::eval::scene::BenchmarkScene;
use crate::io::npz::NpzReader;

/// Reads and prepares the sequence folder `seq`.
pub fn load(seq: &Path, options: &LoadOptions) -> Result<BenchmarkScene, DatasetError> {
    let view_dirs = numbered_dirs(seq, "view_", true)?;
    if view_dirs.is_empty() {
        return Err(layout(seq, "no view_XX folders"));
    }
    let all_v = view_dirs.len();
    let mut intr = Vec::with_capacity(all_v * 9);
    let mut extr = Vec::with_capacity(all_v * 16);
    for dir in &view_dirs {
        let path = dir.join("intrinsics_extrinsics.npz");
        let mut cam = NpzReader::open(&path)?;
        let k = cam.read_f64("intrinsics")?;
        if k.shape.len() != 2 || k.shape[0] < 3 || k.shape[1] < 3 {
            return Err(layout(
                &path,
                format!("`intrinsics` has shape {:?}, expected (3, 3)", k.shape),
            ));
        }
        let cols = k.shape[1];
        for r in 0..3 {
            intr.extend_from_slice(&k.data[r * cols..r * cols + 3]);
        }
        let e = cam.read_f64("extrinsics")?;
        expect_shape(&path, "extrinsics", &e.shape, &[4, 4])?;
        extr.extend_from_slice(&e.data);
    }
    let ann_path = seq.join("tracks_3d.npz");
    let mut ann = NpzReader::open(&ann_path)?;
    let tracks = ann.read_f64("tracks_2d")?;
    let vis = ann.read_bool("tracks_2d_visibilities")?;
    if tracks.shape.len() != 4 || tracks.shape[3] != 2 || tracks.shape[0] != all_v {
        return Err(layout(
            &ann_path,
            format!(
                "`tracks_2d` has shape {:?}, expected ({all_v}, T, N, 2)",
                tracks.shape
            ),
        ));
    }
    let (t, n) = (tracks.shape[1], tracks.shape[2]);
    expect_shape(
        &ann_path,
        "tracks_2d_visibilities",
        &vis.shape,
        &[all_v, t, n],
    )?;

    let ext_t = repeat_frames(&extr, 16, 1);
    let sel = choose_views(seq, &ext_t, all_v, 1, options)?;
    let frames: Vec<_> = sel
        .iter()
        .map(|&v| numbered_images(&view_dirs[v].join("rgb"), "png"))
        .collect::<Result<_, _>>()?;
    let (video, h, w) = read_views_of(seq, &frames, t, "tracks_2d has")?;
    let v = sel.len();
    let raw = Raw {
        name: sequence_name(seq),
        video,
        views: v,
        frames: t,
        height: h,
        width: w,
        tracks: take_views(&tracks.data, t * n * 2, &sel),
        visible: take_views(&vis.data, t * n, &sel),
        points: n,
        intrinsics: repeat_frames(&take_views(&intr, 9, &sel), 9, t),
        extrinsics: repeat_frames(&take_views(&extr, 16, &sel), 16, t),
    };
    Ok(prepare(raw, options))
}
