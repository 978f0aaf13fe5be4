//! Scoring a tracker on a whole benchmark: every sequence read, tracked and
//! evaluated, with per-scene rows and their mean.

use std::path::{Path, PathBuf};

use super::datasets::{list_sequences, load_sequence, DatasetError, DatasetKind, LoadOptions};
use super::metrics::{evaluate_scene, json_number, MetricOptions, SceneReport};
use super::scene::{load_prediction, BenchmarkScene};
use crate::scene::Tracks;
use crate::tracker::{NoObserver, PointTracker, TrackOptions};

/// Anything that gives predictions for a benchmark scene: a tracker of the
/// method layer ([`Tracking`]) or predictions saved earlier
/// ([`SavedPredictions`]).
///
/// `predict` returns (V, T, N, 2) pixel tracks and (V, T, N) visibility /
/// confidence for the scene's queries, in the scene's (resized) pixel grid.
pub trait Predictor {
    /// A short name for tables (`mvtap`, `cotracker3`, `saved`, ...).
    fn name(&self) -> &str;
    /// Predicts the scene's tracks; the error is a one-line message.
    fn predict(&self, scene: &BenchmarkScene) -> Result<Tracks, String>;
}

/// Any [`PointTracker`] run on the benchmark's scenes (their frames borrowed).
pub struct Tracking<T> {
    /// The tracker.
    pub tracker: T,
    /// Its options.
    pub options: TrackOptions,
    /// The name in tables.
    pub name: String,
}

impl<T: PointTracker> Predictor for Tracking<T> {
    fn name(&self) -> &str {
        &self.name
    }
    fn predict(&self, scene: &BenchmarkScene) -> Result<Tracks, String> {
        self.tracker
            .track(&scene.scene(), &self.options, &mut NoObserver)
            .map_err(|e| e.to_string())
    }
}

/// Predictions computed elsewhere: `<dir>/<scene name>.npz` in the layout of
/// [`load_prediction`].
#[derive(Debug, Clone)]
pub struct SavedPredictions {
    /// Folder of prediction files.
    pub dir: PathBuf,
}

impl Predictor for SavedPredictions {
    fn name(&self) -> &str {
        "saved"
    }
    fn predict(&self, scene: &BenchmarkScene) -> Result<Tracks, String> {
        let path = self.dir.join(format!("{}.npz", scene.name));
        load_prediction(&path).map_err(|e| e.to_string())
    }
}

/// Errors of a benchmark run.
#[derive(Debug, thiserror::Error)]
pub enum BenchmarkError {
    /// A sequence could not be read.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The tracker failed on a scene.
    #[error("scene {scene}: tracker: {message}")]
    Tracker {
        /// The scene's name.
        scene: String,
        /// The tracker's error.
        message: String,
    },
    /// Prediction and scene disagree, or the metrics refused them.
    #[error("scene {scene}: {message}")]
    Metrics {
        /// The scene's name.
        scene: String,
        /// What disagrees.
        message: String,
    },
    /// The root holds no sequence.
    #[error("{0}: no sequences found")]
    Empty(PathBuf),
}

/// Per-scene reports and their mean.
#[derive(Debug, Clone)]
pub struct BenchmarkResult {
    /// Which benchmark.
    pub dataset: String,
    /// Tracker name.
    pub method: String,
    /// `(scene name, report)` in reading order.
    pub scenes: Vec<(String, SceneReport)>,
    /// Mean over scenes (NaN-skipping per metric).
    pub mean: Option<SceneReport>,
}

/// Scores one scene's prediction.
pub fn score_scene(
    scene: &BenchmarkScene,
    pred: &Tracks,
    metric_options: &MetricOptions,
) -> Result<SceneReport, BenchmarkError> {
    let g = &scene.gt;
    let input = g.input(pred).ok_or_else(|| BenchmarkError::Metrics {
        scene: scene.name.clone(),
        message: format!(
            "prediction has (V, T, N) = {:?}, scene has {:?}",
            [pred.views, pred.frames, pred.points],
            [g.views, g.frames, g.points]
        ),
    })?;
    evaluate_scene(&input, metric_options).map_err(|e| BenchmarkError::Metrics {
        scene: scene.name.clone(),
        message: e.to_string(),
    })
}

