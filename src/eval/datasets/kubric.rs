//! Kubric multi-view evaluation, as upstream's `data/kubric_eval.py` reads it:
//!
//! ```text
//! <root>/frames/<seq>/<view>/rgba_*.png      views and frames sorted by name
//! <root>/stacked_tracks/<seq>/tracks.npy     a pickled dict (np.save of a dict):
//!     coords (V, N, T, 2) px, occluded (V, N, T), is_bkgd (A, N, B) (entry [0, n, 0] used),
//!     cam_rot (V, T, 3, 3), cam_trans (V, T, 3), intrinsics (V, T, 3, 3)
//! ```
//!
//! A `tracks.npz` with the same keys is read instead when present. As
//! upstream: background points are dropped; extrinsics `[cam_rot | cam_trans]`
//! get rows 1 and 2 negated (COLMAP convention); after resizing, a point
//! outside `[0, W'-1] x [0, H'-1]` is marked occluded; points farther than
//! 1000 px from the image centre in any view and frame (or NaN) are dropped;
//! then `num_points` are drawn. Upstream draws after a NumPy shuffle and a
//! torch permutation; here one seeded draw does both.

use std::path::{Path, PathBuf};

use super::{
    choose_views, dict_array, draw_points, entries, expect_shape, layout, read_views_of,
    resize_raw, sequence_name, take_points, take_views, DatasetError, LoadOptions, Raw,
};
use crate::eval::scene::{BenchmarkScene, GroundTruth};
use crate::io::npz::NpzReader;
use crate::io::pickle::numpy::read_npy_dict;

/// `<root>/frames/<seq>` folders, sorted by name.
pub fn list(root: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let frames = root.join("frames");
    if !frames.is_dir() {
        return Err(layout(root, "no frames/ folder"));
    }
    Ok(entries(&frames, true)?
        .into_iter()
        .map(|n| frames.join(n))
        .collect())
}

const KEYS: [&str; 6] = [
    "coords",
    "occluded",
    "is_bkgd",
    "cam_rot",
    "cam_trans",
    "intrinsics",
];

