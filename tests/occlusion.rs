//! The weight-free tracker's occlusion model on generated scenes: its
//! visibility is a probability, it beats the triangulated Lucas-Kanade's
//! flags on occlusion accuracy and average Jaccard, it leaves positions
//! at least as good, and its fit is reproducible.

use mvtap::eval::quality::{eval_params, fit_data, score, FIT_L2, FIT_STAYS};
use mvtap::eval::Metrics;
use mvtap::geometry::refine::RefineParams;
use mvtap::klt::KltParams;
use mvtap::occlusion::features::{
    self, neighbour_radius, FEATURE_NAMES, MAX_NEIGHBOURS, TIME_CAP_FRAMES,
};
use mvtap::occlusion::{fit_model, OcclusionModel, Prepared};
use mvtap::synth::{generate, SynthParams, SynthScene};
use mvtap::tracker::{
    open, KltOccluded, MethodSpec, NoObserver, PointTracker, TrackOptions, Triangulated,
};
use mvtap::tracker::{Klt, Triangulation};
use mvtap::Tracks;

/// A small scene (seed outside every fixed set).
fn small(seed: u64) -> SynthScene {
    sized(seed, 128)
}

/// A short 3-view scene of `side` x `side` pixels.
fn sized(seed: u64, side: usize) -> SynthScene {
    generate(&SynthParams {
        seed,
        views: 3,
        frames: 12,
        height: side,
        width: side,
        points: 96,
        supersample: 2,
        ..SynthParams::default()
    })
    .unwrap()
}

fn run(t: &dyn PointTracker, s: &SynthScene) -> Tracks {
    t.track(&s.scene(), &TrackOptions::default(), &mut NoObserver)
        .unwrap()
}

/// A scene of the evaluation configuration ([`eval_params`]: 4 views, 24
/// frames, 256x256), with 128 points to keep the test short.
fn eval_config(seed: u64) -> SynthScene {
    generate(&SynthParams {
        points: 128,
        ..eval_params(seed)
    })
    .unwrap()
}

/// The position of feature `name` in the model's feature vectors.
fn feature_index(name: &str) -> usize {
    FEATURE_NAMES.iter().position(|&f| f == name).unwrap()
}

#[test]
fn visibility_is_a_probability_and_beats_the_flags() {
    // The model is fitted for the evaluation configuration, and its
    // advantage is a mean over scenes: single 3-view 128-pixel scenes
    // (this test's earlier setting) go either way on AJ and delta_occ.
    let seeds = [4242, 4243, 4244];
    let (mut with_model, mut flags) = (Vec::new(), Vec::new());
    for seed in seeds {
        let s = eval_config(seed);
        let occ = run(&KltOccluded::default(), &s);
        let tri = run(
            &Triangulated {
                inner: Klt::default(),
                params: RefineParams::default(),
            },
            &s,
        );
        let (v, t, n) = (s.params.views, s.params.frames, s.params.points);
        for view in 0..v {
            for p in 0..n {
                let qt = s.queries[(view * n + p) * 3] as usize;
                for f in 0..t {
                    let i = (view * t + f) * n + p;
                    let (vis, conf) = (occ.visibility[i], occ.confidence[i]);
                    assert!((0.0..=1.0).contains(&vis) && (0.0..=1.0).contains(&conf));
                    if qt >= t {
                        assert_eq!(vis * conf, 0.0, "unqueried view stays hidden");
                    } else if f == qt {
                        assert!(vis * conf > 0.6, "the query frame is seen");
                        // The user's query is exact: no step moves it.
                        let q = &s.queries[(view * n + p) * 3 + 1..][..2];
                        for tr in [&occ, &tri] {
                            assert_eq!(&tr.tracks[2 * i..2 * i + 2], q, "query {view} {p}");
                            assert_eq!(tr.visibility[i] * tr.confidence[i], 1.0);
                        }
                    }
                }
            }
        }
        with_model.push(score(&s, &occ).unwrap());
        flags.push(score(&s, &tri).unwrap());
    }
    let mean =
        |m: &[Metrics], get: fn(&Metrics) -> f64| m.iter().map(get).sum::<f64>() / m.len() as f64;
    let both = |get: fn(&Metrics) -> f64| (mean(&with_model, get), mean(&flags, get));
    let (mo, mt) = both(|m| m.occlusion_accuracy);
    assert!(mo > mt + 0.05, "OA {mo:.3} vs the flags' {mt:.3}");
    let (mo, mt) = both(|m| m.average_jaccard);
    assert!(mo > mt, "AJ {mo:.3} vs {mt:.3}");
    // The second triangulation and the trajectory placement move hidden
    // entries (and views that disagree with the others): visible
    // positions stay about as good.
    let (mo, mt) = both(|m| m.average_pts_within_thresh);
    assert!(mo >= mt - 0.01, "delta_avg {mo:.3} vs {mt:.3}");
    // Hidden points follow their 3D trajectory instead of Lucas-Kanade's
    // coasting: better placed than the triangulated flags' tracks.
    let (mo, mt) = both(|m| m.occluded_pts_within_thresh);
    assert!(mo > mt, "delta_occ {mo:.3} vs {mt:.3}");
}

