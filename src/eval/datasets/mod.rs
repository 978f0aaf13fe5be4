//! Readers for the benchmarks of the MV-TAP paper, in the folder layouts the
//! MV-TAP repository's loaders read, and for folders of `mvtap synth` scenes.
//!
//! Every reader returns [`BenchmarkScene`]s prepared as upstream prepares
//! them:
//!
//! 1. frames are resized to `resize` (H, W) = (384, 512) by default with a
//!    Lanczos-3 filter (PIL's algorithm, which mediapy uses upstream);
//!    track coordinates are scaled by (W'/W, H'/H) and the first two rows
//!    of every intrinsic matrix likewise;
//! 2. NaN track coordinates become (-50, -50) in the resized grid;
//! 3. each (view, point) gets a query: frame `t*` and the track's position
//!    there, where `t*` is the last frame at which the running count of
//!    visible frames equals 1 (upstream's rule: the first visible frame when
//!    the point is visible in the next frame too, otherwise a later frame);
//!    a point never visible in a view gets frame T;
//! 4. `num_points` (default 300) points are drawn at random without
//!    replacement, seeded (upstream uses torch's global generator, so the
//!    same seed picks different points here).
//!
//! With `views = Some(K)` the reader first keeps K views chosen by
//! [`view_sampling`](crate::eval::view_sampling) on the camera centres (of
//! frame 0), as upstream's `scripts/sample_*_views.py` do offline; `None`
//! keeps every view (upstream's loaders on an already sampled folder).

use std::path::{Path, PathBuf};

use crate::eval::scene::{BenchmarkScene, GroundTruth, SceneError};
use crate::eval::view_sampling::{
    camera_centers, sample_views, Sampling, SplitMix64, ViewSamplingError,
};
use crate::io::npz::NpzError;
use crate::io::pickle::numpy::{PickleError, Value};

mod dexycb;
mod harmony4d;
mod kubric;
mod panoptic;
mod resize;
mod synth;

pub(crate) use resize::resize_frames;

/// Errors reading a benchmark.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file or folder could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// An npz file could not be read.
    #[error(transparent)]
    Npz(#[from] NpzError),
    /// A pickled npy file could not be read.
    #[error(transparent)]
    Pickle(#[from] PickleError),
    /// A scene file is malformed.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// An image could not be decoded.
    #[error("{path}: {reason}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What the decoder said.
        reason: String,
    },
    /// The layout or the arrays are not what the benchmark defines.
    #[error("{path}: {reason}")]
    Layout {
        /// The file or folder.
        path: PathBuf,
        /// What is not as expected.
        reason: String,
    },
    /// View sampling failed.
    #[error("{path}: {source}")]
    Views {
        /// The sequence.
        path: PathBuf,
        /// Why no views could be chosen.
        #[source]
        source: ViewSamplingError,
    },
}

pub(crate) fn layout(path: &Path, reason: impl Into<String>) -> DatasetError {
    DatasetError::Layout {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// The benchmarks `mvtap eval --dataset` reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DatasetKind {
    /// DexYCB multi-view: `<seq>/tracks_3d.npz`, `<seq>/view_XX/`.
    DexYcb,
    /// Panoptic Studio: `<seq>/tapvid3d_annotations.npz`, `<seq>/ims/<view>/`.
    Panoptic,
    /// Harmony4D: `<category>/<scene>/annotations.npy`, `camXX/`.
    Harmony4d,
    /// Kubric evaluation: `frames/<seq>/<view>/`, `stacked_tracks/<seq>/tracks.npy`.
    Kubric,
    /// A folder of `mvtap synth` scene npz files.
    Synth,
}

impl std::str::FromStr for DatasetKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "dexycb" => Ok(Self::DexYcb),
            "panoptic" => Ok(Self::Panoptic),
            "harmony4d" | "harmony" => Ok(Self::Harmony4d),
            "kubric" => Ok(Self::Kubric),
            "synth" => Ok(Self::Synth),
            _ => Err(format!(
                "unknown dataset `{s}` (expected dexycb, panoptic, harmony4d, kubric or synth)"
            )),
        }
    }
}

impl std::fmt::Display for DatasetKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::DexYcb => "dexycb",
            Self::Panoptic => "panoptic",
            Self::Harmony4d => "harmony4d",
            Self::Kubric => "kubric",
            Self::Synth => "synth",
        })
    }
}

