//! `mvtap eval`: score predictions, or a tracker on a whole benchmark.
//!
//! * `mvtap eval --gt scene.npz --pred pred.npz|pred.csv|pred.json [--json]`:
//!   one scene (predictions as `mvtap track` writes them);
//! * `mvtap eval --gt SCENES/ --pred PREDS/`: every `SCENES/x.npz` with
//!   `PREDS/x.npz`, per-scene rows and their mean;
//! * `mvtap eval --dataset NAME --root DIR [--views K --sampling fps]
//!   (--weights W | --pred PREDS/)`: every sequence of a benchmark, written
//!   to `--out` as `results.md` and `results.json`.

use std::io::Write;
use std::path::{Path, PathBuf};

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use mvtap::eval::benchmark::{
    markdown_table, run_benchmark, Predictor, SavedPredictions, Tracking,
};
use mvtap::eval::datasets::{list_sequences, load_sequence, DatasetKind, LoadOptions};
use mvtap::eval::metrics::{evaluate_scene, MetricOptions, SceneReport};
use mvtap::eval::scene::{load_ground_truth, load_prediction};
use mvtap::eval::view_sampling::Sampling;
use mvtap::tracker::{open, Method, MethodSpec, Resolution, TrackOptions, Triangulation};

/// Arguments of `mvtap eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Ground-truth scene npz, or a folder of them.
    #[arg(long, conflicts_with = "dataset")]
    pub gt: Option<PathBuf>,
    /// Prediction npz (tracks, visibility, confidence), `.csv` or `.json` as
    /// `mvtap track` writes them, or a folder of npz named as the scenes;
    /// with --dataset, saved predictions to score.
    #[arg(long)]
    pub pred: Option<PathBuf>,
    /// Print JSON (fractions, the reference's key names) instead of a table.
    #[arg(long)]
    pub json: bool,
    /// A prediction is visible when visibility x confidence exceeds this.
    #[arg(long, default_value_t = 0.6)]
    pub vis_threshold: f32,
    /// Benchmark to run: dexycb, panoptic, harmony4d, kubric or synth.
    #[arg(long, requires = "root")]
    pub dataset: Option<DatasetKind>,
    /// Root folder of the benchmark.
    #[arg(long)]
    pub root: Option<PathBuf>,
    /// Views kept per sequence (all when absent).
    #[arg(long)]
    pub views: Option<usize>,
    /// View sampling: fps, nearest or random.
    #[arg(long, default_value_t = Sampling::Fps)]
    pub sampling: Sampling,
    /// Seed of point sampling and random view sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Points sampled per sequence; 0 keeps all.
    #[arg(long, default_value_t = 300)]
    pub points: usize,
    /// Frame size HxW the benchmark is resized to, or `native`
    /// (default 384x512; synth scenes default to native).
    #[arg(long)]
    pub resize: Option<String>,
    /// Tracker weights (safetensors / checkpoint).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Tracker to run with --weights: mvtap or cotracker3.
    #[arg(long, default_value = "mvtap")]
    pub method: String,
    /// Refinement iterations per window for --weights.
    #[arg(long, default_value_t = 4)]
    pub iters: usize,
    /// Resolution the tracker runs at: native (the benchmark's frames as
    /// read, as upstream's evaluation does), model, or HxW.
    #[arg(long, default_value = "native")]
    pub resolution: Resolution,
    /// Folder for results.md and results.json (benchmark mode; default: the
    /// current folder).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write each prepared benchmark scene to this folder as npz (for
    /// running another tracker on exactly the same inputs).
    #[arg(long)]
    pub save_scenes: Option<PathBuf>,
}

fn metric_options(args: &EvalArgs) -> MetricOptions {
    MetricOptions {
        visibility_threshold: args.vis_threshold,
        ..MetricOptions::default()
    }
}