/// Reads every sequence of `root`, tracks it and scores it. `progress` is
/// called with (scenes done, total, name of the scene just done).
pub fn run_benchmark(
    kind: DatasetKind,
    root: &Path,
    load: &LoadOptions,
    metric_options: &MetricOptions,
    tracker: &dyn Predictor,
    mut progress: impl FnMut(usize, usize, &str),
) -> Result<BenchmarkResult, BenchmarkError> {
    let seqs = list_sequences(kind, root)?;
    if seqs.is_empty() {
        return Err(BenchmarkError::Empty(root.to_path_buf()));
    }
    let mut scenes = Vec::new();
    for (i, path) in seqs.iter().enumerate() {
        let scene = load_sequence(kind, path, load)?;
        let pred = tracker
            .predict(&scene)
            .map_err(|message| BenchmarkError::Tracker {
                scene: scene.name.clone(),
                message,
            })?;
        let report = score_scene(&scene, &pred, metric_options)?;
        progress(i + 1, seqs.len(), &scene.name);
        scenes.push((scene.name, report));
    }
    let reports: Vec<SceneReport> = scenes.iter().map(|(_, r)| r.clone()).collect();
    Ok(BenchmarkResult {
        dataset: kind.to_string(),
        method: tracker.name().to_string(),
        mean: SceneReport::mean(&reports),
        scenes,
    })
}

fn pct(v: f64) -> String {
    if v.is_nan() {
        "-".to_string()
    } else {
        format!("{:.2}", 100.0 * v)
    }
}

/// A markdown table of per-scene and mean rows, in percent: AJ, delta_avg,
/// OA, delta_occ, then AJ of the 25% most often occluded tracks.
pub fn markdown_table(rows: &[(String, SceneReport)], mean: Option<&SceneReport>) -> String {
    let mut s = String::from(
        "| scene | AJ | δ_avg | OA | δ_occ | J@1 | J@2 | J@4 | J@8 | J@16 | AJ (top 25% occl.) |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let mut row = |name: &str, r: &SceneReport| {
        let m = &r.all;
        let top = r
            .by_occlusion_frequency
            .first()
            .map_or(f64::NAN, |(_, t)| t.average_jaccard);
        s.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            pct(m.average_jaccard),
            pct(m.average_pts_within_thresh),
            pct(m.occlusion_accuracy),
            pct(m.occluded_pts_within_thresh),
            pct(m.jaccard[0]),
            pct(m.jaccard[1]),
            pct(m.jaccard[2]),
            pct(m.jaccard[3]),
            pct(m.jaccard[4]),
            pct(top),
        ));
    };
    for (name, r) in rows {
        row(name, r);
    }
    if let Some(m) = mean {
        row("**mean**", m);
    }
    s
}

impl BenchmarkResult {
    /// The markdown table with a title line.
    pub fn to_markdown(&self) -> String {
        format!(
            "## {} ({} scenes, {})\n\n{}",
            self.dataset,
            self.scenes.len(),
            self.method,
            markdown_table(&self.scenes, self.mean.as_ref())
        )
    }

    /// JSON: `dataset`, `method`, `scenes` (name to report) and `mean`.
    pub fn to_json(&self) -> serde_json::Value {
        let mut scenes = serde_json::Map::new();
        for (name, r) in &self.scenes {
            scenes.insert(name.clone(), r.to_json());
        }
        serde_json::json!({
            "dataset": self.dataset,
            "method": self.method,
            "num_scenes": json_number(self.scenes.len() as f64),
            "scenes": scenes,
            "mean": self.mean.as_ref().map(SceneReport::to_json),
        })
    }
}
