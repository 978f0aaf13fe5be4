//! `mvtap quality`: the no-weights tracker on the fixed evaluation set (or
//! the held-out set, or the scene files of a folder with `--dir`), with
//! OpenCV's pyramidal LK as a baseline row when python3 with cv2 is
//! available; `--fit` refits the occlusion model; `--online` scores the
//! online weight-free tracker.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use mvtap::eval::quality::{
    benchmark, fit_data, fit_occlusion, lift_accuracy, markdown_table, External, LabelledScene,
    Method, QualityRow, SceneSet, EVAL_SEEDS, FIT_L2, FIT_STAYS,
};
use mvtap::eval::scene::{load_ground_truth, load_prediction};
use mvtap::eval::scene_dir::{benchmark_files, scene_files};
use mvtap::geometry::refine::RefineParams;
use mvtap::klt::KltParams;
use mvtap::occlusion::features::FEATURE_NAMES;
use mvtap::occlusion::{fit_model, OcclusionModel};
use mvtap::tracker::Tracks;
use mvtap::Scene;

/// Arguments of `mvtap quality`.
#[derive(clap::Args, Debug)]
pub struct QualityArgs {
    /// Use the first N scenes of the set (all by default).
    #[arg(long)]
    pub scenes: Option<usize>,
    /// Scene set: eval (seeds 101-808), heldout (another generator
    /// configuration, seeds 7001-7008) or fit (the occlusion model's
    /// fitting scenes: seeds 9001-9012 in the evaluation configuration,
    /// 7101-7112 in the held-out one, both again with cast shadows
    /// (9301-9312, 7301-7312) and with shadows and photograph-like
    /// textures (9401-9408, 7401-7408), and queried at random frames in
    /// the evaluation configuration (9501-9508)).
    #[arg(long, value_enum, default_value_t = SetArg::Eval)]
    pub set: SetArg,
    /// Score every scene npz of this folder (with ground truth, in the
    /// `mvtap synth` layout, e.g. written by tools/render_scenes.py)
    /// instead of a generated set.
    #[arg(long, conflicts_with_all = ["scenes", "set", "fit"])]
    pub dir: Option<PathBuf>,
    /// Window length of the per-window triangulation row.
    #[arg(long, default_value_t = 8)]
    pub window: usize,
    /// Neighbours of the temporal 3D propagation (0: off).
    #[arg(long, default_value_t = RefineParams::default().neighbours)]
    pub neighbours: usize,
    /// Search radius of the propagation's neighbours (world units).
    #[arg(long, default_value_t = RefineParams::default().neighbour_radius)]
    pub neighbour_radius: f64,
    /// Refit the occlusion model on the set's scenes (use `--set fit`) and
    /// print its numbers instead of the table.
    #[arg(long)]
    pub fit: bool,
    /// With --fit: fit on every scene npz of this folder (written by
    /// `mvtap synth`, with ground truth) instead of generating the set.
    #[arg(long, requires = "fit")]
    pub fit_dir: Option<PathBuf>,
    /// With --fit: also write the model as JSON here (for `mvtap track
    /// --occlusion-model`).
    #[arg(long, requires = "fit")]
    pub fit_out: Option<PathBuf>,
    /// The occlusion model of the last row (JSON, as `--fit --fit-out`
    /// writes it); the shipped fit by default.
    #[arg(long, conflicts_with = "fit")]
    pub occlusion_model: Option<PathBuf>,
    /// Score the online weight-free tracker instead (frames pushed one at
    /// a time: Lucas-Kanade forwards, triangulation per frame, the
    /// occlusion model's causal filter; docs/online.md): its per-view and
    /// occlusion rows, to set beside the offline table. OpenCV's row is
    /// left out (it is offline).
    #[arg(long, conflicts_with = "fit")]
    pub online: bool,
    /// Leave out OpenCV's row.
    #[arg(long)]
    pub no_opencv: bool,
    /// The OpenCV script (default: tools/opencv_lk.py of this source tree).
    #[arg(long)]
    pub opencv_script: Option<PathBuf>,
    /// Error threshold passed to the OpenCV script (its default when absent).
    #[arg(long)]
    pub opencv_err: Option<f32>,
}