/// How sequences are prepared.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadOptions {
    /// Output (H, W) in pixels; `None` keeps the native size. Default (384, 512).
    pub resize: Option<(usize, usize)>,
    /// Points kept per sequence; `None` keeps all. Default 300.
    pub num_points: Option<usize>,
    /// Views kept per sequence; `None` keeps all.
    pub views: Option<usize>,
    /// How views are chosen when `views` is set.
    pub sampling: Sampling,
    /// Seed of point sampling and of `random` view sampling.
    pub seed: u64,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            resize: Some((384, 512)),
            num_points: Some(300),
            views: None,
            sampling: Sampling::Fps,
            seed: 0,
        }
    }
}

/// The sequences of a benchmark root, in upstream's order.
pub fn list_sequences(kind: DatasetKind, root: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    match kind {
        DatasetKind::DexYcb | DatasetKind::Panoptic => sub_dirs(root),
        DatasetKind::Harmony4d => harmony4d::list(root),
        DatasetKind::Kubric => kubric::list(root),
        DatasetKind::Synth => synth::list(root),
    }
}

/// Reads and prepares one sequence (a path from [`list_sequences`]).
pub fn load_sequence(
    kind: DatasetKind,
    path: &Path,
    options: &LoadOptions,
) -> Result<BenchmarkScene, DatasetError> {
    match kind {
        DatasetKind::DexYcb => dexycb::load(path, options),
        DatasetKind::Panoptic => panoptic::load(path, options),
        DatasetKind::Harmony4d => harmony4d::load(path, options),
        DatasetKind::Kubric => kubric::load(path, options),
        DatasetKind::Synth => synth::load(path, options),
    }
}

pub(crate) fn io_err(path: &Path) -> impl Fn(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Entries of `dir` (names), skipping hidden and `_cache*` ones, sorted.
pub(crate) fn entries(dir: &Path, want_dir: bool) -> Result<Vec<String>, DatasetError> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(io_err(dir))? {
        let e = e.map_err(io_err(dir))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') || name.starts_with("_cache") {
            continue;
        }
        if e.path().is_dir() == want_dir {
            out.push(name);
        }
    }
    out.sort();
    Ok(out)
}

/// Sub-folders of `root`, sorted by name.
pub(crate) fn sub_dirs(root: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    Ok(entries(root, true)?
        .into_iter()
        .map(|n| root.join(n))
        .collect())
}

/// Sub-folders of `dir` whose name is `prefix` + an integer, sorted by it.
pub(crate) fn numbered_dirs(
    dir: &Path,
    prefix: &str,
    sep_last: bool,
) -> Result<Vec<PathBuf>, DatasetError> {
    let mut out = Vec::new();
    for name in entries(dir, true)? {
        let Some(rest) = name.strip_prefix(prefix) else {
            continue;
        };
        let digits = if sep_last {
            name.rsplit('_').next().unwrap_or("")
        } else {
            rest
        };
        let idx: i64 = digits
            .parse()
            .map_err(|_| layout(&dir.join(&name), "folder name does not end in a number"))?;
        out.push((idx, dir.join(name)));
    }
    out.sort();
    Ok(out.into_iter().map(|(_, p)| p).collect())
}

/// Images in `dir` with extension `ext`, sorted by the integer in their stem
/// after dropping an `rgba_` prefix (upstream's key).
pub(crate) fn numbered_images(dir: &Path, ext: &str) -> Result<Vec<PathBuf>, DatasetError> {
    let mut out = Vec::new();
    for name in entries(dir, false)? {
        let Some(stem) = name.strip_suffix(&format!(".{ext}")) else {
            continue;
        };
        let key = stem.replace("rgba_", "");
        let key = key.split('.').next().unwrap_or("");
        let idx: i64 = key
            .parse()
            .map_err(|_| layout(&dir.join(&name), "frame name is not a number"))?;
        out.push((idx, dir.join(name)));
    }
    out.sort();
    Ok(out.into_iter().map(|(_, p)| p).collect())
}

