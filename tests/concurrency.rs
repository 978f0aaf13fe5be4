//! One loaded tracker shared by 8 threads, each tracking 50 points of its
//! own: every result is bit-identical to the same run made serially.

use std::path::Path;

use mvtap::tracker::NoObserver;
use mvtap::{PointTracker, Resolution, Scene, TrackOptions, Tracker};

fn fixture(f: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/mvtap_tiny")
        .join(f)
}

/// The fixture scene with 50 queries of its own for thread `k`.
fn scene_for(base: &Scene<'static>, k: usize) -> Scene<'static> {
    let (v, n) = (base.views, 50);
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
    let base = Scene::from_npz(&fixture("input.npz")).unwrap();
    let options = TrackOptions {
        resolution: Resolution::Native,
        ..TrackOptions::default()
    };
    let scenes: Vec<Scene<'static>> = (0..8).map(|k| scene_for(&base, k)).collect();
    let serial: Vec<_> = scenes
        .iter()
        .map(|s| PointTracker::track(&tracker, s, &options, &mut NoObserver).unwrap())
        .collect();
    let parallel: Vec<_> = std::thread::scope(|scope| {
        let handles: Vec<_> = scenes
            .iter()
            .map(|s| {
                let (tracker, options) = (&tracker, &options);
                scope.spawn(move || {
                    PointTracker::track(tracker, s, options, &mut NoObserver).unwrap()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (k, (a, b)) in serial.iter().zip(&parallel).enumerate() {
        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(a.points, 50);
        assert_eq!(bits(&a.tracks), bits(&b.tracks), "thread {k}: tracks");
        assert_eq!(
            bits(&a.visibility),
            bits(&b.visibility),
            "thread {k}: visibility"
        );
        assert_eq!(
            bits(&a.confidence),
            bits(&b.confidence),
            "thread {k}: confidence"
        );
    }
}