/// `--set` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum SetArg {
    Eval,
    Heldout,
    Fit,
}

impl From<SetArg> for SceneSet {
    fn from(s: SetArg) -> Self {
        match s {
            SetArg::Eval => SceneSet::Eval,
            SetArg::Heldout => SceneSet::Heldout,
            SetArg::Fit => SceneSet::Fit,
        }
    }
}

pub fn run(args: QualityArgs) -> Result<(), String> {
    let set = SceneSet::from(args.set);
    let total = set.seeds().len();
    let scenes = args.scenes.unwrap_or(total);
    if scenes == 0 || scenes > total {
        return Err(format!("--scenes must be 1-{total}"));
    }
    if args.window == 0 {
        return Err("--window must be at least 1".into());
    }
    let klt = KltParams::default();
    let refine = RefineParams {
        neighbours: args.neighbours,
        neighbour_radius: args.neighbour_radius,
        ..RefineParams::default()
    };
    match &args.dir {
        Some(dir) => eprintln!("scene files of {}", dir.display()),
        None => eprintln!("{} (first {scenes} used)", set.describe()),
    }
    if args.fit {
        let m = match &args.fit_dir {
            None => fit_occlusion(set, scenes, &klt, &refine).map_err(|e| e.to_string())?,
            Some(dir) => fit_from_dir(dir, &klt, &refine)?,
        };
        println!("| feature | weight |\n| --- | --- |");
        for (name, w) in FEATURE_NAMES.iter().zip(&m.weights) {
            println!("| {name} | {w:.4} |");
        }
        println!(
            "\nprior {:.4}, stay {:.2}, calibration a {:.4}, b {:.4}",
            m.prior, m.stay, m.calibration[0], m.calibration[1]
        );
        println!(
            "\nweights: {:?}",
            m.weights.map(|w| (w * 1e4).round() / 1e4)
        );
        if let Some(path) = &args.fit_out {
            let text = serde_json::to_string_pretty(&m).map_err(|e| e.to_string())?;
            mvtap::io::output::write_atomic(path, |w| writeln!(w, "{text}"))
                .map_err(|e| format!("--fit-out {}: {e}", path.display()))?;
        }
        return Ok(());
    }
    let methods: &[Method] = if args.online {
        &[Method::PerViewOnline, Method::OcclusionOnline]
    } else {
        &[
            Method::PerView,
            Method::TriangulateFinal,
            Method::TriangulateWindow(args.window),
            Method::Occlusion,
        ]
    };
    let script = args
        .opencv_script
        .clone()
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/opencv_lk.py"));
    let opencv = if args.no_opencv || args.online {
        let why = if args.online {
            "--online"
        } else {
            "--no-opencv"
        };
        eprintln!("OpenCV row: left out ({why})");
        None
    } else {
        match opencv_available(&script) {
            Ok(()) => Some(OpenCv::new(script, args.opencv_err)?),
            Err(why) => {
                eprintln!("OpenCV row: skipped ({why})");
                None
            }
        }
    };
    let label = "OpenCV LK (21x21, 3 levels)";
    let mut cv_fn = opencv
        .as_ref()
        .map(|cv| move |s: &LabelledScene<'_>| cv.track(s).map(Some));
    let external = cv_fn.as_mut().map(|f| (label, f as &mut External<'_>));
    let occlusion = match &args.occlusion_model {
        Some(path) => super::track::read_occlusion_model(path)?,
        None => OcclusionModel::fitted(),
    };
    let rows: Result<(Vec<QualityRow>, f64), String> = match &args.dir {
        Some(dir) => {
            let files = scene_files(dir).map_err(|e| e.to_string())?;
            benchmark_files(&files, methods, &klt, &refine, &occlusion, external, |p| {
                eprintln!("quality: {}", p.display())
            })
            .map_err(|e| e.to_string())
        }
        None => benchmark(set, scenes, methods, &klt, &refine, &occlusion, external)
            .map_err(|e| e.to_string()),
    };
    let (rows, always) = rows?;
    print!("{}", markdown_table(&rows));
    println!(
        "\nalways visible would score OA {:.1} (the share of visible evaluated entries)",
        100.0 * always
    );
    if set == SceneSet::Eval && args.dir.is_none() {
        let lift = lift_accuracy(&EVAL_SEEDS[..scenes]).map_err(|e| e.to_string())?;
        println!(
            "\nlift (epipolar search, view 0 to the others): {} of {} visible targets lifted; {:.1}% within 2 px, {:.1}% within 8 px",
            lift.lifted,
            lift.targets,
            100.0 * lift.within2,
            100.0 * lift.within8
        );
    }
    Ok(())
}

/// Fits the occlusion model on the scene npz files of `dir`.
fn fit_from_dir(
    dir: &Path,
    klt: &KltParams,
    refine: &RefineParams,
) -> Result<OcclusionModel, String> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "npz"))
        .collect();
    files.sort();
    let mut data = Vec::new();
    for f in &files {
        let scene = Scene::from_npz(f).map_err(|e| format!("{}: {e}", f.display()))?;
        let gt = load_ground_truth(f).map_err(|e| format!("{}: {e}", f.display()))?;
        eprintln!("fit: {}", f.display());
        data.push(fit_data(&scene, &gt.visible, klt, refine).map_err(|e| e.to_string())?);
    }
    fit_model(&data, FIT_L2, &FIT_STAYS).map_err(|e| e.to_string())
}