/// Reads and prepares the sequence whose frames are in `seq`
/// (`<root>/frames/<name>`).
pub fn load(seq: &Path, options: &LoadOptions) -> Result<BenchmarkScene, DatasetError> {
    let name = sequence_name(seq);
    let root = seq
        .parent()
        .and_then(Path::parent)
        .ok_or_else(|| layout(seq, "expected <root>/frames/<seq>"))?;
    let ann_dir = root.join("stacked_tracks").join(&name);
    let npz = ann_dir.join("tracks.npz");
    let (path, mut arrays) = if npz.exists() {
        let mut r = NpzReader::open(&npz)?;
        let mut arrays = Vec::new();
        for k in KEYS {
            let a = r.read_f64(k)?;
            arrays.push((a.shape, a.data));
        }
        (npz, arrays)
    } else {
        let npy = ann_dir.join("tracks.npy");
        let dict = read_npy_dict(&npy)?;
        let arrays = KEYS
            .iter()
            .map(|k| dict_array(&npy, &dict, k))
            .collect::<Result<Vec<_>, _>>()?;
        (npy, arrays)
    };
    let (ks, kd) = arrays.pop().unwrap_or_default();
    let (ts, td) = arrays.pop().unwrap_or_default();
    let (rs, rd) = arrays.pop().unwrap_or_default();
    let (bs, bd) = arrays.pop().unwrap_or_default();
    let (os, od) = arrays.pop().unwrap_or_default();
    let (cs, cd) = arrays.pop().unwrap_or_default();
    if cs.len() != 4 || cs[3] != 2 {
        return Err(layout(
            &path,
            format!("`coords` has shape {cs:?}, expected (V, N, T, 2)"),
        ));
    }
    let (all_v, n, t) = (cs[0], cs[1], cs[2]);
    expect_shape(&path, "occluded", &os, &[all_v, n, t])?;
    if bs.len() != 3 || bs[1] != n || bs[0] == 0 || bs[2] == 0 {
        return Err(layout(
            &path,
            format!("`is_bkgd` has shape {bs:?}, expected (A, {n}, B)"),
        ));
    }
    expect_shape(&path, "cam_rot", &rs, &[all_v, t, 3, 3])?;
    expect_shape(&path, "cam_trans", &ts, &[all_v, t, 3])?;
    expect_shape(&path, "intrinsics", &ks, &[all_v, t, 3, 3])?;

    // World-to-camera [R | t], rows 1 and 2 negated.
    let mut extr = vec![0f64; all_v * t * 16];
    for i in 0..all_v * t {
        let m = &mut extr[i * 16..i * 16 + 16];
        for r in 0..3 {
            let sign = if r == 0 { 1.0 } else { -1.0 };
            for c in 0..3 {
                m[r * 4 + c] = sign * rd[i * 9 + r * 3 + c];
            }
            m[r * 4 + 3] = sign * td[i * 3 + r];
        }
        m[15] = 1.0;
    }

    let view_names = entries(seq, true)?;
    if view_names.len() != all_v {
        return Err(layout(
            seq,
            format!(
                "{} view folders, annotations have {all_v}",
                view_names.len()
            ),
        ));
    }
    let sel = choose_views(seq, &extr, all_v, t, options)?;
    let v = sel.len();
    let mut frames = Vec::new();
    for &i in &sel {
        let dir = seq.join(&view_names[i]);
        let imgs: Vec<PathBuf> = entries(&dir, false)?
            .into_iter()
            .filter(|f| f.starts_with("rgba_") && f.ends_with(".png"))
            .map(|f| dir.join(f))
            .collect();
        frames.push(imgs);
    }
    let (video, h, w) = read_views_of(seq, &frames, t, "the annotations have")?;

    // Dynamic points, (V, T, N) layout.
    let dynamic: Vec<usize> = (0..n).filter(|&p| bd[p * bs[2]] == 0.0).collect();
    let coords = take_views(&cd, n * t * 2, &sel);
    let occ = take_views(&od, n * t, &sel);
    let nd = dynamic.len();
    let mut tracks = vec![0f64; v * t * nd * 2];
    let mut visible = vec![false; v * t * nd];
    for vi in 0..v {
        for (j, &p) in dynamic.iter().enumerate() {
            for ti in 0..t {
                let src = (vi * n + p) * t + ti;
                let dst = (vi * t + ti) * nd + j;
                tracks[2 * dst] = coords[2 * src];
                tracks[2 * dst + 1] = coords[2 * src + 1];
                visible[dst] = occ[src] == 0.0;
            }
        }
    }
    let raw = Raw {
        name,
        video,
        views: v,
        frames: t,
        height: h,
        width: w,
        tracks,
        visible,
        points: nd,
        intrinsics: take_views(&kd, t * 9, &sel),
        extrinsics: take_views(&extr, t * 16, &sel),
    };
    let (video, oh, ow, intrinsics, sx, sy) = resize_raw(&raw, options);
    let scaled: Vec<f32> = raw
        .tracks
        .iter()
        .enumerate()
        .map(|(i, &x)| (x * if i % 2 == 0 { sx } else { sy }) as f32)
        .collect();
    let mut visible = raw.visible;
    for (i, vis) in visible.iter_mut().enumerate() {
        let (x, y) = (scaled[2 * i], scaled[2 * i + 1]);
        if x > (ow - 1) as f32 || x < 0.0 || y > (oh - 1) as f32 || y < 0.0 {
            *vis = false;
        }
    }
    let (cx, cy) = (ow as f32 / 2.0, oh as f32 / 2.0);
    let close: Vec<usize> = (0..nd)
        .filter(|&p| {
            (0..v * t).all(|o| {
                let i = o * nd + p;
                let (dx, dy) = (scaled[2 * i] - cx, scaled[2 * i + 1] - cy);
                (dx * dx + dy * dy).sqrt() < 1000.0
            })
        })
        .collect();
    let drawn = draw_points(close.len(), options.num_points, options.seed);
    let sel_pts: Vec<usize> = drawn.iter().map(|&i| close[i]).collect();
    let tracks = take_points(&scaled, v * t, nd, 2, &sel_pts);
    let visible = take_points(&visible, v * t, nd, 1, &sel_pts);
    let k = sel_pts.len();
    let queries = super::derive_queries(&tracks, &visible, v, t, k);
    Ok(BenchmarkScene {
        name: raw.name,
        video,
        intrinsics,
        extrinsics: raw.extrinsics.iter().map(|&x| x as f32).collect(),
        gt: GroundTruth {
            views: v,
            frames: t,
            points: k,
            height: oh,
            width: ow,
            queries,
            tracks,
            visible,
        },
    })
}
