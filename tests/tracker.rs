//! The public API: validation, resolutions, short videos.

mod common;

use common::*;
use mvtap::{Error, OwnedScene, Resolution, Scene, TrackOptions, Tracker};

fn tiny_scene() -> OwnedScene {
    Scene::from_npz(&fixture_dir("mvtap_tiny").join("input.npz")).unwrap()
}

fn tiny_tracker() -> Tracker {
    Tracker::from_file(&fixture_dir("mvtap_tiny").join("weights.safetensors")).unwrap()
}

fn native() -> TrackOptions {
    TrackOptions {
        iters: 4,
        resolution: Resolution::Native,
        ..Default::default()
    }
}

fn input_error(scene: &Scene<'_>) -> String {
    match tiny_tracker().track(scene, &native()) {
        Err(e) if e.kind() == mvtap::ErrorKind::Input => e.to_string(),
        other => panic!("expected an input error, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn input_errors_say_what_is_wrong_in_their_variant() {
    let s = tiny_scene();
    let run = |s: &Scene<'_>| tiny_tracker().track(s, &native()).map(|_| ());
    let mut short = s.clone();
    short.queries.pop();
    assert!(matches!(run(&short), Err(Error::Shape(_))));
    let mut nan = s.clone();
    nan.queries[1] = f32::NAN;
    assert!(matches!(run(&nan), Err(Error::Value(_))));
    let mut half = s.clone();
    half.extrinsics = None;
    assert!(matches!(run(&half), Err(Error::Camera(_))));
    let zero = TrackOptions {
        iters: 0,
        ..native()
    };
    let e = tiny_tracker().track(&s, &zero).unwrap_err();
    assert!(matches!(e, Error::InvalidOption { .. }), "{e:?}");
    assert_eq!(e.kind(), mvtap::ErrorKind::Argument);
}

#[test]
fn weights_are_borrowed_from_the_map() {
    let store = mvtap::weights::load_safetensors_file(
        &fixture_dir("mvtap_tiny").join("weights.safetensors"),
    )
    .unwrap();
    assert!(store
        .get("updateformer.input_transform.weight")
        .unwrap()
        .is_mapped());
}

#[test]
fn rejects_bad_shapes_and_values() {
    let mut s = tiny_scene();
    s.video.bytes_mut().unwrap().pop();
    assert!(input_error(&s).contains("video has"));

    let mut s = tiny_scene();
    s.queries[0] = 13.0; // T = 12
    assert!(input_error(&s).contains("outside [0, 12]"));

    let mut s = tiny_scene();
    s.queries[1] = f32::NAN;
    assert!(input_error(&s).contains("non-finite"));

    let mut s = tiny_scene();
    s.queries[1] = 500.0;
    assert!(input_error(&s).contains("outside the 64x64 frame"));

    let mut s = tiny_scene();
    s.extrinsics.as_mut().unwrap()[0] = 3.0; // R scaled: not rigid
    assert!(input_error(&s).contains("not a rigid"));

    let mut s = tiny_scene();
    s.intrinsics.as_mut().unwrap()[0] = 0.0;
    assert!(input_error(&s).contains("singular"));

    let mut s = tiny_scene();
    s.intrinsics = None;
    s.extrinsics = None;
    assert!(input_error(&s).contains("needs intrinsics and extrinsics"));
}

#[test]
fn native_needs_divisible_sizes_and_model_resolution_resizes() {
    let mut s = tiny_scene();
    // Crop to 62x64: not divisible by 4 natively, fine when resized.
    let (v, t, h, w) = (s.views, s.frames, s.height, s.width);
    let mut video = Vec::new();
    for f in 0..v * t {
        video.extend_from_slice(
            &s.video.bytes().unwrap()[f * h * w * 3..f * h * w * 3 + (h - 2) * w * 3],
        );
    }
    s.video = video.into();
    s.height = h - 2;
    for q in s.queries.chunks_exact_mut(3) {
        q[2] = q[2].min((h - 3) as f32);
    }
    assert!(input_error(&s).contains("divisible by the stride"));
    let out = tiny_tracker().track(&s, &TrackOptions::default()).unwrap();
    assert_eq!(out.tracks.len(), v * t * s.points * 2);
    assert!(out.tracks.iter().all(|x| x.is_finite()));
    assert!(out.visibility.iter().all(|p| (0.0..=1.0).contains(p)));
}

#[test]
fn frames_too_small_for_the_pyramid_are_rejected() {
    let s = tiny_scene();
    let r = tiny_tracker().track(
        &s,
        &TrackOptions {
            iters: 4,
            resolution: Resolution::Fixed {
                height: 28,
                width: 64,
            },
            ..Default::default()
        },
    );
    match r {
        Err(Error::Input(m)) => assert!(m.contains("too small for 4 pyramid levels"), "{m}"),
        other => panic!("expected an input error, got {:?}", other.map(|_| ())),
    }
    let ok = TrackOptions {
        iters: 1,
        resolution: Resolution::Fixed {
            height: 32,
            width: 32,
        },
        ..Default::default()
    };
    assert!(tiny_tracker().track(&s, &ok).is_ok());
}

#[test]
fn fixed_resolution_equal_to_native_is_native() {
    let s = tiny_scene();
    let tr = tiny_tracker();
    let a = tr.track(&s, &native()).unwrap();
    let b = tr
        .track(
            &s,
            &TrackOptions {
                iters: 4,
                resolution: Resolution::Fixed {
                    height: 64,
                    width: 64,
                },
                ..Default::default()
            },
        )
        .unwrap();
    assert_close_abs("tracks", &a.tracks, &b.tracks, 1e-5);
}

/// The first `t` frames of `s`, padded to `total` frames by repeating frame t-1.
fn truncated<'a>(s: &Scene<'a>, t: usize, total: usize) -> Scene<'a> {
    let frame = s.height * s.width * 3;
    let pick = |a: &[f32], k: usize| -> Vec<f32> {
        (0..s.views)
            .flat_map(|v| {
                (0..total).flat_map(move |f| a[(v * s.frames + f.min(t - 1)) * k..][..k].to_vec())
            })
            .collect()
    };
    let video: Vec<u8> = (0..s.views)
        .flat_map(|v| {
            (0..total).flat_map(move |f| {
                s.video.bytes().unwrap()[(v * s.frames + f.min(t - 1)) * frame..][..frame].to_vec()
            })
        })
        .collect();
    let mut queries = s.queries.clone();
    for q in queries.chunks_exact_mut(3) {
        q[0] = q[0].min((t - 1) as f32);
    }
    Scene {
        video: video.into(),
        queries,
        intrinsics: Some(pick(s.intrinsics.as_ref().unwrap(), 9)),
        extrinsics: Some(pick(s.extrinsics.as_ref().unwrap(), 16)),
        distortion: None,
        frames: total,
        ..s.clone()
    }
}