/// Runs `mvtap eval`.
pub fn run(args: EvalArgs) -> Result<(), String> {
    if let Some(kind) = args.dataset {
        return run_dataset(kind, &args);
    }
    let (Some(gt), Some(pred)) = (&args.gt, &args.pred) else {
        return Err("eval: give --gt and --pred, or --dataset and --root".to_string());
    };
    let opts = metric_options(&args);
    if gt.is_dir() {
        let rows = eval_folders(gt, pred, &opts)?;
        let reports: Vec<SceneReport> = rows.iter().map(|(_, r)| r.clone()).collect();
        let mean = SceneReport::mean(&reports);
        if args.json {
            let mut scenes = serde_json::Map::new();
            for (name, r) in &rows {
                scenes.insert(name.clone(), r.to_json());
            }
            let value = serde_json::json!({
                "scenes": scenes,
                "mean": mean.as_ref().map(SceneReport::to_json),
            });
            println!(
                "{}",
                serde_json::to_string_pretty(&value).map_err(|e| e.to_string())?
            );
        } else {
            print!("{}", markdown_table(&rows, mean.as_ref()));
        }
        return Ok(());
    }
    let report = eval_pair(gt, pred, &opts)?;
    if args.json {
        let text = serde_json::to_string_pretty(&report.to_json()).map_err(|e| e.to_string())?;
        println!("{text}");
    } else {
        print_report(&report);
    }
    Ok(())
}

/// Predictions from `mvtap track`'s files: `.csv` and `.json` as it writes
/// them, anything else as a prediction npz.
fn read_prediction(pred: &Path) -> Result<mvtap::Tracks, String> {
    use mvtap::track_files::TrackFormat;
    let read = match TrackFormat::from_path(pred) {
        Ok(TrackFormat::Csv) => mvtap::Tracks::from_csv(pred).map_err(|e| e.to_string()),
        Ok(TrackFormat::Json) => mvtap::Tracks::from_json(pred).map_err(|e| e.to_string()),
        _ => load_prediction(pred).map_err(|e| e.to_string()),
    };
    read.map_err(|e| format!("eval: prediction: {e}"))
}

fn eval_pair(gt: &Path, pred: &Path, opts: &MetricOptions) -> Result<SceneReport, String> {
    let g = load_ground_truth(gt).map_err(|e| format!("eval: ground truth: {e}"))?;
    let p = read_prediction(pred)?;
    let input = g.input(&p).ok_or_else(|| {
        format!(
            "eval: {} has (V, T, N) = {:?} but {} has {:?}",
            pred.display(),
            [p.views, p.frames, p.points],
            gt.display(),
            [g.views, g.frames, g.points]
        )
    })?;
    evaluate_scene(&input, opts).map_err(|e| format!("eval: {}: {e}", gt.display()))
}

