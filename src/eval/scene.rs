//! Ground truth and predictions on disk (npz), and the in-memory benchmark
//! scene the dataset readers produce.
//!
//! A scene file holds `video` u8 (V, T, H, W, 3) (only its H and W are read
//! here), `queries` f32 (V, N, 3) as (t, x, y), `gt_tracks` f32 (V, T, N, 2)
//! in pixels, `gt_visibility` bool (V, T, N); `intrinsics` (V, T, 3, 3),
//! `extrinsics` (V, T, 4, 4) and `gt_points3d` (T, N, 3) may be present. A
//! prediction file holds `tracks` (V, T, N, 2) in pixels, `visibility` and,
//! optionally, `confidence` (V, T, N) probabilities; it is read as
//! [`Tracks`] and written by [`Tracks::write_npz`].

use std::path::{Path, PathBuf};

use crate::io::npz::{NpzError, NpzReader, NpzWriter};
use crate::scene::{Scene, Tracks};

use super::metrics::{EvalInput, MetricsError};

/// Errors reading or checking evaluation files.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The npz archive could not be read.
    #[error(transparent)]
    Npz(#[from] NpzError),
    /// An array has the wrong shape.
    #[error("{path}: `{array}` has shape {found:?}, expected {expected}")]
    Shape {
        /// The npz file.
        path: PathBuf,
        /// The array's name.
        array: String,
        /// Its shape.
        found: Vec<usize>,
        /// The shape expected, in words (`(V, T, N, 2)`).
        expected: String,
    },
    /// Prediction and ground truth disagree in shape.
    #[error(
        "prediction {pred} has shape (V, T, N) = {found:?}, ground truth {gt} has {expected:?}"
    )]
    Mismatch {
        /// The prediction file.
        pred: PathBuf,
        /// The ground-truth file.
        gt: PathBuf,
        /// The prediction's (V, T, N).
        found: [usize; 3],
        /// The ground truth's (V, T, N).
        expected: [usize; 3],
    },
    /// The metrics refused the inputs.
    #[error(transparent)]
    Metrics(#[from] MetricsError),
}

/// Ground truth of one scene, in the pixel grid of its video.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruth {
    /// Number of views V.
    pub views: usize,
    /// Number of frames T.
    pub frames: usize,
    /// Number of points N.
    pub points: usize,
    /// Video height H in pixels.
    pub height: usize,
    /// Video width W in pixels.
    pub width: usize,
    /// (V, N, 3) queries (t, x, y); t = T marks a point never seen in a view.
    pub queries: Vec<f32>,
    /// (V, T, N, 2) ground-truth (x, y) in pixels.
    pub tracks: Vec<f32>,
    /// (V, T, N) ground-truth visibility.
    pub visible: Vec<bool>,
}

impl GroundTruth {
    /// Borrows ground truth and prediction as the metrics' input; the
    /// prediction must have the same (V, T, N).
    pub fn input<'a>(&'a self, pred: &'a Tracks) -> Option<EvalInput<'a>> {
        if [pred.views, pred.frames, pred.points] != [self.views, self.frames, self.points] {
            return None;
        }
        Some(EvalInput {
            views: self.views,
            frames: self.frames,
            points: self.points,
            width: self.width as f64,
            height: self.height as f64,
            queries: &self.queries,
            gt_tracks: &self.tracks,
            gt_visible: &self.visible,
            pred_tracks: &pred.tracks,
            pred_visibility: &pred.visibility,
            pred_confidence: Some(&pred.confidence),
        })
    }
}

fn shape_err(path: &Path, array: &str, found: &[usize], expected: String) -> SceneError {
    SceneError::Shape {
        path: path.to_path_buf(),
        array: array.to_string(),
        found: found.to_vec(),
        expected,
    }
}

