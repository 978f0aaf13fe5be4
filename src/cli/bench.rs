//! `mvtap bench`: per-stage wall time of the released MV-TAP configuration
//! with formula weights on a fixed synthetic workload.

use std::collections::BTreeMap;
use std::time::Instant;

use clap::Args;
use mvtap::config::ModelConfig;
use mvtap::model::Observer;
use mvtap::weights::formula::formula_store;
use mvtap::{Resolution, Scene, TrackOptions, Tracker};

#[derive(Args)]
pub struct BenchArgs {
    #[arg(long, default_value_t = 2)]
    pub views: usize,
    #[arg(long, default_value_t = 16)]
    pub frames: usize,
    /// Frame size HxW (run natively).
    #[arg(long, default_value = "192x256")]
    pub size: String,
    #[arg(long, default_value_t = 64)]
    pub points: usize,
    #[arg(long, default_value_t = 4)]
    pub iters: usize,
    /// Timed repetitions (after one warm-up run).
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
}

#[derive(Default)]
struct Timings(BTreeMap<&'static str, f64>);

impl Observer for Timings {
    fn timing(&mut self, stage: &'static str, seconds: f64) {
        *self.0.entry(stage).or_default() += seconds;
    }
}

pub fn run(args: BenchArgs) -> Result<(), String> {
    let (h, w) = args
        .size
        .split_once('x')
        .and_then(|(h, w)| Some((h.parse::<usize>().ok()?, w.parse::<usize>().ok()?)))
        .ok_or_else(|| format!("--size `{}` is not HxW", args.size))?;
    let cfg = ModelConfig::mvtap_released();
    let store = formula_store(&cfg).map_err(|e| e.to_string())?;
    let tracker = Tracker::new(&store).map_err(|e| e.to_string())?;
    let scene = synthetic_scene(args.views, args.frames, h, w, args.points);
    let opts = TrackOptions {
        iters: args.iters,
        resolution: Resolution::Native,
    };
    tracker.track(&scene, &opts).map_err(|e| e.to_string())?;
    let mut t = Timings::default();
    let start = Instant::now();
    for _ in 0..args.repeat.max(1) {
        tracker
            .track_with_observer(&scene, &opts, &mut t)
            .map_err(|e| e.to_string())?;
    }
    let reps = args.repeat.max(1) as f64;
    let total = start.elapsed().as_secs_f64() / reps;
    let threads = rayon::current_num_threads();
    println!(
        "mvtap bench: MV-TAP released config, formula weights, V={} T={} {}x{} N={} iters={} ({threads} threads)",
        args.views, args.frames, h, w, args.points, args.iters
    );
    for stage in ["encoder", "correlation", "camera", "refiner"] {
        let s = t.0.get(stage).copied().unwrap_or(0.0) / reps;
        println!("  {stage:<12} {:>9.3} s  {:>5.1}%", s, 100.0 * s / total);
    }
    println!("  {:<12} {:>9.3} s", "total", total);
    let enc = t.0.get("encoder").copied().unwrap_or(0.0) / reps;
    // Every real frame is encoded once per run.
    let per_frame = tracker.encoder_flops(h, w);
    let flops = per_frame * (args.views * args.frames) as f64;
    println!(
        "  encoder      {:>9.1} GFLOP/s ({:.2} GFLOP per frame)",
        flops / enc / 1e9,
        per_frame / 1e9
    );
    Ok(())
}

/// A deterministic textured scene with two cameras on a circle.
fn synthetic_scene(v: usize, t: usize, h: usize, w: usize, n: usize) -> Scene {
    let mut video = vec![0u8; v * t * h * w * 3];
    for (i, px) in video.chunks_exact_mut(3).enumerate() {
        let x = (i % w) as f32;
        let y = ((i / w) % h) as f32;
        let f = ((i / (w * h)) % t) as f32;
        let a = (x * 0.21 + f * 0.7).sin() * (y * 0.13 - f * 0.3).cos();
        px[0] = (127.0 + 120.0 * a) as u8;
        px[1] = (127.0 + 120.0 * (x * 0.05 + y * 0.07).sin()) as u8;
        px[2] = (127.0 + 120.0 * (a * 3.0).sin()) as u8;
    }
    let mut queries = Vec::with_capacity(v * n * 3);
    for view in 0..v {
        for p in 0..n {
            let k = (p * 7919 + view * 104729) as f32;
            queries.extend([
                (p % t) as f32,
                (k * 0.618).fract() * (w - 1) as f32,
                (k * 0.414).fract() * (h - 1) as f32,
            ]);
        }
    }
    let mut intr = Vec::new();
    let mut extr = Vec::new();
    for view in 0..v {
        let ang = view as f64 * 0.4;
        let (s, c) = ang.sin_cos();
        for _ in 0..t {
            intr.extend([
                w as f32,
                0.0,
                w as f32 / 2.0,
                0.0,
                w as f32,
                h as f32 / 2.0,
                0.0,
                0.0,
                1.0,
            ]);
            // Rotation about y, camera 10 units from the origin looking at it.
            extr.extend([
                c as f32, 0.0, -s as f32, 0.0, 0.0, 1.0, 0.0, 0.0, s as f32, 0.0, c as f32, 10.0,
                0.0, 0.0, 0.0, 1.0,
            ]);
        }
    }
    Scene {
        video,
        queries,
        intrinsics: Some(intr),
        extrinsics: Some(extr),
        views: v,
        frames: t,
        height: h,
        width: w,
        points: n,
    }
}