#[test]
fn the_method_layer_uses_it_and_can_skip_it() {
    let s = small(4243);
    let spec = MethodSpec::default();
    let with = run(open(&spec, true).unwrap().as_ref(), &s);
    assert_eq!(with.visibility, run(&KltOccluded::default(), &s).visibility);
    let without = MethodSpec {
        no_occlusion: true,
        triangulation: Some(Triangulation::Final),
        ..MethodSpec::default()
    };
    let flags = run(open(&without, true).unwrap().as_ref(), &s);
    // Lucas-Kanade's flags are 0 or 1.
    assert!(flags.visibility.iter().all(|&x| x == 0.0 || x == 1.0));
    assert!(with.visibility.iter().any(|&x| x > 0.0 && x < 1.0));
    let bad = MethodSpec {
        occlusion: Some(OcclusionModel {
            stay: 1.5,
            ..OcclusionModel::fitted()
        }),
        ..MethodSpec::default()
    };
    assert!(open(&bad, true).is_err());
}

#[test]
fn the_fit_is_reproducible_and_separates_visible_from_hidden() {
    // 192-pixel scenes: at 128 the 15-pixel window covers an eighth of
    // the frame and the per-frame ranking on two fitting scenes is weaker
    // than on the real fitting set (AUC 0.735 there, 0.763 at 192, with
    // the robust solve; the shipped model scores 0.771 at 128).
    let (klt, refine) = (KltParams::default(), RefineParams::default());
    let data: Vec<_> = [4244, 4245]
        .iter()
        .map(|&seed| {
            let s = sized(seed, 192);
            fit_data(&s.scene(), &s.gt_visibility, &klt, &refine).unwrap()
        })
        .collect();
    let a = fit_model(&data, FIT_L2, &FIT_STAYS).unwrap();
    let b = fit_model(&data, FIT_L2, &FIT_STAYS).unwrap();
    assert_eq!(a, b);
    a.validate().unwrap();
    assert!(FIT_STAYS.contains(&a.stay));
    // The fitted per-frame model ranks visible entries above hidden ones
    // on a scene it was not fitted on (AUC well above 0.5).
    let s = sized(4246, 192);
    let d = fit_data(&s.scene(), &s.gt_visibility, &klt, &refine).unwrap();
    let (mut pos, mut neg) = (Vec::new(), Vec::new());
    for i in 0..d.features.len() {
        if d.mask[i] && d.counted[i] {
            let p = a.frame_probability(&d.features[i]);
            if d.visible[i] {
                pos.push(p)
            } else {
                neg.push(p)
            }
        }
    }
    assert!(!pos.is_empty() && !neg.is_empty());
    let mut wins = 0.0;
    for &x in &pos {
        for &y in &neg {
            wins += if x > y {
                1.0
            } else if x == y {
                0.5
            } else {
                0.0
            };
        }
    }
    let auc = wins / (pos.len() * neg.len()) as f64;
    assert!(auc > 0.75, "AUC {auc:.3}");
}

#[test]
fn time_features_stop_at_the_fitting_scenes_length() {
    // A 32-frame video, longer than the 24-frame fitting scenes: frames
    // more than 23 from the query read as 23 (no extrapolation in time).
    let s = generate(&SynthParams {
        seed: 4251,
        views: 2,
        frames: 32,
        height: 96,
        width: 96,
        points: 24,
        supersample: 1,
        ..SynthParams::default()
    })
    .unwrap();
    let d = fit_data(
        &s.scene(),
        &s.gt_visibility,
        &KltParams::default(),
        &RefineParams::default(),
    )
    .unwrap();
    let cap = TIME_CAP_FRAMES.ln_1p();
    for name in ["log1p_frames_from_query", "log1p_age"] {
        let k = feature_index(name);
        let values: Vec<f32> = (0..d.features.len())
            .filter(|&i| d.mask[i])
            .map(|i| d.features[i][k])
            .collect();
        assert!(
            values.iter().all(|&x| x <= cap),
            "{name} stays within the cap"
        );
        if name == "log1p_frames_from_query" {
            assert!(
                values.contains(&cap),
                "frames 24 and more from the query read as 23"
            );
        }
    }
}

