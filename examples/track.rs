//! Tracks a scene through the public API and prints a summary.
//!
//! ```sh
//! cargo run --release --example track -- WEIGHTS.safetensors SCENE.npz
//! cargo run --release --example track -- --no-weights SCENE.npz
//! ```
//!
//! With weights the learned model runs at the scene's native resolution;
//! with `--no-weights`, Lucas-Kanade (triangulated when the scene has cameras).

use mvtap::tracker::{NoObserver, WeightFree};
use mvtap::{PointTracker, Resolution, Scene, TrackOptions, Tracker};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [weights, scene_path] = args.as_slice() else {
        return Err("usage: track (WEIGHTS | --no-weights) SCENE.npz".into());
    };
    let scene = Scene::from_npz(scene_path.as_ref())?;
    let tracker: Box<dyn PointTracker> = if weights == "--no-weights" {
        Box::new(WeightFree::default())
    } else {
        Box::new(Tracker::from_file(weights.as_ref())?)
    };
    let options = TrackOptions {
        iters: 4,
        resolution: Resolution::Native,
        ..TrackOptions::default()
    };
    let tracks = tracker.track(&scene, &options, &mut NoObserver)?;
    println!(
        "{}: {} views, {} frames, {}x{}, {} points",
        tracker.name(),
        scene.views,
        scene.frames,
        scene.height,
        scene.width,
        scene.points
    );
    let (t, n) = (tracks.frames, tracks.points);
    for v in 0..tracks.views {
        let range = v * t * n..(v + 1) * t * n;
        let visible = range
            .clone()
            .filter(|&i| tracks.visibility[i] * tracks.confidence[i] > 0.6)
            .count();
        let last = ((v * t + t - 1) * n) * 2;
        println!(
            "view {v}: {visible} of {} (frame, point) entries visible and confident; point 0 ends at ({:.2}, {:.2}) px",
            range.len(),
            tracks.tracks[last],
            tracks.tracks[last + 1]
        );
    }
    Ok(())
}
