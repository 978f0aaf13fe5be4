//! The bindings' online stream (`mvtap::binding::Engine::online`): over
//! flat arrays, owning what it needs (it outlives its engine), its frames
//! concatenated bit for bit `Engine::track`'s on the same clip, and its
//! errors typed.

mod common;

use common::*;
use mvtap::binding::{Engine, FrameCameraArrays, OnlineArrays, OnlineStream, RunOptions};
use mvtap::tracker::FinalFrame;
use mvtap::{Error, ErrorKind, OnlineError, Resolution, Scene, Tracker, Tracks};

fn tiny_engine() -> (Engine, RunOptions) {
    let case = load_case("mvtap_tiny");
    let engine = Engine::learned(Tracker::with_config(&case.weights, &case.config).unwrap());
    let options = RunOptions {
        iters: case.iters,
        resolution: Resolution::Native,
        ..RunOptions::default()
    };
    (engine, options)
}

fn tiny_scene() -> Scene<'static> {
    Scene::from_npz(&fixture_dir("mvtap_tiny").join("input.npz")).unwrap()
}

/// Frame `t` of every view, `[V][H][W][3]`.
fn frame_bytes(scene: &Scene, t: usize) -> Vec<u8> {
    (0..scene.views)
        .flat_map(|v| scene.frame(v, t).unwrap().to_vec())
        .collect()
}

/// `[V][k]` of frame `t` from a `[V][T][k]` array.
fn per_frame(a: &[f32], scene: &Scene, t: usize, k: usize) -> Vec<f32> {
    let tt = scene.frames;
    (0..scene.views)
        .flat_map(|v| a[(v * tt + t) * k..(v * tt + t + 1) * k].to_vec())
        .collect()
}

fn open(engine: &Engine, scene: &Scene, options: &RunOptions) -> OnlineStream {
    let arrays = OnlineArrays {
        per_frame_cameras: scene.has_cameras(),
        ..OnlineArrays::new(scene.views, scene.height, scene.width, &scene.queries)
    };
    engine.online(&arrays, options).unwrap()
}

/// Pushes every frame of `scene` one at a time, then finishes.
fn run(stream: &mut OnlineStream, scene: &Scene) -> Vec<FinalFrame> {
    let mut out = Vec::new();
    for t in 0..scene.frames {
        let k = scene.intrinsics.as_ref().map(|k| per_frame(k, scene, t, 9));
        let e = scene
            .extrinsics
            .as_ref()
            .map(|e| per_frame(e, scene, t, 16));
        let cams = k.as_ref().zip(e.as_ref()).map(|(k, e)| FrameCameraArrays {
            intrinsics: k,
            extrinsics: e,
            distortion: None,
        });
        out.extend(
            stream
                .push(&frame_bytes(scene, t), cams, &mut || false)
                .unwrap(),
        );
    }
    out.extend(stream.finish(&mut || false).unwrap());
    out
}

/// The frames as `[V][T][N]` tracks.
fn concat(frames: &[FinalFrame], views: usize, points: usize) -> Tracks {
    let t_ = frames.len();
    let mut out = Tracks {
        tracks: vec![0.0; views * t_ * points * 2],
        visibility: vec![0.0; views * t_ * points],
        confidence: vec![0.0; views * t_ * points],
        views,
        frames: t_,
        points,
    };
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.frame, i, "frames in order, each once");
        assert_eq!((f.views, f.points), (views, points));
        for v in 0..views {
            let (src, dst) = (v * points, (v * t_ + i) * points);
            out.tracks[dst * 2..(dst + points) * 2]
                .copy_from_slice(&f.tracks[src * 2..(src + points) * 2]);
            out.visibility[dst..dst + points].copy_from_slice(&f.visibility[src..src + points]);
            out.confidence[dst..dst + points].copy_from_slice(&f.confidence[src..src + points]);
        }
    }
    out
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn online_equals_track_bit_for_bit_and_outlives_the_engine() {
    let (engine, options) = tiny_engine();
    let scene = tiny_scene();
    let offline = engine.track(&scene, &options, &mut |_| false).unwrap();
    let mut stream = open(&engine, &scene, &options);
    // The stream holds the network itself: the engine may go first.
    drop(engine);
    let frames = run(&mut stream, &scene);
    let online = concat(&frames, scene.views, scene.points);
    assert_eq!(bits(&online.tracks), bits(&offline.tracks), "tracks");
    assert_eq!(bits(&online.visibility), bits(&offline.visibility));
    assert_eq!(bits(&online.confidence), bits(&offline.confidence));
    // Used up.
    let e = stream.finish(&mut || false).unwrap_err();
    assert!(matches!(e, Error::Online(OnlineError::Finished)), "{e}");
    let e = stream
        .push(&frame_bytes(&scene, 0), None, &mut || false)
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Input, "{e}");
}

