//! Triangulation and multi-view refinement on known geometry.

mod klt_common;

use glam::{DVec2, DVec3};
use klt_common::{errors, look_at, plane_scene, Occluder};
use mvtap::geometry::refine::{refine_in_place, refine_tracks, RefineParams};
use mvtap::geometry::triangulate::{triangulate_dlt, triangulate_ransac, RansacParams};
use mvtap::geometry::{PinholeCamera, SceneCameras};
use mvtap::klt::{track_klt, KltParams};
use mvtap::tracker::{
    Klt, KltWindowTriangulated, NoObserver, PointTracker, TrackOptions, Triangulated, Triangulation,
};
use mvtap::Tracks;

fn ring(views: usize) -> Vec<PinholeCamera> {
    (0..views)
        .map(|v| {
            let a = (v as f64 * 37.0).to_radians();
            look_at(
                DVec3::new(5.0 * a.cos(), 5.0 * a.sin(), 2.0 + 0.3 * v as f64),
                DVec3::new(0.1, -0.2, 0.3),
                200.0,
                256,
            )
        })
        .collect()
}

/// Lucas-Kanade triangulated on the final tracks or after each window,
/// through the method layer.
fn klt_triangulated(
    scene: &mvtap::Scene<'_>,
    params: &RefineParams,
    mode: Triangulation,
) -> mvtap::Result<mvtap::Tracks> {
    let tracker: Box<dyn PointTracker> = match mode {
        Triangulation::Window(window) => Box::new(KltWindowTriangulated {
            klt: KltParams::default(),
            params: *params,
            window,
        }),
        _ => Box::new(Triangulated {
            inner: Klt::default(),
            params: *params,
        }),
    };
    tracker.track(scene, &TrackOptions::default(), &mut NoObserver)
}

#[test]
fn dlt_recovers_points_exactly() {
    let cams = ring(5);
    for (k, x) in [
        DVec3::new(0.3, -0.1, 0.8),
        DVec3::new(-1.0, 0.7, 0.0),
        DVec3::new(0.0, 0.0, 1.5),
    ]
    .into_iter()
    .enumerate()
    {
        for m in 2..=5 {
            let cs: Vec<&PinholeCamera> = cams.iter().take(m).collect();
            let px: Vec<DVec2> = cs.iter().map(|c| c.project(x).unwrap().0).collect();
            let y = triangulate_dlt(&cs, &px, &vec![1.0; m]).unwrap();
            assert!(
                (y - x).length() < 1e-8,
                "point {k} from {m} views: {y} vs {x}"
            );
        }
    }
    let one: Vec<&PinholeCamera> = cams.iter().take(1).collect();
    assert!(triangulate_dlt(&one, &[DVec2::ZERO], &[1.0]).is_none());
}

#[test]
fn ransac_rejects_outlier_views() {
    let cams = ring(5);
    let cs: Vec<&PinholeCamera> = cams.iter().collect();
    let x = DVec3::new(0.2, 0.4, 0.6);
    let mut px: Vec<DVec2> = cs.iter().map(|c| c.project(x).unwrap().0).collect();
    px[1] += DVec2::new(25.0, -12.0);
    px[3] += DVec2::new(0.4, 0.3); // small noise stays an inlier
    let tri = triangulate_ransac(&cs, &px, &RansacParams::default()).unwrap();
    assert_eq!(tri.inliers, vec![true, false, true, true, true]);
    assert!((tri.point - x).length() < 0.01, "{}", tri.point);
    assert!(tri.errors[1] > 20.0);
    // Two views that disagree with everything: no consensus of 3.
    let strict = RansacParams {
        min_inliers: 5,
        ..Default::default()
    };
    assert!(triangulate_ransac(&cs, &px, &strict).is_none());
}

/// Tracks equal to exact projections of known points, `[V][T][N]`.
fn exact_tracks(cams: &SceneCameras, pts: &[DVec3]) -> Tracks {
    let (v, t, n) = (cams.views, cams.frames, pts.len());
    let mut tr = Tracks {
        tracks: vec![0.0; v * t * n * 2],
        visibility: vec![1.0; v * t * n],
        confidence: vec![1.0; v * t * n],
        views: v,
        frames: t,
        points: n,
    };
    for view in 0..v {
        for f in 0..t {
            for (p, x) in pts.iter().enumerate() {
                let uv = cams
                    .at(view, f)
                    .project(*x + DVec3::new(0.01 * f as f64, 0.0, 0.0))
                    .unwrap()
                    .0;
                let i = (view * t + f) * n + p;
                tr.tracks[2 * i] = uv.x as f32;
                tr.tracks[2 * i + 1] = uv.y as f32;
            }
        }
    }
    tr
}