/// Reads a scene's ground truth: `queries`, `gt_tracks`, `gt_visibility`,
/// and H, W from the shape of `video` (or from scalar arrays `height` and
/// `width` when the file has no video).
pub fn load_ground_truth(path: &Path) -> Result<GroundTruth, SceneError> {
    let mut npz = NpzReader::open(path)?;
    let tracks = npz.read_f32("gt_tracks")?;
    if tracks.shape.len() != 4 || tracks.shape[3] != 2 {
        return Err(shape_err(
            path,
            "gt_tracks",
            &tracks.shape,
            "(V, T, N, 2)".into(),
        ));
    }
    let (v, t, n) = (tracks.shape[0], tracks.shape[1], tracks.shape[2]);
    let visible = npz.read_bool("gt_visibility")?;
    if visible.shape != [v, t, n] {
        return Err(shape_err(
            path,
            "gt_visibility",
            &visible.shape,
            format!("({v}, {t}, {n})"),
        ));
    }
    let queries = npz.read_f32("queries")?;
    if queries.shape != [v, n, 3] {
        return Err(shape_err(
            path,
            "queries",
            &queries.shape,
            format!("({v}, {n}, 3)"),
        ));
    }
    let (height, width) = if npz.contains("video") {
        let shape = npz.shape("video")?;
        if shape.len() != 5 || shape[0] != v || shape[1] != t {
            return Err(shape_err(
                path,
                "video",
                &shape,
                format!("({v}, {t}, H, W, 3)"),
            ));
        }
        (shape[2], shape[3])
    } else {
        let h = npz.read_f64("height")?;
        let w = npz.read_f64("width")?;
        match (h.data.as_slice(), w.data.as_slice()) {
            ([h], [w]) if *h >= 1.0 && *w >= 1.0 => (*h as usize, *w as usize),
            _ => {
                return Err(shape_err(
                    path,
                    "height",
                    &h.shape,
                    "a positive scalar".into(),
                ))
            }
        }
    };
    Ok(GroundTruth {
        views: v,
        frames: t,
        points: n,
        height,
        width,
        queries: queries.data,
        tracks: tracks.data,
        visible: visible.data,
    })
}

/// Reads a prediction: `tracks` (V, T, N, 2), `visibility` (V, T, N) and
/// optional `confidence` (V, T, N; 1 everywhere when absent, which the
/// metrics read as no confidence at all).
pub fn load_prediction(path: &Path) -> Result<Tracks, SceneError> {
    let mut npz = NpzReader::open(path)?;
    let tracks = npz.read_f32("tracks")?;
    if tracks.shape.len() != 4 || tracks.shape[3] != 2 {
        return Err(shape_err(
            path,
            "tracks",
            &tracks.shape,
            "(V, T, N, 2)".into(),
        ));
    }
    let shape = [tracks.shape[0], tracks.shape[1], tracks.shape[2]];
    let visibility = npz.read_f32("visibility")?;
    if visibility.shape != shape {
        return Err(shape_err(
            path,
            "visibility",
            &visibility.shape,
            format!("{shape:?}"),
        ));
    }
    let confidence = if npz.contains("confidence") {
        let c = npz.read_f32("confidence")?;
        if c.shape != shape {
            return Err(shape_err(
                path,
                "confidence",
                &c.shape,
                format!("{shape:?}"),
            ));
        }
        c.data
    } else {
        vec![1.0; visibility.data.len()]
    };
    Ok(Tracks {
        tracks: tracks.data,
        visibility: visibility.data,
        confidence,
        views: shape[0],
        frames: shape[1],
        points: shape[2],
    })
}

/// A benchmark sequence ready for a tracker: video, cameras, queries and
/// ground truth, after resizing and point sampling.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchmarkScene {
    /// Sequence name (its folder or file stem).
    pub name: String,
    /// (V, T, H, W, 3) RGB frames.
    pub video: Vec<u8>,
    /// (V, T, 3, 3) intrinsics, in pixels of the (resized) video.
    pub intrinsics: Vec<f32>,
    /// (V, T, 4, 4) world-to-camera extrinsics.
    pub extrinsics: Vec<f32>,
    /// Queries and ground truth, in pixels of the (resized) video.
    pub gt: GroundTruth,
}

impl BenchmarkScene {
    /// The tracker's input: the frames (borrowed), queries and cameras.
    pub fn scene(&self) -> Scene<'_> {
        let g = &self.gt;
        Scene {
            video: self.video.as_slice().into(),
            queries: g.queries.clone(),
            intrinsics: Some(self.intrinsics.clone()),
            extrinsics: Some(self.extrinsics.clone()),
            distortion: None,
            views: g.views,
            frames: g.frames,
            height: g.height,
            width: g.width,
            points: g.points,
        }
    }

    /// Writes the scene in the `mvtap synth` / metrics-fixture layout:
    /// `video`, `queries`, `intrinsics`, `extrinsics`, `gt_tracks`,
    /// `gt_visibility`.
    pub fn save(&self, path: &Path) -> Result<(), NpzError> {
        let g = &self.gt;
        let (v, t, n, h, w) = (g.views, g.frames, g.points, g.height, g.width);
        let mut out = NpzWriter::create(path)?;
        out.add_u8("video", &[v, t, h, w, 3], &self.video)?;
        out.add_f32("queries", &[v, n, 3], &g.queries)?;
        out.add_f32("intrinsics", &[v, t, 3, 3], &self.intrinsics)?;
        out.add_f32("extrinsics", &[v, t, 4, 4], &self.extrinsics)?;
        out.add_f32("gt_tracks", &[v, t, n, 2], &g.tracks)?;
        out.add_bool("gt_visibility", &[v, t, n], &g.visible)?;
        out.finish()
    }
}