/// Whether `python3` imports cv2 and numpy and the script exists.
fn opencv_available(script: &Path) -> Result<(), String> {
    if !script.is_file() {
        return Err(format!("{} not found", script.display()));
    }
    let ok = Command::new("python3")
        .args(["-c", "import cv2, numpy"])
        .output()
        .map_err(|e| format!("python3: {e}"))?;
    if ok.status.success() {
        Ok(())
    } else {
        Err("python3 cannot import cv2 (pip install opencv-python-headless)".into())
    }
}

/// Runs the OpenCV script on scenes written to a temporary folder.
struct OpenCv {
    script: PathBuf,
    err: Option<f32>,
    dir: PathBuf,
}

impl OpenCv {
    fn new(script: PathBuf, err: Option<f32>) -> Result<Self, String> {
        let dir = std::env::temp_dir().join(format!("mvtap_quality_{}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        Ok(Self { script, err, dir })
    }

    fn track(&self, s: &LabelledScene<'_>) -> mvtap::Result<Tracks> {
        let scene = self.dir.join(format!("scene_{}.npz", s.name));
        let pred = self.dir.join(format!("pred_{}.npz", s.name));
        s.scene.write_npz(&scene)?;
        let mut cmd = Command::new("python3");
        cmd.arg(&self.script).arg(&scene).arg(&pred);
        if let Some(e) = self.err {
            cmd.arg("--err-threshold").arg(e.to_string());
        }
        let out = cmd
            .output()
            .map_err(|e| mvtap::Error::Input(format!("python3: {e}")))?;
        if !out.status.success() {
            return Err(mvtap::Error::Input(format!(
                "{} failed: {}",
                self.script.display(),
                String::from_utf8_lossy(&out.stderr)
            )));
        }
        let tracks = load_prediction(&pred).map_err(|e| mvtap::Error::Input(e.to_string()));
        let _ = std::fs::remove_file(&scene);
        let _ = std::fs::remove_file(&pred);
        tracks
    }
}

impl Drop for OpenCv {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir(&self.dir);
    }
}