#[test]
fn refinement_fills_occluded_and_replaces_outliers() {
    let cams = ring(4);
    let (v, t) = (4, 3);
    let cameras = SceneCameras {
        views: v,
        frames: t,
        cameras: cams
            .iter()
            .flat_map(|c| std::iter::repeat_n(*c, t))
            .collect(),
    };
    let pts = [DVec3::new(0.1, 0.2, 0.3), DVec3::new(-0.4, 0.1, 0.0)];
    let truth = exact_tracks(&cameras, &pts);
    let mut tr = truth.clone();
    let n = 2;
    let at = |view: usize, f: usize, p: usize| (view * t + f) * n + p;
    // View 2, frame 1, point 0: occluded with a drifted estimate.
    let i_occ = at(2, 1, 0);
    tr.visibility[i_occ] = 0.0;
    tr.tracks[2 * i_occ] += 9.0;
    // View 1, frame 2, point 1: "visible" but 30 px off (tracker drift).
    let i_out = at(1, 2, 1);
    tr.tracks[2 * i_out + 1] -= 30.0;
    // View 3, frame 0, point 0: barely confident, and wrong: not used.
    let i_low = at(3, 0, 0);
    tr.confidence[i_low] = 0.5;
    tr.tracks[2 * i_low] += 5.0;
    let stats =
        refine_in_place(&mut tr, &cameras, 256, 256, 0..t, &RefineParams::default()).unwrap();
    assert_eq!(stats.triangulated, t * n);
    assert_eq!(stats.outliers, 1);
    assert_eq!(stats.filled, 2);
    let err = |i: usize| {
        ((tr.tracks[2 * i] - truth.tracks[2 * i]).powi(2)
            + (tr.tracks[2 * i + 1] - truth.tracks[2 * i + 1]).powi(2))
        .sqrt()
    };
    assert!(err(i_occ) < 1e-3, "occluded view filled: {}", err(i_occ));
    assert_eq!(tr.visibility[i_occ], 0.0, "a fill stays occluded");
    assert!(tr.visibility[i_occ] * tr.confidence[i_occ] <= 0.6);
    assert!(err(i_out) < 1e-3, "outlier replaced: {}", err(i_out));
    assert_eq!(tr.visibility[i_out], 0.0, "an outlier is marked occluded");
    assert!(err(i_low) < 1e-3);
    // Everything else is untouched (inliers keep their own estimates).
    for i in 0..v * t * n {
        if ![i_occ, i_out, i_low].contains(&i) {
            assert_eq!(tr.tracks[2 * i], truth.tracks[2 * i]);
            assert_eq!(tr.visibility[i], 1.0);
        }
    }
    // A point seen confidently in one view only is left alone.
    let mut single = truth.clone();
    for view in 1..v {
        for f in 0..t {
            single.visibility[at(view, f, 0)] = 0.0;
            single.tracks[2 * at(view, f, 0)] = 3.0;
        }
    }
    let before = single.clone();
    refine_in_place(
        &mut single,
        &cameras,
        256,
        256,
        0..t,
        &RefineParams::default(),
    )
    .unwrap();
    for f in 0..t {
        for view in 0..v {
            assert_eq!(
                single.tracks[2 * at(view, f, 0)],
                before.tracks[2 * at(view, f, 0)]
            );
        }
    }
    // Bad parameters and shapes are errors.
    let bad = RefineParams {
        min_views: 1,
        ..Default::default()
    };
    assert!(refine_in_place(&mut tr, &cameras, 256, 256, 0..t, &bad).is_err());
    let bad = RefineParams {
        threshold_px: -1.0,
        ..Default::default()
    };
    assert!(refine_in_place(&mut tr, &cameras, 256, 256, 0..t, &bad).is_err());
    tr.visibility.pop();
    assert!(refine_in_place(&mut tr, &cameras, 256, 256, 0..t, &RefineParams::default()).is_err());
}

