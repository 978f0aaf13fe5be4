//! The metrics against the reference's answers (fixtures metrics_a, metrics_b).

use std::path::PathBuf;

use mvtap::eval::metrics::{evaluate, evaluate_scene, EvalInput, MetricOptions, Metrics};
use mvtap::eval::scene::{load_ground_truth, load_prediction, GroundTruth};
use mvtap::Tracks;

fn fixture(
    case: &str,
) -> (
    GroundTruth,
    Tracks,
    serde_json::Map<String, serde_json::Value>,
) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(case);
    let gt = load_ground_truth(&dir.join("scene.npz")).unwrap();
    let pred = load_prediction(&dir.join("pred.npz")).unwrap();
    let text = std::fs::read_to_string(dir.join("expected.json")).unwrap();
    let expected: serde_json::Value = serde_json::from_str(&text).unwrap();
    (gt, pred, expected.as_object().unwrap().clone())
}

fn check(case: &str) {
    let (gt, pred, expected) = fixture(case);
    let input = gt.input(&pred).unwrap();
    let m = evaluate(&input, &MetricOptions::default()).unwrap();
    let got: std::collections::HashMap<String, f64> = m.entries().into_iter().collect();
    assert!(
        expected.len() >= 13,
        "{case}: expected.json has {} keys",
        expected.len()
    );
    for (key, want) in &expected {
        let want = want.as_f64().unwrap();
        let have = got
            .get(key)
            .copied()
            .unwrap_or_else(|| panic!("{case}: no metric {key}"));
        assert!(
            (have - want).abs() <= 1e-9,
            "{case}: {key} = {have}, reference {want}"
        );
    }
}

#[test]
fn metrics_a_matches_reference() {
    check("metrics_a");
}

#[test]
fn metrics_b_matches_reference() {
    check("metrics_b");
}

#[test]
fn subsets_and_delta_occ_on_fixture() {
    let (gt, pred, _) = fixture("metrics_b");
    let input = gt.input(&pred).unwrap();
    let opts = MetricOptions::default();
    let report = evaluate_scene(&input, &opts).unwrap();
    let all = evaluate(&input, &opts).unwrap();
    assert_eq!(report.all, all);
    let pcts: Vec<u32> = report
        .by_occlusion_frequency
        .iter()
        .map(|(p, _)| *p)
        .collect();
    assert_eq!(pcts, vec![25, 50, 75, 100]);
    // The 100% subset is every track.
    assert_eq!(report.by_occlusion_frequency[3].1, all);
    assert!(report.by_occlusion_frequency[0].1 != all);
    // delta_occ is the mean over thresholds, which are non-decreasing.
    let d = all.occluded_pts_within;
    assert!(d.windows(2).all(|w| w[0] <= w[1]), "{d:?}");
    assert!((all.occluded_pts_within_thresh - d.iter().sum::<f64>() / 5.0).abs() < 1e-12);
    assert!(all.occluded_pts_within_thresh > 0.0 && all.occluded_pts_within_thresh < 1.0);
    // It reads the occluded entries only: moving every visible entry's
    // prediction far away leaves it unchanged, moving the occluded ones
    // makes it 0.
    let moved = |occluded: bool| {
        let mut p = pred.clone();
        for (i, &vis) in gt.visible.iter().enumerate() {
            if vis != occluded {
                p.tracks[2 * i] += 1000.0;
            }
        }
        let m = evaluate(&gt.input(&p).unwrap(), &opts).unwrap();
        m.occluded_pts_within_thresh
    };
    assert_eq!(moved(false), all.occluded_pts_within_thresh);
    assert_eq!(moved(true), 0.0);
}

/// One view, 4 frames, 2 points, on a 256x256 grid (no rescale).
fn tiny() -> (Vec<f32>, Vec<f32>, Vec<bool>) {
    let queries = vec![0.0, 10.0, 10.0, 1.0, 20.0, 20.0];
    let mut tracks = Vec::new();
    for _t in 0..4 {
        tracks.extend_from_slice(&[10.0, 10.0, 20.0, 20.0]);
    }
    // Point 1 is occluded in frame 3.
    let visible = vec![true, true, true, true, true, true, true, false];
    (queries, tracks, visible)
}

