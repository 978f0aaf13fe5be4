//! Lifting queries from one view to the others, on known geometry.

mod klt_common;

use glam::DVec3;
use klt_common::plane_scene;
use mvtap::lift::{lift_queries, DepthMaps, LiftParams};

fn lifted_errors(ps: &klt_common::PlaneScene, lifted: &mvtap::Scene) -> Vec<f64> {
    let (v, t, n) = (ps.scene.views, ps.scene.frames, ps.scene.points);
    let mut errs = Vec::new();
    for vi in 1..v {
        for p in 0..n {
            let q = &lifted.queries[(vi * n + p) * 3..][..3];
            if (q[0] as usize) < t {
                let i = (vi * t + q[0] as usize) * n + p;
                errs.push(
                    (((q[1] - ps.gt[2 * i]).powi(2) + (q[2] - ps.gt[2 * i + 1]).powi(2)) as f64)
                        .sqrt(),
                );
            }
        }
    }
    errs
}

#[test]
fn lifts_by_depth_exactly() {
    let ps = plane_scene(3, 2, 64, 25.0, DVec3::ZERO, &[]);
    let d = DepthMaps { depth: &ps.depth };
    let (lifted, stats) = lift_queries(&ps.scene, 0, Some(&d), &LiftParams::default()).unwrap();
    assert_eq!(stats.sources, ps.scene.points);
    let errs = lifted_errors(&ps, &lifted);
    assert!(errs.len() >= 2 * ps.scene.points - 2, "{stats:?}");
    for e in errs {
        assert!(e < 0.2, "depth lifting error {e}");
    }
    // The source view's queries are unchanged.
    let n = ps.scene.points;
    assert_eq!(&lifted.queries[..n * 3], &ps.scene.queries[..n * 3]);
}

#[test]
fn lifts_along_epipolar_lines() {
    let ps = plane_scene(3, 2, 96, 15.0, DVec3::ZERO, &[]);
    let (lifted, stats) = lift_queries(&ps.scene, 1, None, &LiftParams::default()).unwrap();
    let n = ps.scene.points;
    let (t, mut errs) = (ps.scene.frames, Vec::new());
    for vi in [0usize, 2] {
        for p in 0..n {
            let q = &lifted.queries[(vi * n + p) * 3..][..3];
            if (q[0] as usize) < t {
                let i = (vi * t + q[0] as usize) * n + p;
                errs.push(
                    ((q[1] - ps.gt[2 * i]).powi(2) + (q[2] - ps.gt[2 * i + 1]).powi(2)).sqrt(),
                );
            }
        }
    }
    assert!(
        errs.len() as f64 >= 0.75 * (2 * n) as f64,
        "most points lifted: {stats:?}"
    );
    let within2 = errs.iter().filter(|&&e| e < 2.0).count();
    assert!(
        within2 as f64 >= 0.9 * errs.len() as f64,
        "{within2} of {} within 2 px: {errs:?}",
        errs.len()
    );
}

#[test]
fn occluded_targets_and_bad_input() {
    // A flat image has no appearance to match: nothing is lifted.
    let mut ps = plane_scene(2, 1, 48, 15.0, DVec3::ZERO, &[]);
    ps.scene.video.bytes_mut().unwrap().fill(90);
    let (lifted, stats) = lift_queries(&ps.scene, 0, None, &LiftParams::default()).unwrap();
    assert_eq!(stats.lifted, 0);
    let n = ps.scene.points;
    for p in 0..n {
        assert_eq!(lifted.queries[(n + p) * 3], 1.0, "not queried = T");
    }
    assert!(lift_queries(&ps.scene, 2, None, &LiftParams::default()).is_err());
    let short = DepthMaps {
        depth: &ps.depth[1..],
    };
    assert!(lift_queries(&ps.scene, 0, Some(&short), &LiftParams::default()).is_err());
    let bad = LiftParams {
        window: 4,
        ..Default::default()
    };
    assert!(lift_queries(&ps.scene, 0, None, &bad).is_err());
    let mut no_cam = ps.scene.clone();
    no_cam.intrinsics = None;
    no_cam.extrinsics = None;
    assert!(lift_queries(&no_cam, 0, None, &LiftParams::default()).is_err());
    // Target depth that disagrees marks the target occluded.
    let ps = plane_scene(2, 1, 48, 15.0, DVec3::ZERO, &[]);
    let mut depth = ps.depth.clone();
    let hw = 48 * 48;
    for z in &mut depth[hw..] {
        *z *= 0.5; // something in front in view 1
    }
    let (_, stats) = lift_queries(
        &ps.scene,
        0,
        Some(&DepthMaps { depth: &depth }),
        &LiftParams::default(),
    )
    .unwrap();
    assert_eq!(stats.lifted, 0);
    assert_eq!(stats.rejected, ps.scene.points);
}
