//! One loaded tracker shared by 8 threads, each making 50 tracks (of 8
//! scenes with points of their own, taken in turn, so the threads run
//! different scenes at once): every result is bit-identical to the same run
//! made serially.

use std::path::Path;

use mvtap::synth::{generate, SynthParams};
use mvtap::tracker::NoObserver;
use mvtap::{PointTracker, Resolution, Scene, TrackOptions, Tracker};

fn fixture(f: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/mvtap_tiny")
        .join(f)
}

/// Queries per scene.
const POINTS: usize = 12;

/// The base scene with `POINTS` queries of its own for thread `k`.
fn scene_for<'a>(base: &Scene<'a>, k: usize) -> Scene<'a> {
    let (v, n) = (base.views, POINTS);
    let mut s = base.clone();
    s.points = n;
    s.queries = (0..v * n)
        .flat_map(|i| {
            let p = i % n;
            let t = ((p + k) % base.frames) as f32;
            let x = ((p * 7 + k * 3) % base.width) as f32;
            let y = ((p * 5 + k * 11) % base.height) as f32;
            [t, x, y]
        })
        .collect();
    s
}

#[test]
fn eight_threads_on_one_tracker_match_the_serial_runs_bit_for_bit() {
    let tracker = Tracker::from_file(&fixture("weights.safetensors")).unwrap();
    // One window of small frames: 400 tracks stay quick.
    let synth = generate(&SynthParams {
        seed: 4711,
        views: 2,
        frames: 8,
        height: 48,
        width: 64,
        points: 4,
        supersample: 1,
        ..SynthParams::default()
    })
    .unwrap();
    let base = synth.scene();
    let options = TrackOptions {
        resolution: Resolution::Native,
        ..TrackOptions::default()
    };
    let scenes: Vec<Scene<'_>> = (0..8).map(|k| scene_for(&base, k)).collect();
    let serial: Vec<_> = scenes
        .iter()
        .map(|s| PointTracker::track(&tracker, s, &options, &mut NoObserver).unwrap())
        .collect();
    const TRACKS_PER_THREAD: usize = 50;
    let parallel: Vec<Vec<_>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..scenes.len())
            .map(|k| {
                let (tracker, options, scenes) = (&tracker, &options, &scenes);
                scope.spawn(move || {
                    (0..TRACKS_PER_THREAD)
                        .map(|j| {
                            let s = &scenes[(k + j) % scenes.len()];
                            PointTracker::track(tracker, s, options, &mut NoObserver).unwrap()
                        })
                        .collect()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    for (k, runs) in parallel.iter().enumerate() {
        for (j, b) in runs.iter().enumerate() {
            let a = &serial[(k + j) % scenes.len()];
            assert_eq!(a.points, POINTS);
            assert!(
                bits(&a.tracks) == bits(&b.tracks)
                    && bits(&a.visibility) == bits(&b.visibility)
                    && bits(&a.confidence) == bits(&b.confidence),
                "thread {k}, track {j}: differs from the serial run"
            );
        }
    }
}