#[test]
fn neighbour_features_match_a_search_over_every_point() {
    // The grid search against the plain definition. For an entry the
    // triangulation does not trust: the frame the point was last trusted
    // at (walking from its query towards the entry; the query frame at
    // worst), the points trusted at that frame within the radius of its
    // position there, the nearest MAX_NEIGHBOURS of them, and the share of
    // those not queried at the entry's frame that are trusted there.
    // Trusted entries read zero. 160 points in a 96x128 frame put more than
    // MAX_NEIGHBOURS within the radius of many points.
    let s = generate(&SynthParams {
        seed: 4252,
        views: 2,
        frames: 8,
        height: 96,
        width: 128,
        points: 160,
        supersample: 1,
        ..SynthParams::default()
    })
    .unwrap();
    let scene = s.scene();
    let (klt, refine) = (KltParams::default(), RefineParams::default());
    let prep = Prepared::run(&scene, &klt, &refine).unwrap();
    let (feats, mask) = features::compute(&prep.inputs(&scene, &klt, &refine)).unwrap();
    let (t_n, n) = (scene.frames, scene.points);
    let (share_k, has_k) = (
        feature_index("neighbours_confident"),
        feature_index("has_neighbours"),
    );
    let r = &prep.refined;
    let trusted = |i: usize| r.visibility[i] * r.confidence[i] > refine.confident;
    let radius = neighbour_radius(96, 128, 160);
    assert!((radius - 2.0 * (96.0f64 * 128.0 / 160.0).sqrt()).abs() < 1e-9);
    let (mut full, mut partial, mut lost) = (0, 0, 0);
    for v in 0..scene.views {
        for p in 0..n {
            let qt = scene.queries[(v * n + p) * 3] as usize;
            if qt >= t_n {
                continue;
            }
            let at = |f: usize, o: usize| (v * t_n + f) * n + o;
            for f in (0..t_n).filter(|&f| mask[at(f, p)]) {
                let x = feats[at(f, p)];
                if trusted(at(f, p)) {
                    assert_eq!(
                        (x[share_k], x[has_k]),
                        (0.0, 0.0),
                        "view {v} point {p} frame {f}"
                    );
                    continue;
                }
                lost += 1;
                let between: Vec<usize> = if f > qt {
                    (qt..f).rev().collect()
                } else {
                    (f + 1..=qt).collect()
                };
                let last = between
                    .into_iter()
                    .find(|&g| g == qt || trusted(at(g, p)))
                    .unwrap();
                let c = (r.tracks[2 * at(last, p)], r.tracks[2 * at(last, p) + 1]);
                let mut near: Vec<(f64, usize)> = (0..n)
                    .filter(|&o| o != p && trusted(at(last, o)))
                    .map(|o| {
                        let i = at(last, o);
                        let d = ((r.tracks[2 * i] - c.0) as f64)
                            .hypot((r.tracks[2 * i + 1] - c.1) as f64);
                        (d, o)
                    })
                    .filter(|&(d, _)| d <= radius)
                    .collect();
                near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                near.truncate(MAX_NEIGHBOURS);
                full += (near.len() == MAX_NEIGHBOURS) as usize;
                // A neighbour on its own query frame is seen by definition,
                // not by evidence: it does not count.
                near.retain(|&(_, o)| scene.queries[(v * n + o) * 3] as usize != f);
                let seen = near.iter().filter(|&&(_, o)| trusted(at(f, o))).count();
                let share = if near.is_empty() {
                    0.0
                } else {
                    seen as f32 / near.len() as f32
                };
                assert_eq!(
                    x[has_k],
                    (!near.is_empty()) as u8 as f32,
                    "view {v} point {p} frame {f}"
                );
                assert!(
                    (x[share_k] - share).abs() < 1e-6,
                    "view {v} point {p} frame {f}: {} vs {share}",
                    x[share_k]
                );
                partial += (share > 0.0 && share < 1.0) as usize;
            }
        }
    }
    assert!(
        full > 40 && partial > 40 && lost > 200,
        "{full} full, {partial} partial of {lost}"
    );
}
