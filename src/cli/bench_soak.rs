//! `mvtap bench --soak N`: N clips through one loaded tracker (the
//! workload's scene, a different synthetic clip each time), printing the
//! peak resident memory after clip 10 and after clip N: a tracker that
//! keeps nothing per clip shows the same figure (within 2%).

use mvtap::{PointTracker, TrackOptions};

/// Tracks `clips` clips made by `clip(k)` (k = 1..=clips) with `tracker`.
pub fn run(
    tracker: &dyn PointTracker,
    clips: usize,
    options: &TrackOptions,
    clip: impl Fn(u64) -> Result<mvtap::synth::SynthScene, String>,
    peak_rss: fn() -> Option<u64>,
) -> Result<(), String> {
    if clips < 10 {
        return Err(format!("--soak {clips}: give at least 10 clips"));
    }
    let mib = |b: Option<u64>| {
        b.map_or("unknown".to_string(), |b| {
            format!("{:.1} MiB", b as f64 / (1 << 20) as f64)
        })
    };
    let mut after10 = None;
    for k in 1..=clips {
        let synth = clip(k as u64)?;
        tracker
            .track(&synth.scene(), options, &mut mvtap::tracker::NoObserver)
            .map_err(|e| format!("soak clip {k}: {e}"))?;
        if k == 10 {
            after10 = peak_rss();
            println!("soak: peak RSS after clip 10: {}", mib(after10));
        }
    }
    let after = peak_rss();
    println!("soak: peak RSS after clip {clips}: {}", mib(after));
    if let (Some(a), Some(b)) = (after10, after) {
        let growth = (b as f64 - a as f64) / a as f64 * 100.0;
        println!("soak: growth from clip 10 to clip {clips}: {growth:+.2}%");
    }
    Ok(())
}
