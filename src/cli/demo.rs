//! `mvtap demo`: generate a scene, track it with no weights, score it and
//! draw the tracks. Needs no download.

use std::path::PathBuf;

use mvtap::eval::metrics::VISIBLE_THRESHOLD;
use mvtap::eval::quality::{eval_params, score};
use mvtap::synth::generate;
use mvtap::tracker::{Klt, KltOccluded, NoObserver, PointTracker, TrackOptions, Triangulated};

/// Arguments of `mvtap demo`.
#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    /// Scene seed (the evaluation set's first seed by default).
    #[arg(long, default_value_t = 101)]
    pub seed: u64,
    /// Points to track.
    #[arg(long, default_value_t = 64)]
    pub points: usize,
    /// Folder for the overlays: view_V/frame_TTT.png (and scene.npz, pred.npz).
    #[arg(long, default_value = "mvtap_demo")]
    pub output: PathBuf,
}

pub fn run(args: DemoArgs) -> Result<(), String> {
    let params = mvtap::synth::SynthParams {
        points: args.points,
        ..eval_params(args.seed)
    };
    eprintln!(
        "generating scene {} ({} views, {} frames, {}x{}, {} points)",
        args.seed, params.views, params.frames, params.height, params.width, params.points
    );
    let s = generate(&params).map_err(|e| e.to_string())?;
    let scene = s.scene();
    let options = TrackOptions::default();
    let lk = Klt::default()
        .track(&scene, &options, &mut NoObserver)
        .map_err(|e| e.to_string())?;
    let tri = Triangulated::<Klt>::default()
        .track(&scene, &options, &mut NoObserver)
        .map_err(|e| e.to_string())?;
    let occ = KltOccluded::default()
        .track(&scene, &options, &mut NoObserver)
        .map_err(|e| e.to_string())?;
    println!("| method | AJ | delta_avg | OA | delta_occ |\n| --- | --- | --- | --- | --- |");
    for (name, tr) in [
        ("LK (per view)", &lk),
        ("LK + triangulation", &tri),
        ("LK + triangulation + occlusion model", &occ),
    ] {
        let m = score(&s, tr).map_err(|e| e.to_string())?;
        println!(
            "| {name} | {:.1} | {:.1} | {:.1} | {:.1} |",
            100.0 * m.average_jaccard,
            100.0 * m.average_pts_within_thresh,
            100.0 * m.occlusion_accuracy,
            100.0 * m.occluded_pts_within_thresh
        );
    }
    std::fs::create_dir_all(&args.output)
        .map_err(|e| format!("creating {}: {e}", args.output.display()))?;
    scene
        .write_npz(&args.output.join("scene.npz"))
        .map_err(|e| format!("writing scene.npz: {e}"))?;
    occ.write_npz(&args.output.join("pred.npz"))
        .map_err(|e| format!("writing pred.npz: {e}"))?;
    super::overlay::write_pngs(&scene, &occ, VISIBLE_THRESHOLD, |v, f| {
        args.output
            .join(format!("view_{v}"))
            .join(format!("frame_{f:03}.png"))
    })?;
    eprintln!(
        "wrote {}/view_*/frame_*.png (filled: visible, hollow: occluded), scene.npz, pred.npz",
        args.output.display()
    );
    Ok(())
}