/// Decodes an image to RGB8; returns (H, W, pixels).
pub(crate) fn read_rgb(path: &Path) -> Result<(usize, usize, Vec<u8>), DatasetError> {
    let img = image::open(path).map_err(|e| DatasetError::Image {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let rgb = img.to_rgb8();
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    Ok((h, w, rgb.into_raw()))
}

/// Reads the frames of every view: (V, T, H, W, 3) and (T, H, W).
pub(crate) fn read_views(
    views: &[Vec<PathBuf>],
) -> Result<(Vec<u8>, usize, usize, usize), DatasetError> {
    let t = views.first().map_or(0, Vec::len);
    let mut size: Option<(usize, usize)> = None;
    let mut video = Vec::new();
    for frames in views {
        if frames.len() != t || t == 0 {
            let at = frames
                .first()
                .and_then(|p| p.parent())
                .unwrap_or(Path::new("."));
            return Err(layout(
                at,
                format!(
                    "view has {} frames, expected {t} (and at least 1)",
                    frames.len()
                ),
            ));
        }
        for f in frames {
            let (h, w, px) = read_rgb(f)?;
            if *size.get_or_insert((h, w)) != (h, w) {
                return Err(layout(f, "frame size differs from the first frame's"));
            }
            video.extend_from_slice(&px);
        }
    }
    let (h, w) = size.unwrap_or((0, 0));
    Ok((video, t, h, w))
}

/// [`read_views`] for a sequence whose annotations cover `frames` frames:
/// a different frame count is a layout error naming `seq`. `source` says
/// what holds the annotations ("the annotations have", "tracks_2d has").
pub(crate) fn read_views_of(
    seq: &Path,
    views: &[Vec<PathBuf>],
    frames: usize,
    source: &str,
) -> Result<(Vec<u8>, usize, usize), DatasetError> {
    let (video, ft, h, w) = read_views(views)?;
    if ft != frames {
        return Err(layout(
            seq,
            format!("views have {ft} frames but {source} {frames}"),
        ));
    }
    Ok((video, h, w))
}

/// The sequence's name: its folder's last component.
pub(crate) fn sequence_name(seq: &Path) -> String {
    seq.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// A sequence as read from disk, before upstream's preparation.
pub(crate) struct Raw {
    pub name: String,
    /// (V, T, H, W, 3).
    pub video: Vec<u8>,
    pub views: usize,
    pub frames: usize,
    pub height: usize,
    pub width: usize,
    /// (V, T, N, 2), pixels of the native grid; NaN allowed.
    pub tracks: Vec<f64>,
    /// (V, T, N).
    pub visible: Vec<bool>,
    pub points: usize,
    /// (V, T, 3, 3), native grid.
    pub intrinsics: Vec<f64>,
    /// (V, T, 4, 4).
    pub extrinsics: Vec<f64>,
}

/// Chooses views from the extrinsics of frame 0, `ext` being (V, T, 4, 4).
pub(crate) fn choose_views(
    path: &Path,
    ext: &[f64],
    views: usize,
    frames: usize,
    options: &LoadOptions,
) -> Result<Vec<usize>, DatasetError> {
    let Some(k) = options.views else {
        return Ok((0..views).collect());
    };
    let first: Vec<f64> = (0..views)
        .flat_map(|v| ext[v * frames * 16..v * frames * 16 + 16].iter().copied())
        .collect();
    let centers = camera_centers(&first, 16).map_err(|source| DatasetError::Views {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(sample_views(options.sampling, &centers, k, options.seed))
}

/// Keeps `sel` of the leading (view) axis of an array with `per` values per view.
pub(crate) fn take_views<T: Copy>(data: &[T], per: usize, sel: &[usize]) -> Vec<T> {
    sel.iter()
        .flat_map(|&v| data[v * per..(v + 1) * per].iter().copied())
        .collect()
}

/// Repeats per-view matrices (V, m) over T frames: (V, T, m).
pub(crate) fn repeat_frames(per_view: &[f64], m: usize, frames: usize) -> Vec<f64> {
    per_view
        .chunks_exact(m)
        .flat_map(|mat| std::iter::repeat_n(mat, frames).flatten().copied())
        .collect()
}

/// Upstream's query rule for every (view, point): (V, N, 3) from tracks
/// (V, T, N, 2) and visibility (V, T, N).
pub(crate) fn derive_queries(
    tracks: &[f32],
    visible: &[bool],
    v: usize,
    t: usize,
    n: usize,
) -> Vec<f32> {
    let mut q = vec![0f32; v * n * 3];
    for vi in 0..v {
        for ni in 0..n {
            let mut count = 0usize;
            let mut last_one = 0usize;
            for ti in 0..t {
                if visible[(vi * t + ti) * n + ni] {
                    count += 1;
                }
                if count == 1 {
                    last_one = ti;
                }
            }
            let i = (vi * t + last_one) * n + ni;
            let o = (vi * n + ni) * 3;
            q[o] = if count > 0 { last_one as f32 } else { t as f32 };
            q[o + 1] = tracks[2 * i];
            q[o + 2] = tracks[2 * i + 1];
        }
    }
    q
}

/// Keeps the points `sel` (in that order) of a (V, T, N, c) array.
pub(crate) fn take_points<T: Copy>(
    data: &[T],
    outer: usize,
    n: usize,
    c: usize,
    sel: &[usize],
) -> Vec<T> {
    let mut out = Vec::with_capacity(outer * sel.len() * c);
    for o in 0..outer {
        for &p in sel {
            out.extend_from_slice(&data[(o * n + p) * c..(o * n + p + 1) * c]);
        }
    }
    out
}

/// A seeded random draw of `min(k, n)` of `0..n`, in draw order.
pub(crate) fn draw_points(n: usize, k: Option<usize>, seed: u64) -> Vec<usize> {
    match k {
        None => (0..n).collect(),
        Some(k) => {
            let mut p = SplitMix64::new(seed).permutation(n);
            p.truncate(k.min(n));
            p
        }
    }
}

/// Scales tracks to the output grid (float32, as upstream) and replaces NaN
/// positions by (-50, -50); returns the f32 tracks.
pub(crate) fn scale_tracks(tracks: &[f64], sx: f64, sy: f64) -> Vec<f32> {
    let mut out = Vec::with_capacity(tracks.len());
    for p in tracks.chunks_exact(2) {
        let (x, y) = ((p[0] * sx) as f32, (p[1] * sy) as f32);
        if x.is_nan() || y.is_nan() {
            out.extend_from_slice(&[-50.0, -50.0]);
        } else {
            out.extend_from_slice(&[x, y]);
        }
    }
    out
}

/// Resizes video and intrinsics of `raw` to `options.resize`; returns
/// (video, H', W', intrinsics f32, sx, sy).
pub(crate) fn resize_raw(
    raw: &Raw,
    options: &LoadOptions,
) -> (Vec<u8>, usize, usize, Vec<f32>, f64, f64) {
    let (oh, ow) = options.resize.unwrap_or((raw.height, raw.width));
    let sx = ow as f64 / raw.width as f64;
    let sy = oh as f64 / raw.height as f64;
    let video = resize_frames(
        &raw.video,
        raw.views * raw.frames,
        raw.height,
        raw.width,
        oh,
        ow,
    );
    let mut k = raw.intrinsics.clone();
    for m in k.chunks_exact_mut(9) {
        for j in 0..3 {
            m[j] *= sx;
            m[3 + j] *= sy;
        }
    }
    (
        video,
        oh,
        ow,
        k.into_iter().map(|x| x as f32).collect(),
        sx,
        sy,
    )
}

/// Upstream's preparation of DexYCB, Panoptic and Harmony4D (steps 1-4 of
/// the module documentation).
pub(crate) fn prepare(raw: Raw, options: &LoadOptions) -> BenchmarkScene {
    let (video, oh, ow, intrinsics, sx, sy) = resize_raw(&raw, options);
    let (v, t, n) = (raw.views, raw.frames, raw.points);
    let tracks = scale_tracks(&raw.tracks, sx, sy);
    let queries = derive_queries(&tracks, &raw.visible, v, t, n);
    let sel = draw_points(n, options.num_points, options.seed);
    let gt = GroundTruth {
        views: v,
        frames: t,
        points: sel.len(),
        height: oh,
        width: ow,
        queries: take_points(&queries, v, n, 3, &sel),
        tracks: take_points(&tracks, v * t, n, 2, &sel),
        visible: take_points(&raw.visible, v * t, n, 1, &sel),
    };
    BenchmarkScene {
        name: raw.name,
        video,
        intrinsics,
        extrinsics: raw.extrinsics.iter().map(|&x| x as f32).collect(),
        gt,
    }
}

/// Checks an array's shape, with the path and name for the message.
pub(crate) fn expect_shape(
    path: &Path,
    name: &str,
    found: &[usize],
    expected: &[usize],
) -> Result<(), DatasetError> {
    if found != expected {
        return Err(layout(
            path,
            format!("`{name}` has shape {found:?}, expected {expected:?}"),
        ));
    }
    Ok(())
}

/// An array entry of a pickled dict as (shape, f64 data).
pub(crate) fn dict_array(
    path: &Path,
    dict: &std::collections::HashMap<String, Value>,
    key: &str,
) -> Result<(Vec<usize>, Vec<f64>), DatasetError> {
    match dict.get(key) {
        Some(Value::Array(a)) => {
            let data = a.to_f64().ok_or_else(|| {
                layout(
                    path,
                    format!("`{key}` has unsupported dtype {}", a.dtype.code),
                )
            })?;
            Ok((a.shape.clone(), data))
        }
        Some(_) => Err(layout(path, format!("`{key}` is not an array"))),
        None => {
            let mut keys: Vec<&String> = dict.keys().collect();
            keys.sort();
            Err(layout(
                path,
                format!("`{key}` is missing (found: {keys:?})"),
            ))
        }
    }
}
