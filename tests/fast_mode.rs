//! The fast mode (bf16 operands, f32 accumulation) against the exact mode on
//! every golden fixture: median track difference <= 0.25 px, 95th percentile
//! <= 1 px, the same visible decision (visibility x confidence > 0.6) on at
//! least 99% of entries. On a CPU without a bf16 unit the fast mode is the
//! exact one, and the test checks that instead.

mod common;

use common::*;
use mvtap::eval::Agreement;
use mvtap::{fast_unit, Precision, Resolution, Scene, TrackOptions, Tracker};

fn compare(name: &str) -> Agreement {
    let case = load_case(name);
    let scene = Scene::from_npz(&fixture_dir(name).join("input.npz")).unwrap();
    let tracker = Tracker::with_config(&case.weights, &case.config).unwrap();
    let run = |precision| {
        let options = TrackOptions {
            iters: case.iters,
            resolution: Resolution::Native,
            precision,
        };
        tracker.track(&scene, &options).unwrap()
    };
    let (exact, fast) = (run(Precision::Exact), run(Precision::Fast));
    let agreement = Agreement::between(&exact, &fast).unwrap();
    eprintln!(
        "{name}: fast ({}) vs exact: {agreement}",
        fast_unit().unwrap_or("no bf16 unit, exact")
    );
    if fast_unit().is_some() {
        // The fast mode really ran: bf16 rounding moves the tracks.
        assert!(agreement.max_px > 0.0, "{name}: fast identical to exact");
    } else {
        assert_eq!(exact.tracks, fast.tracks, "{name}: fallback is not exact");
    }
    assert!(agreement.median_px <= 0.25, "{name}: {agreement}");
    assert!(agreement.p95_px <= 1.0, "{name}: {agreement}");
    assert!(agreement.same_visible >= 0.99, "{name}: {agreement}");
    agreement
}

#[test]
fn fast_mode_agrees_with_exact_on_mvtap_full() {
    compare("mvtap_full");
}

#[test]
fn fast_mode_agrees_with_exact_on_cotracker3_full() {
    compare("cotracker3_full");
}

#[test]
fn fast_mode_agrees_with_exact_on_the_tiny_cases() {
    for name in ["mvtap_tiny", "mvtap_tiny_noview", "mvtap_tiny_zeros"] {
        compare(name);
    }
}