#[test]
fn triangulation_recovers_occluded_view_in_video() {
    // 3 views; point 5 hidden in view 0 at frames 2..6 by a moving occluder.
    let occ = Occluder {
        view: 0,
        frames: 2..6,
        point: 5,
        side: 22.0,
    };
    let ps = plane_scene(3, 8, 64, 25.0, DVec3::new(0.025, 0.015, 0.0), &[occ]);
    let (t, n) = (8, ps.scene.points);
    let hidden = |v: usize, f: usize, p: usize| {
        !ps.visible[(v * t + f) * n + p] && v == 0 && (2..6).contains(&f)
    };
    let lk = track_klt(&ps.scene, &KltParams::default()).unwrap();
    let (lk_occ, _, count) = errors(&ps, &lk.tracks, hidden);
    assert!(count >= 4);
    // Always move fills to the reprojection (the default keeps estimates
    // already within 4 px, as the coasting one may be here).
    let params = RefineParams {
        keep_within: 0.0,
        ..Default::default()
    };
    for mode in [Triangulation::Final, Triangulation::Window(3)] {
        let tri = klt_triangulated(&ps.scene, &params, mode).unwrap();
        let (tri_occ, tri_max, _) = errors(&ps, &tri.tracks, hidden);
        assert!(
            tri_occ < 0.5 && tri_max < 1.0,
            "{mode:?}: occluded error {tri_occ:.3} (max {tri_max:.3}), per-view LK {lk_occ:.3}"
        );
        assert!(
            tri_occ < lk_occ,
            "{mode:?}: triangulation must beat coasting"
        );
        let vis = |v: usize, f: usize, p: usize| ps.visible[(v * t + f) * n + p];
        let (a, _, _) = errors(&ps, &lk.tracks, vis);
        let (b, _, _) = errors(&ps, &tri.tracks, vis);
        assert!(
            b <= a + 0.05,
            "{mode:?}: visible accuracy kept: {b:.3} vs {a:.3}"
        );
        for i in 0..3 * t * n {
            if !ps.visible[i] {
                assert!(
                    tri.visibility[i] * tri.confidence[i] <= 0.6,
                    "{mode:?}: hidden entry {i} stays occluded"
                );
            }
        }
    }
    // With the default, occluded estimates move only when they are far off.
    let d = refine_tracks(&lk, &ps.scene, &RefineParams::default()).unwrap();
    let (d_occ, d_max, _) = errors(&ps, &d.tracks, hidden);
    assert!(
        d_occ <= lk_occ + 1e-9 && d_max < 4.5,
        "default: {d_occ:.3} (max {d_max:.3}) vs LK {lk_occ:.3}"
    );
    // refine_tracks (any tracker's output) equals the final mode.
    let a = refine_tracks(&lk, &ps.scene, &params).unwrap();
    let b = klt_triangulated(&ps.scene, &params, Triangulation::Final).unwrap();
    assert_eq!(a.tracks, b.tracks);
    // No cameras: an error, not a panic.
    let mut no_cam = ps.scene.clone();
    no_cam.intrinsics = None;
    no_cam.extrinsics = None;
    assert!(refine_tracks(&lk, &no_cam, &params).is_err());
}

#[test]
fn temporal_completion_uses_one_view_and_depth() {
    // Point 5 hidden in views 0 and 1 at frames 3..5: one confident view
    // (2) remains; completion puts it along view 2's ray at the depth
    // interpolated from frames 2 and 5 and reprojects it into views 0, 1.
    let occ = |view| Occluder {
        view,
        frames: 3..5,
        point: 5,
        side: 22.0,
    };
    let ps = plane_scene(
        3,
        8,
        64,
        25.0,
        DVec3::new(0.02, 0.01, 0.0),
        &[occ(0), occ(1)],
    );
    let (t, n) = (8, ps.scene.points);
    let hidden = |v: usize, f: usize, p: usize| p == 5 && v < 2 && (3..5).contains(&f);
    let lk = track_klt(&ps.scene, &KltParams::default()).unwrap();
    for f in 3..5 {
        assert!(
            lk.visibility[(2 * t + f) * n + 5] > 0.5,
            "view 2 sees point 5 at frame {f}"
        );
    }
    let off = RefineParams {
        keep_within: 0.0,
        ..Default::default()
    };
    let on = RefineParams { max_gap: 4, ..off };
    let a = refine_tracks(&lk, &ps.scene, &off).unwrap();
    let b = refine_tracks(&lk, &ps.scene, &on).unwrap();
    let (ea, _, _) = errors(&ps, &a.tracks, hidden);
    let (eb, mb, count) = errors(&ps, &b.tracks, hidden);
    assert_eq!(count, 4);
    assert!(eb < 0.5 && mb < 1.0, "completed: mean {eb:.3} max {mb:.3}");
    assert!(eb < ea || ea < 0.5, "completion helps: {eb:.3} vs {ea:.3}");
}