fn input<'a>(
    q: &'a [f32],
    gt: &'a [f32],
    vis: &'a [bool],
    pred: &'a [f32],
    pvis: &'a [f32],
) -> EvalInput<'a> {
    EvalInput {
        views: 1,
        frames: 4,
        points: 2,
        width: 256.0,
        height: 256.0,
        queries: q,
        gt_tracks: gt,
        gt_visible: vis,
        pred_tracks: pred,
        pred_visibility: pvis,
        pred_confidence: None,
    }
}

#[test]
fn perfect_prediction_scores_one() {
    let (q, gt, vis) = tiny();
    let pvis: Vec<f32> = vis.iter().map(|&v| if v { 1.0 } else { 0.0 }).collect();
    let m = evaluate(&input(&q, &gt, &vis, &gt, &pvis), &MetricOptions::default()).unwrap();
    assert_eq!(m.occlusion_accuracy, 1.0);
    assert_eq!(m.average_jaccard, 1.0);
    assert_eq!(m.average_pts_within_thresh, 1.0);
    // The occluded entry (point 1, frame 3) lies inside the image and is exact.
    assert_eq!(m.occluded_pts_within_thresh, 1.0);
}

#[test]
fn counts_follow_the_protocol() {
    let (q, gt, vis) = tiny();
    // Off by 3 px in x everywhere: within 4, 8, 16 but not 1, 2.
    let pred: Vec<f32> = gt
        .iter()
        .enumerate()
        .map(|(i, &x)| if i % 2 == 0 { x + 3.0 } else { x })
        .collect();
    let pvis = vec![1.0f32; 8];
    let m = evaluate(
        &input(&q, &gt, &vis, &pred, &pvis),
        &MetricOptions::default(),
    )
    .unwrap();
    // Evaluated: point 0 frames 1..3 (3), point 1 frames 2..3 (2); one occluded.
    assert!((m.occlusion_accuracy - 4.0 / 5.0).abs() < 1e-12);
    assert_eq!(m.pts_within, [0.0, 0.0, 1.0, 1.0, 1.0]);
    // Jaccard at 4: tp 4, gt visible 4, fp 1 (occluded but predicted visible).
    assert!((m.jaccard[2] - 4.0 / 5.0).abs() < 1e-12);
    assert!((m.jaccard[0] - 0.0).abs() < 1e-12);
    // The one occluded entry (inside the image) is 3 px off as well.
    assert_eq!(m.occluded_pts_within, [0.0, 0.0, 1.0, 1.0, 1.0]);
    assert!((m.occluded_pts_within_thresh - 3.0 / 5.0).abs() < 1e-12);
    // Visibility 1.0 with confidence 0.5 is 0.5 <= 0.6: everything occluded.
    let conf = vec![0.5f32; 8];
    let mut inp = input(&q, &gt, &vis, &pred, &pvis);
    inp.pred_confidence = Some(&conf);
    let m = evaluate(&inp, &MetricOptions::default()).unwrap();
    assert!((m.occlusion_accuracy - 1.0 / 5.0).abs() < 1e-12);
    assert_eq!(m.jaccard, [0.0; 5]);
    let lax = MetricOptions {
        visibility_threshold: 0.4,
        ..Default::default()
    };
    let m = evaluate(&inp, &lax).unwrap();
    assert!((m.occlusion_accuracy - 4.0 / 5.0).abs() < 1e-12);
}

