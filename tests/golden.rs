//! The golden fixtures, stage by stage and end to end, through the public
//! `Tracker` at native resolution (the fixtures' inputs are used as given).

mod common;

use common::*;
use mvtap::{Resolution, Scene, TrackOptions, Tracker};

/// Keys of `expected.npz` checked outside the per-stage loop: the encoder
/// output (all frames or the first) and the end-to-end outputs. Any key
/// neither here nor matched by a stage pattern fails the test.
const CHECKED_ELSEWHERE: &[&str] = &[
    "fnet_out",
    "fnet_out_first",
    "tracks",
    "visibility",
    "confidence",
];

fn run_case(name: &str) {
    let mut case = load_case(name);
    let scene = Scene::from_npz(&fixture_dir(name).join("input.npz")).unwrap();
    let (v, t) = (scene.views, scene.frames);
    let tracker = Tracker::with_config(&case.weights, &case.config).unwrap();
    let options = TrackOptions {
        iters: case.iters,
        resolution: Resolution::Native,
        ..Default::default()
    };
    let mut obs = Collector::default();
    let out = tracker
        .track_with_observer(&scene, &options, &mut obs)
        .unwrap();
    let exp = &mut case.expected;

    // Encoder (its worst relative difference is printed: the exact mode's
    // convolutions are Winograd F(2x2, 3x3) where the shape allows).
    let mut encoder_rel = 0f32;
    if exp.contains("fnet_out") {
        let e = exp.read_f32("fnet_out").unwrap();
        let (tp, plane) = (e.shape[1], e.shape[2] * e.shape[3] * e.shape[4]);
        for vi in 0..v {
            for f in 0..tp {
                let got = &obs.encoder[&(vi, f.min(t - 1))];
                let want = &e.data[(vi * tp + f) * plane..(vi * tp + f + 1) * plane];
                encoder_rel = encoder_rel.max(assert_close_rel_max(
                    &format!("{name} fnet_out v{vi} f{f}"),
                    &got.data,
                    want,
                    STAGE_REL,
                ));
            }
        }
    } else {
        let e = exp.read_f32("fnet_out_first").unwrap();
        encoder_rel = assert_close_rel_max(
            &format!("{name} fnet_out_first"),
            &obs.encoder[&(0, 0)].data,
            &e.data,
            STAGE_REL,
        );
    }
    eprintln!(
        "{name}: encoder max |diff| {encoder_rel:.2e} x max|want| (tolerance {STAGE_REL:.0e})"
    );
    // Stages recorded per iteration or per window.
    for key in exp.names() {
        let e = exp.read_f32(&key).unwrap();
        if key.starts_with("plucker") || key.starts_with("refiner_") || key.ends_with("coords_in") {
            let got = obs
                .stages
                .get(&key)
                .unwrap_or_else(|| panic!("{name}: no stage {key}"));
            assert_eq!(got.shape, e.shape, "{name} {key} shape");
            assert_close_rel_max(&format!("{name} {key}"), &got.data, &e.data, STAGE_REL);
        } else if key.starts_with("window") {
            // (iters, ...) stacked per iteration.
            let per = e.data.len() / case.iters;
            for it in 0..case.iters {
                let k = format!("{key}_i{it}");
                let got = obs
                    .stages
                    .get(&k)
                    .unwrap_or_else(|| panic!("{name}: no stage {k}"));
                assert_close_rel_max(
                    &format!("{name} {k}"),
                    &got.data,
                    &e.data[it * per..(it + 1) * per],
                    STAGE_REL,
                );
            }
        } else if !CHECKED_ELSEWHERE.contains(&key.as_str()) {
            panic!("{name}: expected.npz holds {key}, which this test does not check");
        }
    }
    // End to end.
    let (vis, conf) = (&out.visibility, &out.confidence);
    let tracks = exp.read_f32("tracks").unwrap();
    let want_vis = exp.read_f32("visibility").unwrap();
    let want_conf = exp.read_f32("confidence").unwrap();
    eprintln!(
        "{name}: max |diff| tracks {:.3e} px, visibility {:.3e}, confidence {:.3e}",
        max_abs_diff("tracks", &out.tracks, &tracks.data),
        max_abs_diff("visibility", vis, &want_vis.data),
        max_abs_diff("confidence", conf, &want_conf.data),
    );
    assert_close_abs(
        &format!("{name} tracks"),
        &out.tracks,
        &tracks.data,
        TRACK_TOL,
    );
    assert_close_abs(&format!("{name} visibility"), vis, &want_vis.data, PROB_TOL);
    assert_close_abs(
        &format!("{name} confidence"),
        conf,
        &want_conf.data,
        PROB_TOL,
    );
}

#[test]
fn mvtap_tiny() {
    run_case("mvtap_tiny");
}

#[test]
fn mvtap_tiny_noview() {
    run_case("mvtap_tiny_noview");
}

#[test]
fn mvtap_tiny_zeros() {
    run_case("mvtap_tiny_zeros");
}

#[test]
fn mvtap_full() {
    run_case("mvtap_full");
}

#[test]
fn cotracker3_full() {
    run_case("cotracker3_full");
}

#[test]
fn formula_parameter_names_match_the_stored_checkpoint() {
    let case = load_case("mvtap_tiny");
    let formula = mvtap::weights::formula::formula_store(&case.config).unwrap();
    let a: Vec<&str> = formula.names().collect();
    let b: Vec<&str> = case.weights.names().collect();
    assert_eq!(a, b);
    for name in a {
        assert_eq!(
            formula.get(name).unwrap().shape(),
            case.weights.get(name).unwrap().shape(),
            "{name}"
        );
    }
}