#[test]
fn fixed_cameras_and_added_queries() {
    let (engine, options) = tiny_engine();
    let scene = tiny_scene();
    // Cameras that do not move: frame 0's for the whole clip, offline too.
    let k = per_frame(scene.intrinsics.as_ref().unwrap(), &scene, 0, 9);
    let e = per_frame(scene.extrinsics.as_ref().unwrap(), &scene, 0, 16);
    let mut video = Vec::new();
    for v in 0..scene.views {
        for t in 0..scene.frames {
            video.extend_from_slice(&scene.frame(v, t).unwrap());
        }
    }
    let static_scene = mvtap::binding::SceneArrays {
        intrinsics: Some(&k),
        extrinsics: Some(&e),
        ..mvtap::binding::SceneArrays::new(
            scene.views,
            scene.frames,
            scene.height,
            scene.width,
            &video,
            Some(&scene.queries),
        )
    }
    .scene()
    .unwrap();
    let offline = engine
        .track(&static_scene, &options, &mut |_| false)
        .unwrap();
    // The first point of every view at setup, the rest added after frame 0.
    let n = scene.points;
    let pick = |r: std::ops::Range<usize>| -> Vec<f32> {
        (0..scene.views)
            .flat_map(|v| scene.queries[(v * n + r.start) * 3..(v * n + r.end) * 3].to_vec())
            .collect()
    };
    let first = pick(0..1);
    let arrays = OnlineArrays {
        intrinsics: Some(&k),
        extrinsics: Some(&e),
        ..OnlineArrays::new(scene.views, scene.height, scene.width, &first)
    };
    let mut stream = engine.online(&arrays, &options).unwrap();
    let mut frames = stream
        .push(&frame_bytes(&scene, 0), None, &mut || false)
        .unwrap();
    stream.add_queries(&pick(1..n)).unwrap();
    assert_eq!(stream.points(), n);
    for t in 1..scene.frames {
        frames.extend(
            stream
                .push(&frame_bytes(&scene, t), None, &mut || false)
                .unwrap(),
        );
    }
    frames.extend(stream.finish(&mut || false).unwrap());
    let online = concat(&frames, scene.views, n);
    assert_eq!(bits(&online.tracks), bits(&offline.tracks));
    assert_eq!(bits(&online.visibility), bits(&offline.visibility));
}

