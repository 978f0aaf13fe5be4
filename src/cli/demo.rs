//! `mvtap demo`: generate a scene, track it with no weights, score it and
//! draw the tracks. Needs no download.

use std::path::PathBuf;

use mvtap::eval::metrics::VISIBLE_THRESHOLD;
use mvtap::eval::quality::{eval_params, score};
use mvtap::synth::generate;
use mvtap::tracker::{Klt, KltOccluded, NoObserver, PointTracker, TrackOptions, Triangulated};
use mvtap::Tracks;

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
    draw_overlays(
        &scene.video,
        &occ,
        params.height,
        params.width,
        &args.output,
    )?;
    eprintln!(
        "wrote {}/view_*/frame_*.png (filled: visible, hollow: occluded), scene.npz, pred.npz",
        args.output.display()
    );
    Ok(())
}

/// A distinct colour per point (golden-angle hues).
fn colour(p: usize) -> [u8; 3] {
    let h = (p as f64 * 137.508) % 360.0 / 60.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as usize {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    [(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8]
}

#[allow(clippy::too_many_arguments)]
fn disc(img: &mut [u8], h: usize, w: usize, x: f32, y: f32, r: f32, hollow: bool, c: [u8; 3]) {
    let ri = r.ceil() as i64 + 1;
    let (cx, cy) = (x.round() as i64, y.round() as i64);
    for yy in cy - ri..=cy + ri {
        for xx in cx - ri..=cx + ri {
            if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                continue;
            }
            let d = ((xx as f32 - x).powi(2) + (yy as f32 - y).powi(2)).sqrt();
            let on = if hollow { (d - r).abs() <= 0.7 } else { d <= r };
            if on {
                let o = (yy as usize * w + xx as usize) * 3;
                img[o..o + 3].copy_from_slice(&c);
            }
        }
    }
}

/// One PNG per view and frame: the frame, each point's trail over the last
/// 8 frames, and a marker (filled when visible, hollow when occluded).
fn draw_overlays(
    video: &[u8],
    tr: &Tracks,
    h: usize,
    w: usize,
    dir: &std::path::Path,
) -> Result<(), String> {
    let (v, t, n) = (tr.views, tr.frames, tr.points);
    for view in 0..v {
        let vd = dir.join(format!("view_{view}"));
        std::fs::create_dir_all(&vd).map_err(|e| format!("creating {}: {e}", vd.display()))?;
        for f in 0..t {
            let o = (view * t + f) * h * w * 3;
            let mut img = video[o..o + h * w * 3].to_vec();
            for p in 0..n {
                let c = colour(p);
                for g in f.saturating_sub(8)..f {
                    let i = (view * t + g) * n + p;
                    disc(
                        &mut img,
                        h,
                        w,
                        tr.tracks[2 * i],
                        tr.tracks[2 * i + 1],
                        0.8,
                        false,
                        c,
                    );
                }
                let i = (view * t + f) * n + p;
                let visible = tr.visibility[i] * tr.confidence[i] > VISIBLE_THRESHOLD;
                disc(
                    &mut img,
                    h,
                    w,
                    tr.tracks[2 * i],
                    tr.tracks[2 * i + 1],
                    3.0,
                    !visible,
                    c,
                );
            }
            let path = vd.join(format!("frame_{f:03}.png"));
            image::RgbImage::from_raw(w as u32, h as u32, img)
                .ok_or("overlay buffer size")?
                .save(&path)
                .map_err(|e| format!("writing {}: {e}", path.display()))?;
        }
    }
    Ok(())
}
