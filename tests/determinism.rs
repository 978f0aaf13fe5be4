//! The exact mode is bit-identical for any thread count: every kernel splits
//! work in fixed blocks whose arithmetic does not depend on who runs them.

mod common;

use common::*;
use mvtap::{Resolution, Scene, TrackOptions, Tracker};

fn track_with_threads(name: &str, threads: usize) -> mvtap::Tracks {
    let case = load_case(name);
    let scene = Scene::from_npz(&fixture_dir(name).join("input.npz")).unwrap();
    let tracker = Tracker::with_config(&case.weights, &case.config).unwrap();
    let options = TrackOptions {
        iters: case.iters,
        resolution: Resolution::Native,
        ..Default::default()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| tracker.track(&scene, &options).unwrap())
}

fn assert_bit_identical(name: &str) {
    let one = track_with_threads(name, 1);
    for threads in [2, 3] {
        let many = track_with_threads(name, threads);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&one.tracks),
            bits(&many.tracks),
            "{name}: tracks, {threads} threads"
        );
        assert_eq!(
            bits(&one.visibility),
            bits(&many.visibility),
            "{name}: visibility, {threads} threads"
        );
        assert_eq!(
            bits(&one.confidence),
            bits(&many.confidence),
            "{name}: confidence, {threads} threads"
        );
    }
}

#[test]
fn mvtap_is_bit_identical_for_any_thread_count() {
    assert_bit_identical("mvtap_full");
}

#[test]
fn cotracker3_is_bit_identical_for_any_thread_count() {
    assert_bit_identical("cotracker3_full");
}