#[test]
fn sizes_and_options_are_checked() {
    let (engine, options) = tiny_engine();
    let scene = tiny_scene();
    let (v, h, w) = (scene.views, scene.height, scene.width);
    let q = &scene.queries;
    let err = |a: OnlineArrays, o: &RunOptions| engine.online(&a, o).unwrap_err();
    let e = err(OnlineArrays::new(0, h, w, q), &options);
    assert!(e.to_string().contains("empty online setup"), "{e}");
    let e = err(OnlineArrays::new(usize::MAX, h, w, q), &options);
    assert!(e.to_string().contains("overflows"), "{e}");
    let e = err(OnlineArrays::new(v, h, w, &q[..4]), &options);
    assert!(e.to_string().contains("queries have 4 values"), "{e}");
    let k = vec![0f32; 9 * v];
    let e = err(
        OnlineArrays {
            intrinsics: Some(&k),
            ..OnlineArrays::new(v, h, w, q)
        },
        &options,
    );
    assert!(e.to_string().contains("together"), "{e}");
    let ext = vec![0f32; 16 * v];
    let e = err(
        OnlineArrays {
            intrinsics: Some(&k[1..]),
            extrinsics: Some(&ext),
            ..OnlineArrays::new(v, h, w, q)
        },
        &options,
    );
    assert!(e.to_string().contains("intrinsics have 17 values"), "{e}");
    // The MV-TAP fixture uses the camera embedding.
    let e = err(OnlineArrays::new(v, h, w, q), &options);
    assert!(e.to_string().contains("needs cameras"), "{e}");
    let backward = RunOptions {
        backward: true,
        ..options
    };
    let e = err(OnlineArrays::new(v, h, w, q), &backward);
    assert!(matches!(e, Error::InvalidOption { .. }), "{e}");

    let mut stream = open(&engine, &scene, &options);
    let e = stream.push(&[0u8; 5], None, &mut || false).unwrap_err();
    assert!(e.to_string().contains("frames have 5 bytes"), "{e}");
    let frame = frame_bytes(&scene, 0);
    let e = stream.push(&frame, None, &mut || false).unwrap_err();
    assert!(
        matches!(e, Error::Online(OnlineError::Cameras { .. })),
        "{e}"
    );
    let cams = FrameCameraArrays {
        intrinsics: &k[..9],
        extrinsics: &ext,
        distortion: None,
    };
    let e = stream.push(&frame, Some(cams), &mut || false).unwrap_err();
    assert!(e.to_string().contains("cameras of frame 0"), "{e}");
    let e = stream.finish(&mut || false).unwrap_err();
    assert!(matches!(e, Error::Online(OnlineError::NoFrames)), "{e}");
}

#[test]
fn cancellation_before_and_during_a_push() {
    let (engine, options) = tiny_engine();
    let scene = tiny_scene();
    let mut stream = open(&engine, &scene, &options);
    let k = per_frame(scene.intrinsics.as_ref().unwrap(), &scene, 0, 9);
    let e = per_frame(scene.extrinsics.as_ref().unwrap(), &scene, 0, 16);
    let cams = FrameCameraArrays {
        intrinsics: &k,
        extrinsics: &e,
        distortion: None,
    };
    let frame = frame_bytes(&scene, 0);
    let err = stream.push(&frame, Some(cams), &mut || true).unwrap_err();
    assert!(matches!(err, Error::Cancelled));
    assert_eq!(stream.frames_pushed(), 0);
    // A push whose work completes returns its frames (none before the
    // first window) even when asked to stop late.
    let mut calls = 0;
    let mut late = || {
        calls += 1;
        calls > 1
    };
    assert!(stream
        .push(&frame, Some(cams), &mut late)
        .unwrap()
        .is_empty());
    for _ in 1..7 {
        stream.push(&frame, Some(cams), &mut || false).unwrap();
    }
    // Frame 7 runs the first window (8 frames): stopped there, the stream
    // is refused afterwards.
    let mut calls = 0;
    let err = stream
        .push(&frame, Some(cams), &mut || {
            calls += 1;
            calls > 1
        })
        .unwrap_err();
    assert!(matches!(err, Error::Cancelled), "{err}");
    let err = stream.finish(&mut || false).unwrap_err();
    assert!(err.to_string().contains("cancelled"), "{err}");
}

#[test]
fn weight_free_opens_or_refuses_cleanly() {
    let scene = tiny_scene();
    let engine = Engine::weight_free();
    let arrays = OnlineArrays {
        per_frame_cameras: true,
        ..OnlineArrays::new(scene.views, scene.height, scene.width, &scene.queries)
    };
    match engine.online(&arrays, &RunOptions::default()) {
        // A tracker with an online mode streams every frame back once.
        Ok(mut stream) => {
            let frames = run(&mut stream, &scene);
            concat(&frames, scene.views, scene.points);
        }
        Err(e) => {
            assert!(
                matches!(e, Error::Online(OnlineError::Unsupported { .. })),
                "{e}"
            );
            assert_eq!(e.kind(), ErrorKind::Argument);
        }
    }
}