#[test]
fn videos_shorter_than_a_step_get_real_tracks() {
    // window_len 8, step 4: the reference returns zeros for T <= 4; mvtap
    // runs one window over the video padded to 8 frames, which is exactly
    // what the reference computes for the padded 8-frame video.
    let s = tiny_scene();
    let t = 3;
    let short = truncated(&s, t, t);
    let padded = truncated(&s, t, 8);
    let tr = tiny_tracker();
    let a = tr.track(&short, &native()).unwrap();
    let b = tr.track(&padded, &native()).unwrap();
    let n = s.points;
    assert!(a.tracks.iter().any(|&x| x != 0.0));
    for v in 0..s.views {
        let got = &a.tracks[v * t * n * 2..(v + 1) * t * n * 2];
        let want = &b.tracks[v * 8 * n * 2..(v * 8 + t) * n * 2];
        assert_close_abs("short video tracks", got, want, 1e-5);
        let got = &a.visibility[v * t * n..(v + 1) * t * n];
        let want = &b.visibility[v * 8 * n..(v * 8 + t) * n];
        assert_close_abs("short video visibility", got, want, 1e-6);
    }
}

#[test]
fn a_query_frame_of_t_marks_not_queried_and_still_runs() {
    let mut s = tiny_scene();
    let tracker = tiny_tracker();
    let queried = tracker.track(&s, &native()).unwrap();
    let t = s.frames as f32;
    // View 1, point 0: not queried in this view (its coordinates are ignored).
    let i = s.points * 3;
    s.queries[i] = t;
    s.queries[i + 1] = 1e4;
    s.queries[i + 2] = -1e4;
    let out = tracker.track(&s, &native()).unwrap();
    assert!(out.tracks.iter().all(|x| x.is_finite()));
    // The run is deterministic (the same input gives the same bits).
    let again = tracker.track(&s, &native()).unwrap();
    assert_eq!(out.tracks, again.tracks);
    assert_eq!(out.visibility, again.visibility);
    // And the mark matters: the run differs from the one where view 1
    // queries the point.
    assert_ne!(out.tracks, queried.tracks);
    s.queries[i + 1] = 1e4;
    s.queries[i + 2] = -1e4;
    // Frame T + 1 is out of range.
    s.queries[i] = t + 1.0;
    assert!(input_error(&s).contains("outside [0, 12]"));
}

