//! Harmony4D, as upstream's `data/harmony4d.py` reads it:
//!
//! ```text
//! <root>/<category>/<scene>/annotations.npy   a pickled dict (np.save of a dict):
//!     trajectory (V, T, N, 2) px, visibility (V, T, N), flow_filter_masks (V, N),
//!     intrinsics (V, 3, 3), extrinsics (V, 4, 4) world-to-camera
//! <root>/<category>/<scene>/camXX/*.jpg       views sorted by the number after `cam`
//! ```
//!
//! The pickle is read by [`crate::io::pickle::numpy`], which interprets plain
//! NumPy data only and executes nothing. An `annotations.npz` with the same
//! keys is read instead when present.
//!
//! Points are filtered as upstream does when sampling points: starting
//! from c = 0, c grows while at least `num_points` points are valid
//! (`flow_filter_masks`) in more than c views; at the first c where fewer
//! are, the points valid in at least c - 1 views are kept (every point when
//! that happens at c = 0; those valid in all V views when it never happens).
//! With `num_points = None` (which crashes upstream) the points valid in
//! every view are kept.

use std::path::{Path, PathBuf};

use super::{
    choose_views, dict_array, entries, expect_shape, layout, numbered_dirs, numbered_images,
    prepare, read_views_of, repeat_frames, sequence_name, take_points, take_views, DatasetError,
    LoadOptions, Raw,
};
use crate::eval::scene::BenchmarkScene;
use crate::io::npz::NpzReader;
use crate::io::pickle::numpy::read_npy_dict;

/// `<category>/<scene>` folders: categories sorted by name (upstream takes
/// the file system's order), scenes sorted by name within each.
pub fn list(root: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let mut out = Vec::new();
    for cat in entries(root, true)? {
        let dir = root.join(cat);
        for scene in entries(&dir, true)? {
            out.push(dir.join(scene));
        }
    }
    Ok(out)
}

struct Annotations {
    path: PathBuf,
    tracks: (Vec<usize>, Vec<f64>),
    visibility: (Vec<usize>, Vec<f64>),
    masks: (Vec<usize>, Vec<f64>),
    intrinsics: (Vec<usize>, Vec<f64>),
    extrinsics: (Vec<usize>, Vec<f64>),
}

fn read_annotations(seq: &Path) -> Result<Annotations, DatasetError> {
    const KEYS: [&str; 5] = [
        "trajectory",
        "visibility",
        "flow_filter_masks",
        "intrinsics",
        "extrinsics",
    ];
    let npz = seq.join("annotations.npz");
    let mut arrays = Vec::new();
    let path = if npz.exists() {
        let mut r = NpzReader::open(&npz)?;
        for k in KEYS {
            let a = r.read_f64(k)?;
            arrays.push((a.shape, a.data));
        }
        npz
    } else {
        let npy = seq.join("annotations.npy");
        let dict = read_npy_dict(&npy)?;
        for k in KEYS {
            arrays.push(dict_array(&npy, &dict, k)?);
        }
        npy
    };
    let mut it = arrays.into_iter();
    let mut next = || it.next().unwrap_or_default();
    Ok(Annotations {
        path,
        tracks: next(),
        visibility: next(),
        masks: next(),
        intrinsics: next(),
        extrinsics: next(),
    })
}

/// Upstream's choice of points from the (V, N) validity masks.
pub fn filter_points(
    masks: &[bool],
    views: usize,
    points: usize,
    num_points: Option<usize>,
) -> Vec<usize> {
    let counts: Vec<i64> = (0..points)
        .map(|p| (0..views).filter(|&v| masks[v * points + p]).count() as i64)
        .collect();
    let threshold = match num_points {
        None => views as i64,
        Some(k) => {
            let mut threshold: i64 = 0;
            for _ in 0..=views {
                let valid = counts.iter().filter(|&&c| c > threshold).count();
                if valid < k {
                    threshold -= 1;
                    break;
                }
                threshold += 1;
            }
            threshold.min(views as i64)
        }
    };
    (0..points).filter(|&p| counts[p] >= threshold).collect()
}

/// Reads and prepares the scene folder `seq`.
pub fn load(seq: &Path, options: &LoadOptions) -> Result<BenchmarkScene, DatasetError> {
    let cams = numbered_dirs(seq, "cam", false)?;
    if cams.is_empty() {
        return Err(layout(seq, "no camXX folders"));
    }
    let all_v = cams.len();
    let a = read_annotations(seq)?;
    let p = &a.path;
    let ts = &a.tracks.0;
    if ts.len() != 4 || ts[3] != 2 || ts[0] != all_v {
        return Err(layout(
            p,
            format!("`trajectory` has shape {ts:?}, expected ({all_v}, T, N, 2)"),
        ));
    }
    let (t, n) = (ts[1], ts[2]);
    expect_shape(p, "visibility", &a.visibility.0, &[all_v, t, n])?;
    expect_shape(p, "flow_filter_masks", &a.masks.0, &[all_v, n])?;
    expect_shape(p, "intrinsics", &a.intrinsics.0, &[all_v, 3, 3])?;
    expect_shape(p, "extrinsics", &a.extrinsics.0, &[all_v, 4, 4])?;

    let sel = choose_views(seq, &a.extrinsics.1, all_v, 1, options)?;
    let v = sel.len();
    let masks: Vec<bool> = take_views(&a.masks.1, n, &sel)
        .iter()
        .map(|&m| m != 0.0)
        .collect();
    let keep = filter_points(&masks, v, n, options.num_points);
    let tracks = take_points(
        &take_views(&a.tracks.1, t * n * 2, &sel),
        v * t,
        n,
        2,
        &keep,
    );
    let visible: Vec<bool> = take_views(&a.visibility.1, t * n, &sel)
        .iter()
        .map(|&x| x != 0.0)
        .collect();
    let visible = take_points(&visible, v * t, n, 1, &keep);

    let frames: Vec<_> = sel
        .iter()
        .map(|&i| numbered_images(&cams[i], "jpg"))
        .collect::<Result<_, _>>()?;
    let (video, h, w) = read_views_of(seq, &frames, t, "the annotations have")?;
    let raw = Raw {
        name: sequence_name(seq),
        video,
        views: v,
        frames: t,
        height: h,
        width: w,
        tracks,
        visible,
        points: keep.len(),
        intrinsics: repeat_frames(&take_views(&a.intrinsics.1, 9, &sel), 9, t),
        extrinsics: repeat_frames(&take_views(&a.extrinsics.1, 16, &sel), 16, t),
    };
    Ok(prepare(raw, options))
}

#[cfg(test)]
mod tests {
    use super::filter_points;

    #[test]
    fn harmony4d_point_filter_follows_upstream() {
        // 3 views, 4 points valid in 3, 2, 1, 0 views.
        let m = [
            true, true, true, false, //
            true, true, false, false, //
            true, false, false, false,
        ];
        // Need 2: 3 points are valid in > 0 views, 2 in > 1, 1 in > 2 (< 2):
        // the count stops at 2, and points valid in >= 1 view are kept.
        assert_eq!(filter_points(&m, 3, 4, Some(2)), vec![0, 1, 2]);
        // Need 5 (more than exist): stops at 0, keeps all.
        assert_eq!(filter_points(&m, 3, 4, Some(5)), vec![0, 1, 2, 3]);
        // Need 1: stops at 3 (none valid in > 3 views), keeps >= 2.
        assert_eq!(filter_points(&m, 3, 4, Some(1)), vec![0, 1]);
        assert_eq!(filter_points(&m, 3, 4, None), vec![0]);
    }
}
