//! The native side of the browser speed comparison (`web/tests/speed.mjs`
//! runs the same case in Chromium): a synthetic scene from the library's
//! generator tracked by the weights given (learned model, native
//! resolution, 4 iterations) and by the weight-free tracker. Prints one
//! JSON line with the fastest of `--repeat` timed runs after a warm-up.
//!
//! ```sh
//! RAYON_NUM_THREADS=1 cargo run --release -p mvtap-web --example speed -- \
//!     WEIGHTS [--views 2 --frames 16 --height 192 --width 256 --points 64 --repeat 3] [--stages]
//! ```

use std::time::Instant;

use mvtap::synth::{generate, SynthParams};
use mvtap::tracker::{NoObserver, WeightFree};
use mvtap::{Observer, PointTracker, Resolution, TrackOptions, Tracker};

/// Seconds per stage of one run (printed to stderr with `--stages`).
#[derive(Default)]
struct Stages(Vec<(&'static str, f64)>);

impl Observer for Stages {
    fn timing(&mut self, stage: &'static str, seconds: f64) {
        match self.0.iter_mut().find(|(s, _)| *s == stage) {
            Some((_, t)) => *t += seconds,
            None => self.0.push((stage, seconds)),
        }
    }
}

fn main() {
    if let Err(e) = run() {
        eprintln!("speed: {e}");
        std::process::exit(1);
    }
}

/// Fastest of `repeat` runs of `f` (after one untimed run), in seconds.
fn fastest(repeat: usize, mut f: impl FnMut() -> Result<(), String>) -> Result<f64, String> {
    f()?;
    let mut best = f64::INFINITY;
    for _ in 0..repeat.max(1) {
        let start = Instant::now();
        f()?;
        best = best.min(start.elapsed().as_secs_f64());
    }
    Ok(best)
}

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let weights = args.next().ok_or("usage: speed WEIGHTS [--views N ...]")?;
    let (mut views, mut frames, mut height, mut width, mut points, mut repeat) =
        (2usize, 16usize, 192usize, 256usize, 64usize, 3usize);
    let mut stages = false;
    while let Some(flag) = args.next() {
        if flag == "--stages" {
            stages = true;
            continue;
        }
        let value: usize = args
            .next()
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| format!("{flag} needs a number"))?;
        match flag.as_str() {
            "--views" => views = value,
            "--frames" => frames = value,
            "--height" => height = value,
            "--width" => width = value,
            "--points" => points = value,
            "--repeat" => repeat = value,
            _ => return Err(format!("unknown flag {flag}")),
        }
    }
    // The browser side generates the same scene (seed 1, supersample 2):
    // the generator is deterministic on any machine.
    let synth = generate(&SynthParams {
        seed: 1,
        views,
        frames,
        height,
        width,
        points,
        supersample: 2,
        ..SynthParams::default()
    })
    .map_err(|e| e.to_string())?;
    let scene = synth.scene();
    let bytes = std::fs::read(&weights).map_err(|e| format!("{weights}: {e}"))?;
    let model = Tracker::from_bytes(&bytes).map_err(|e| e.to_string())?;
    let options = TrackOptions {
        iters: 4,
        resolution: Resolution::Native,
        ..TrackOptions::default()
    };
    let mut checksum = 0f64;
    let model_s = fastest(repeat, || {
        let out = PointTracker::track(&model, &scene, &options, &mut NoObserver)
            .map_err(|e| e.to_string())?;
        checksum = out.tracks.iter().map(|&x| x as f64).sum();
        Ok(())
    })?;
    if stages {
        let mut t = Stages::default();
        PointTracker::track(&model, &scene, &options, &mut t).map_err(|e| e.to_string())?;
        for (stage, seconds) in t.0 {
            eprintln!("  {stage:<12} {seconds:8.3} s");
        }
    }
    let klt = WeightFree::default();
    let klt_s = fastest(repeat, || {
        klt.track(&scene, &options, &mut NoObserver)
            .map(|_| ())
            .map_err(|e| e.to_string())
    })?;
    let video: u64 = synth.video.iter().map(|&b| b as u64).sum();
    println!(
        "{{\"views\": {views}, \"frames\": {frames}, \"height\": {height}, \"width\": {width}, \"points\": {points}, \"threads\": \"{}\", \"model_s\": {model_s:.4}, \"klt_s\": {klt_s:.4}, \"video_sum\": {video}, \"tracks_sum\": {checksum:.3}}}",
        std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "all".into())
    );
    Ok(())
}