#[test]
fn a_resized_run_scales_queries_cameras_and_tracks() {
    // Frames of (2H-1) x (2W-1) whose even pixels are the native frame's:
    // the align_corners=True resize to H x W samples exactly those pixels,
    // and every coordinate scale is exactly 1/2. The resized run therefore
    // sees the native run's inputs bit for bit, and its tracks must be the
    // native tracks doubled (a wrong query, intrinsics or output scale, or
    // a resize reading the odd pixels, breaks the equality).
    let s = tiny_scene();
    let (h, w) = (s.height, s.width);
    let (h2, w2) = (2 * h - 1, 2 * w - 1);
    let mut big = s.clone();
    let mut video = vec![0u8; s.views * s.frames * h2 * w2 * 3];
    for f in 0..s.views * s.frames {
        let src = &s.video.bytes().unwrap()[f * h * w * 3..(f + 1) * h * w * 3];
        let dst = &mut video[f * h2 * w2 * 3..(f + 1) * h2 * w2 * 3];
        for y in 0..h2 {
            for x in 0..w2 {
                for c in 0..3 {
                    dst[(y * w2 + x) * 3 + c] = if y % 2 == 0 && x % 2 == 0 {
                        src[((y / 2) * w + x / 2) * 3 + c]
                    } else {
                        (x * 31 + y * 17 + c * 5) as u8
                    };
                }
            }
        }
    }
    big.video = video.into();
    big.height = h2;
    big.width = w2;
    for q in big.queries.chunks_exact_mut(3) {
        q[1] *= 2.0;
        q[2] *= 2.0;
    }
    for k in big.intrinsics.as_mut().unwrap().chunks_exact_mut(9) {
        for i in [0, 2, 4, 5] {
            k[i] *= 2.0; // fx, cx, fy, cy
        }
    }
    let tracker = tiny_tracker();
    let want = tracker.track(&s, &native()).unwrap();
    let got = tracker
        .track(
            &big,
            &TrackOptions {
                resolution: Resolution::Fixed {
                    height: h,
                    width: w,
                },
                ..native()
            },
        )
        .unwrap();
    let doubled: Vec<f32> = want.tracks.iter().map(|x| 2.0 * x).collect();
    assert_eq!(got.tracks, doubled);
    assert_eq!(got.visibility, want.visibility);
    assert_eq!(got.confidence, want.confidence);
}