#[test]
fn propagation_moves_hidden_point_with_its_neighbours() {
    // A rigid cloud of 12 points translating and turning about z; point 0
    // is hidden in every view at frames 4..9, so no frame there can be
    // triangulated. Propagation takes its position at frame 3 (or 9) and
    // applies the rigid motion of its triangulated neighbours.
    let cams = ring(4);
    let (v, t) = (4, 12);
    let cameras = SceneCameras {
        views: v,
        frames: t,
        cameras: cams
            .iter()
            .flat_map(|c| std::iter::repeat_n(*c, t))
            .collect(),
    };
    let local: Vec<DVec3> = (0..12)
        .map(|k| {
            let a = k as f64 * 2.4;
            DVec3::new(0.4 * a.cos(), 0.4 * a.sin(), 0.05 * k as f64)
        })
        .collect();
    // Six static points (the "ground") near the cloud: the rigidity test
    // keeps them out of the moving point's neighbours.
    let moving = local.len();
    let local: Vec<DVec3> = local
        .into_iter()
        .chain((0..6).map(|k| DVec3::new(-0.5 - 0.1 * k as f64, 0.3 * k as f64 - 0.45, 0.0)))
        .collect();
    let n = local.len();
    let pose = |f: usize, x: DVec3, p: usize| {
        if p >= moving {
            return x;
        }
        let rot = glam::DQuat::from_rotation_z(0.06 * f as f64);
        rot * x + DVec3::new(0.05 * f as f64, -0.03 * f as f64, 0.3)
    };
    let mut tr = Tracks {
        tracks: vec![0.0; v * t * n * 2],
        visibility: vec![1.0; v * t * n],
        confidence: vec![1.0; v * t * n],
        views: v,
        frames: t,
        points: n,
    };
    let at = |view: usize, f: usize, p: usize| (view * t + f) * n + p;
    let hidden = |f: usize, p: usize| p == 0 && (4..9).contains(&f);
    let mut truth = vec![DVec2::ZERO; v * t * n];
    for view in 0..v {
        for f in 0..t {
            for (p, x) in local.iter().enumerate() {
                let uv = cameras.at(view, f).project(pose(f, *x, p)).unwrap().0;
                let i = at(view, f, p);
                truth[i] = uv;
                tr.tracks[2 * i] = uv.x as f32;
                tr.tracks[2 * i + 1] = uv.y as f32;
                if hidden(f, p) {
                    // The tracker's hold: the last seen position, occluded.
                    let held = cameras.at(view, 3).project(pose(3, *x, p)).unwrap().0;
                    tr.tracks[2 * i] = held.x as f32;
                    tr.tracks[2 * i + 1] = held.y as f32;
                    tr.visibility[i] = 0.0;
                    tr.confidence[i] = 0.1;
                }
            }
        }
    }
    let err = |tr: &Tracks, i: usize| {
        (DVec2::new(tr.tracks[2 * i] as f64, tr.tracks[2 * i + 1] as f64) - truth[i]).length()
    };
    let worst = |tr: &Tracks| {
        (0..v)
            .flat_map(|view| (4..9).map(move |f| at(view, f, 0)))
            .map(|i| err(tr, i))
            .fold(0.0f64, f64::max)
    };
    let before = worst(&tr);
    assert!(before > 5.0, "the hold drifts: {before:.2} px");
    let mut on = tr.clone();
    // keep_within 0: every hidden entry moves (by default a hold within
    // 4 px of the reprojection is kept).
    // All 17 others as candidate neighbours, so the static ones compete.
    let params = RefineParams {
        keep_within: 0.0,
        neighbours: 17,
        neighbour_radius: 2.0,
        ..Default::default()
    };
    let stats = refine_in_place(&mut on, &cameras, 256, 256, 0..t, &params).unwrap();
    assert_eq!(stats.propagated, 5);
    let after = worst(&on);
    assert!(after < 0.05, "propagated within {after:.4} px");
    for f in 4..9 {
        assert_eq!(
            on.visibility[at(0, f, 0)],
            0.0,
            "a propagated fill stays occluded"
        );
    }
    // Without the rigidity test the static neighbours spoil the motion.
    let mut loose = tr.clone();
    let params = RefineParams {
        rigidity_tol: 0.0,
        ..params
    };
    refine_in_place(&mut loose, &cameras, 256, 256, 0..t, &params).unwrap();
    assert!(
        worst(&loose) > 10.0 * after.max(0.01),
        "{:.3}",
        worst(&loose)
    );
    // Off: the hidden frames keep the hold.
    let mut off = tr.clone();
    let params = RefineParams {
        neighbours: 0,
        ..Default::default()
    };
    let stats = refine_in_place(&mut off, &cameras, 256, 256, 0..t, &params).unwrap();
    assert_eq!(stats.propagated, 0);
    assert!((worst(&off) - before).abs() < 1e-9);
}