#[test]
fn delta_occ_counts_occluded_entries_inside_the_image_by_hand() {
    // Point 0 is visible throughout and predicted exactly; point 1 (queried
    // at frame 0) is occluded in frames 1..3. Frame 1 is predicted 1.5 px
    // off (within 2, 4, 8, 16), frame 2 5 px off (within 8, 16), frame 3
    // exactly but its ground truth lies outside the 256-wide image, so it
    // is left out: occluded_pts_within = [0/2, 1/2, 1/2, 2/2, 2/2] and
    // delta_occ = (0 + 0.5 + 0.5 + 1 + 1) / 5 = 0.6. Counting frame 3 would
    // give [1/3, 2/3, 2/3, 1, 1], 0.733...
    let q = vec![0.0, 10.0, 10.0, 0.0, 20.0, 20.0];
    let gt = vec![
        10.0, 10.0, 20.0, 20.0, // frame 0
        10.0, 10.0, 20.0, 20.0, // frame 1
        10.0, 10.0, 20.0, 20.0, // frame 2
        10.0, 10.0, 300.0, 20.0, // frame 3: point 1 outside the image
    ];
    let vis = vec![true, true, true, false, true, false, true, false];
    let mut pred = gt.clone();
    pred[6] += 1.5;
    pred[10] += 5.0;
    let pvis: Vec<f32> = vis.iter().map(|&v| if v { 1.0 } else { 0.0 }).collect();
    let m = evaluate(
        &input(&q, &gt, &vis, &pred, &pvis),
        &MetricOptions::default(),
    )
    .unwrap();
    assert_eq!(m.occluded_pts_within, [0.0, 0.5, 0.5, 1.0, 1.0]);
    assert!(
        (m.occluded_pts_within_thresh - 0.6).abs() < 1e-12,
        "{}",
        m.occluded_pts_within_thresh
    );
    // The visible entries are exact and do not enter delta_occ.
    assert_eq!(m.pts_within, [1.0; 5]);
    assert_eq!(m.occlusion_accuracy, 1.0);
}

#[test]
fn query_frame_t_is_skipped_and_rescale_applies() {
    let (mut q, gt, vis) = tiny();
    q[3] = 4.0; // point 1 never seen
    let pvis = vec![1.0f32; 8];
    let pred: Vec<f32> = gt
        .iter()
        .enumerate()
        .map(|(i, &x)| if i % 2 == 0 { x + 3.0 } else { x })
        .collect();
    let mut inp = input(&q, &gt, &vis, &pred, &pvis);
    let m = evaluate(&inp, &MetricOptions::default()).unwrap();
    assert_eq!(m.occlusion_accuracy, 1.0);
    assert!(m.occluded_pts_within_thresh.is_nan());
    // On a 512-wide grid, 3 px becomes 1.5 px on the 256 grid: within 2.
    inp.width = 512.0;
    let m = evaluate(&inp, &MetricOptions::default()).unwrap();
    assert_eq!(m.pts_within, [0.0, 1.0, 1.0, 1.0, 1.0]);
    inp.gt_tracks = &gt[..4];
    assert!(evaluate(&inp, &MetricOptions::default()).is_err());
    let mean = Metrics::mean(&[m.clone(), m.clone()]).unwrap();
    assert_eq!(mean.pts_within, m.pts_within);
}

#[test]
fn cli_scores_a_folder_of_scenes_end_to_end() {
    let dir = std::env::temp_dir().join(format!("mvtap-eval-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (gt, pred, out) = (dir.join("gt"), dir.join("pred"), dir.join("out"));
    std::fs::create_dir_all(&gt).unwrap();
    std::fs::create_dir_all(&pred).unwrap();
    let fixtures = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let mut want = 0.0;
    for case in ["metrics_a", "metrics_b"] {
        std::fs::copy(
            fixtures.join(case).join("scene.npz"),
            gt.join(format!("{case}.npz")),
        )
        .unwrap();
        std::fs::copy(
            fixtures.join(case).join("pred.npz"),
            pred.join(format!("{case}.npz")),
        )
        .unwrap();
        let (_, _, expected) = fixture(case);
        want += expected["average_jaccard"].as_f64().unwrap() / 2.0;
    }
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_mvtap"))
        .args(["eval", "--dataset", "synth", "--points", "0", "--root"])
        .arg(&gt)
        .arg("--pred")
        .arg(&pred)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let got = json["mean"]["average_jaccard"].as_f64().unwrap();
    assert!((got - want).abs() <= 1e-9, "{got} vs {want}");
    assert_eq!(json["scenes"].as_object().unwrap().len(), 2);
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.contains("| metrics_a |") && md.contains("**mean**"));
    // A missing prediction is a one-line error and a non-zero exit.
    std::fs::remove_file(pred.join("metrics_b.npz")).unwrap();
    let failed = std::process::Command::new(env!("CARGO_BIN_EXE_mvtap"))
        .args(["eval", "--gt"])
        .arg(&gt)
        .arg("--pred")
        .arg(&pred)
        .output()
        .unwrap();
    assert!(!failed.status.success());
    let err = String::from_utf8_lossy(&failed.stderr);
    assert!(
        err.contains("metrics_b.npz") && err.trim().lines().count() == 1,
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
