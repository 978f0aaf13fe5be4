//! Panoptic Studio multi-view, as upstream's `data/panoptic.py` reads it:
//!
//! ```text
//! <root>/<seq>/tapvid3d_annotations.npz
//!     trajectories_pixelspace (V, T, N, 2) px, per_view_visibilities (V, T, N),
//!     intrinsics (V, 3, 3), extrinsics (V, 4, 4) world-to-camera
//! <root>/<seq>/ims/<view>/*.jpg       view folders named by integers, sorted by them
//! ```

use std::path::Path;

use super::{
    choose_views, expect_shape, layout, numbered_dirs, numbered_images, prepare, read_views_of,
    repeat_frames, sequence_name, take_views, DatasetError, LoadOptions, Raw,
};
use crate::eval::scene::BenchmarkScene;
use crate::io::npz::NpzReader;

/// Reads and prepares the sequence folder `seq`.
pub fn load(seq: &Path, options: &LoadOptions) -> Result<BenchmarkScene, DatasetError> {
    let view_dirs = numbered_dirs(&seq.join("ims"), "", false)?;
    if view_dirs.is_empty() {
        return Err(layout(seq, "no view folders under ims/"));
    }
    let all_v = view_dirs.len();
    let ann_path = seq.join("tapvid3d_annotations.npz");
    let mut ann = NpzReader::open(&ann_path)?;
    let tracks = ann.read_f64("trajectories_pixelspace")?;
    let vis = ann.read_bool("per_view_visibilities")?;
    let intr = ann.read_f64("intrinsics")?;
    let extr = ann.read_f64("extrinsics")?;
    if tracks.shape.len() != 4 || tracks.shape[3] != 2 || tracks.shape[0] != all_v {
        return Err(layout(
            &ann_path,
            format!(
                "`trajectories_pixelspace` has shape {:?}, expected ({all_v}, T, N, 2) for {all_v} view folders",
                tracks.shape
            ),
        ));
    }
    let (t, n) = (tracks.shape[1], tracks.shape[2]);
    expect_shape(
        &ann_path,
        "per_view_visibilities",
        &vis.shape,
        &[all_v, t, n],
    )?;
    expect_shape(&ann_path, "intrinsics", &intr.shape, &[all_v, 3, 3])?;
    expect_shape(&ann_path, "extrinsics", &extr.shape, &[all_v, 4, 4])?;

    let sel = choose_views(seq, &extr.data, all_v, 1, options)?;
    let frames: Vec<_> = sel
        .iter()
        .map(|&v| numbered_images(&view_dirs[v], "jpg"))
        .collect::<Result<_, _>>()?;
    let (video, h, w) = read_views_of(seq, &frames, t, "the annotations have")?;
    let raw = Raw {
        name: sequence_name(seq),
        video,
        views: sel.len(),
        frames: t,
        height: h,
        width: w,
        tracks: take_views(&tracks.data, t * n * 2, &sel),
        visible: take_views(&vis.data, t * n, &sel),
        points: n,
        intrinsics: repeat_frames(&take_views(&intr.data, 9, &sel), 9, t),
        extrinsics: repeat_frames(&take_views(&extr.data, 16, &sel), 16, t),
    };
    Ok(prepare(raw, options))
}