fn eval_folders(
    gt: &Path,
    pred: &Path,
    opts: &MetricOptions,
) -> Result<Vec<(String, SceneReport)>, String> {
    if !pred.is_dir() {
        return Err(format!(
            "eval: --gt {} is a folder, so --pred must be one too",
            gt.display()
        ));
    }
    let mut names: Vec<String> = std::fs::read_dir(gt)
        .map_err(|e| format!("eval: {}: {e}", gt.display()))?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".npz") && !n.starts_with('.'))
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(format!("eval: {}: no .npz scenes", gt.display()));
    }
    let missing: Vec<&String> = names.iter().filter(|n| !pred.join(n).is_file()).collect();
    if !missing.is_empty() {
        return Err(format!(
            "eval: {} lacks predictions for {} scene(s): {}",
            pred.display(),
            missing.len(),
            missing
                .iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    names
        .iter()
        .map(|n| {
            let stem = n.trim_end_matches(".npz").to_string();
            eval_pair(&gt.join(n), &pred.join(n), opts).map(|r| (stem, r))
        })
        .collect()
}

fn print_report(r: &SceneReport) {
    let m = &r.all;
    println!("{:<28} {:>8}", "metric", "value");
    for (k, v) in m.entries() {
        println!("{k:<28} {v:>8.4}");
    }
    println!();
    println!(
        "{:<28} {:>8} {:>8} {:>8}",
        "occlusion-frequency subset", "AJ", "δ_avg", "OA"
    );
    for (p, s) in &r.by_occlusion_frequency {
        println!(
            "{:<28} {:>8.4} {:>8.4} {:>8.4}",
            format!("top {p}% of tracks"),
            s.average_jaccard,
            s.average_pts_within_thresh,
            s.occlusion_accuracy
        );
    }
}

fn parse_resize(text: &str) -> Result<Option<(usize, usize)>, String> {
    if text.eq_ignore_ascii_case("native") {
        return Ok(None);
    }
    let bad = || format!("eval: --resize `{text}`: expected HxW (e.g. 384x512) or native");
    let (h, w) = text.split_once(['x', 'X']).ok_or_else(bad)?;
    let h: usize = h.trim().parse().map_err(|_| bad())?;
    let w: usize = w.trim().parse().map_err(|_| bad())?;
    if h == 0 || w == 0 {
        return Err(bad());
    }
    Ok(Some((h, w)))
}

fn tracker_for(args: &EvalArgs) -> Result<Box<dyn Predictor>, String> {
    match (&args.weights, &args.pred) {
        (Some(_), Some(_)) => Err("eval: give either --weights or --pred, not both".to_string()),
        (None, Some(dir)) => Ok(Box::new(SavedPredictions { dir: dir.clone() })),
        (Some(w), None) => load_tracker(&args.method, w, args.iters, args.resolution),
        (None, None) => Err(
            "eval: --dataset needs --weights (to track) or --pred (saved predictions)".to_string(),
        ),
    }
}

fn run_dataset(kind: DatasetKind, args: &EvalArgs) -> Result<(), String> {
    let root = args.root.as_ref().ok_or("eval: --dataset needs --root")?;
    let resize = match &args.resize {
        Some(t) => parse_resize(t)?,
        None if kind == DatasetKind::Synth => None,
        None => Some((384, 512)),
    };
    let load = LoadOptions {
        resize,
        num_points: (args.points > 0).then_some(args.points),
        views: args.views,
        sampling: args.sampling,
        seed: args.seed,
    };
    if let Some(dir) = &args.save_scenes {
        save_scenes(kind, root, &load, dir)?;
        if args.weights.is_none() && args.pred.is_none() {
            return Ok(());
        }
    }
    let tracker = tracker_for(args)?;
    let total = list_sequences(kind, root)
        .map_err(|e| format!("eval: {e}"))?
        .len() as u64;
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} scenes, {elapsed} {msg}")
            .map_err(|e| e.to_string())?,
    );
    let result = run_benchmark(
        kind,
        root,
        &load,
        &metric_options(args),
        tracker.as_ref(),
        |_, _, name| {
            bar.set_message(name.to_string());
            bar.inc(1);
        },
    )
    .map_err(|e| format!("eval: {e}"))?;
    bar.finish_and_clear();
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("."));
    std::fs::create_dir_all(&out).map_err(|e| format!("eval: {}: {e}", out.display()))?;
    let md = result.to_markdown();
    let json = serde_json::to_string_pretty(&result.to_json()).map_err(|e| e.to_string())?;
    let md_path = out.join("results.md");
    let json_path = out.join("results.json");
    for (path, text) in [(&md_path, &md), (&json_path, &json)] {
        mvtap::io::output::write_atomic(path, |w| w.write_all(text.as_bytes()))
            .map_err(|e| format!("eval: {}: {e}", path.display()))?;
    }
    if args.json {
        println!("{json}");
    } else {
        print!("{md}");
        eprintln!("wrote {} and {}", md_path.display(), json_path.display());
    }
    Ok(())
}

fn save_scenes(
    kind: DatasetKind,
    root: &Path,
    load: &LoadOptions,
    dir: &Path,
) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("eval: {}: {e}", dir.display()))?;
    for seq in list_sequences(kind, root).map_err(|e| format!("eval: {e}"))? {
        let scene = load_sequence(kind, &seq, load).map_err(|e| format!("eval: {e}"))?;
        let path = dir.join(format!("{}.npz", scene.name));
        scene.save(&path).map_err(|e| format!("eval: {e}"))?;
    }
    Ok(())
}

/// The tracker for `--method` from `--weights`, on the benchmark's inputs;
/// the weights' family must match the method.
fn load_tracker(
    method: &str,
    weights: &Path,
    iters: usize,
    resolution: Resolution,
) -> Result<Box<dyn Predictor>, String> {
    let method_kind = match method.to_ascii_lowercase().as_str() {
        "mvtap" => Method::Mvtap,
        "cotracker3" | "cotracker3_offline" => Method::Cotracker3,
        other => {
            return Err(format!(
                "eval: unknown --method `{other}` (expected mvtap or cotracker3)"
            ))
        }
    };
    let spec = MethodSpec {
        method: Some(method_kind),
        weights: Some(weights.to_path_buf()),
        triangulation: Some(Triangulation::None),
        ..MethodSpec::default()
    };
    let tracker = open(&spec, true).map_err(|e| format!("eval: {e}"))?;
    Ok(Box::new(Tracking {
        tracker,
        options: TrackOptions {
            iters,
            resolution,
            ..TrackOptions::default()
        },
        name: method.to_string(),
    }))
}
