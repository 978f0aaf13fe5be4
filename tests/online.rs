//! Online sessions: the frames they return, concatenated, are bit for bit
//! what `track` gives on the whole clip (golden fixtures and synthetic
//! scenes, pushes of 1, 3 and 8 frames, queries added while allowed), and
//! their errors are typed.

mod common;

use common::*;
use mvtap::synth::{generate, QueryMode, SynthParams, SynthScene};
use mvtap::tracker::{FinalFrame, FrameCameras, OnlineCameras, OnlineSetup};
use mvtap::weights::load_safetensors_file;
use mvtap::{
    Error, OnlineError, PointTracker, Precision, Resolution, Scene, TrackOptions, Tracker, Tracks,
};

fn frame_cameras(scene: &Scene, t: usize) -> Option<FrameCameras> {
    let (k, e) = (scene.intrinsics.as_ref()?, scene.extrinsics.as_ref()?);
    let tt = scene.frames;
    let pick = |a: &[f32], len: usize| -> Vec<f32> {
        (0..scene.views)
            .flat_map(|v| a[(v * tt + t) * len..(v * tt + t + 1) * len].to_vec())
            .collect()
    };
    Some(FrameCameras {
        intrinsics: pick(k, 9),
        extrinsics: pick(e, 16),
        distortion: scene.distortion.as_ref().map(|d| pick(d, 5)),
    })
}

/// `[V][N][3]` queries of points `range` of every view.
fn query_slice(scene: &Scene, range: std::ops::Range<usize>) -> Vec<f32> {
    let n = scene.points;
    (0..scene.views)
        .flat_map(|v| scene.queries[(v * n + range.start) * 3..(v * n + range.end) * 3].to_vec())
        .collect()
}

/// Runs `scene` through an online session in pushes of `chunk` frames; the
/// first `initial` points of every view are in the setup, the rest added
/// after the first chunk. Returns the frames concatenated as `Tracks`.
fn track_online(
    tracker: &dyn PointTracker,
    scene: &Scene,
    options: &TrackOptions,
    chunk: usize,
    initial: usize,
) -> Tracks {
    let (v, t_, n) = (scene.views, scene.frames, scene.points);
    let per_frame = scene.has_cameras();
    let setup = OnlineSetup {
        views: v,
        height: scene.height,
        width: scene.width,
        points: initial,
        queries: query_slice(scene, 0..initial),
        cameras: if per_frame {
            OnlineCameras::PerFrame
        } else {
            OnlineCameras::None
        },
    };
    let mut session = tracker.online(setup, options).unwrap();
    let mut finals: Vec<FinalFrame> = Vec::new();
    let owned: Vec<Vec<Vec<u8>>> = (0..t_)
        .map(|t| {
            (0..v)
                .map(|vi| scene.frame(vi, t).unwrap().to_vec())
                .collect()
        })
        .collect();
    let mut t0 = 0;
    while t0 < t_ {
        let t1 = (t0 + chunk).min(t_);
        let frames: Vec<Vec<&[u8]>> = owned[t0..t1]
            .iter()
            .map(|f| f.iter().map(|b| b.as_slice()).collect())
            .collect();
        let cams: Option<Vec<FrameCameras>> =
            per_frame.then(|| (t0..t1).map(|t| frame_cameras(scene, t).unwrap()).collect());
        finals.extend(session.push_chunk(&frames, cams.as_deref()).unwrap());
        if t0 == 0 && initial < n {
            session
                .add_queries(&query_slice(scene, initial..n))
                .unwrap();
        }
        t0 = t1;
    }
    finals.extend(session.finish().unwrap());
    assert_eq!(finals.len(), t_, "every frame returned once");
    let mut out = Tracks {
        tracks: vec![0.0; v * t_ * n * 2],
        visibility: vec![0.0; v * t_ * n],
        confidence: vec![0.0; v * t_ * n],
        views: v,
        frames: t_,
        points: n,
    };
    for (i, f) in finals.iter().enumerate() {
        assert_eq!(f.frame, i, "frames returned in order");
        assert_eq!(f.points, n);
        for vi in 0..v {
            let (src, dst) = (vi * n, (vi * t_ + f.frame) * n);
            out.tracks[dst * 2..(dst + n) * 2].copy_from_slice(&f.tracks[src * 2..(src + n) * 2]);
            out.visibility[dst..dst + n].copy_from_slice(&f.visibility[src..src + n]);
            out.confidence[dst..dst + n].copy_from_slice(&f.confidence[src..src + n]);
        }
    }
    out
}

fn assert_bits(what: &str, a: &Tracks, b: &Tracks) {
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.tracks), bits(&b.tracks), "{what}: tracks");
    assert_eq!(
        bits(&a.visibility),
        bits(&b.visibility),
        "{what}: visibility"
    );
    assert_eq!(
        bits(&a.confidence),
        bits(&b.confidence),
        "{what}: confidence"
    );
}

/// Offline, then online for pushes of 1, 3 and 8 frames: bit-identical.
fn check_identity(what: &str, tracker: &dyn PointTracker, scene: &Scene, options: &TrackOptions) {
    let offline = tracker
        .track(scene, options, &mut mvtap::tracker::NoObserver)
        .unwrap();
    for chunk in [1, 3, 8] {
        // Some queries added after the first push (still before any window).
        let initial = if chunk == 3 {
            scene.points / 2 + 1
        } else {
            scene.points
        };
        let online = track_online(tracker, scene, options, chunk, initial.min(scene.points));
        assert_bits(&format!("{what}, pushes of {chunk}"), &online, &offline);
    }
}

fn fixture_tracker(name: &str) -> (Tracker, usize) {
    let case = load_case(name);
    (
        Tracker::with_config(&case.weights, &case.config).unwrap(),
        case.iters,
    )
}

fn check_fixture(name: &str, precision: Precision) {
    let (tracker, iters) = fixture_tracker(name);
    let scene = Scene::from_npz(&fixture_dir(name).join("input.npz")).unwrap();
    let options = TrackOptions {
        iters,
        resolution: Resolution::Native,
        precision,
    };
    check_identity(&format!("{name} {precision:?}"), &tracker, &scene, &options);
}

#[test]
fn mvtap_full_online_equals_offline() {
    check_fixture("mvtap_full", Precision::Exact);
}

#[test]
fn mvtap_tiny_fixtures_online_equal_offline() {
    for name in ["mvtap_tiny", "mvtap_tiny_noview", "mvtap_tiny_zeros"] {
        check_fixture(name, Precision::Exact);
    }
    check_fixture("mvtap_tiny", Precision::Fast);
}

#[test]
fn cotracker3_online_equals_offline() {
    check_fixture("cotracker3_full", Precision::Exact);
}

fn tiny_tracker() -> Tracker {
    let case = load_case("mvtap_tiny");
    Tracker::with_config(&case.weights, &case.config).unwrap()
}

fn synth_scene(seed: u64, frames: usize) -> SynthScene {
    generate(&SynthParams {
        seed,
        views: 2,
        frames,
        height: 48,
        width: 64,
        points: 6,
        supersample: 1,
        query_mode: QueryMode::Random,
        ..SynthParams::default()
    })
    .unwrap()
}

#[test]
fn synth_scenes_online_equal_offline() {
    // mvtap_tiny's window is 8 (step 4): lengths around the window edges
    // (shorter than a window, one window, between, several windows).
    let tracker = tiny_tracker();
    let lengths = [5, 8, 9, 12, 13, 19, 22, 27];
    for (i, &frames) in lengths.iter().enumerate() {
        let s = synth_scene(9600 + i as u64, frames);
        let scene = s.scene();
        let qframes: std::collections::BTreeSet<usize> =
            scene.queries.chunks(3).map(|q| q[0] as usize).collect();
        assert!(
            qframes.len() >= 3.min(frames),
            "queries at many frames: {qframes:?}"
        );
        let options = TrackOptions {
            iters: 2,
            resolution: if i % 2 == 0 {
                Resolution::Native
            } else {
                // Resized to the model's 96x128 and mapped back.
                Resolution::Model
            },
            precision: Precision::Exact,
        };
        check_identity(
            &format!("synth {i} ({frames} frames)"),
            &tracker,
            &scene,
            &options,
        );
    }
}

/// A session on a small synthetic scene, and its frames.
struct Small {
    scene: SynthScene,
}

impl Small {
    fn new() -> Self {
        Self {
            scene: synth_scene(9700, 12),
        }
    }
    fn setup(&self) -> OnlineSetup {
        let sc = self.scene.scene();
        OnlineSetup {
            views: sc.views,
            height: sc.height,
            width: sc.width,
            points: sc.points,
            queries: sc.queries.clone(),
            cameras: OnlineCameras::Fixed(frame_cameras(&sc, 0).unwrap()),
        }
    }
    fn frame(&self, t: usize) -> Vec<&[u8]> {
        (0..2).map(|v| self.scene.frame(v, t)).collect()
    }
}

fn online_error(e: Error) -> OnlineError {
    match e {
        Error::Online(o) => o,
        other => panic!("expected an online error, got {other}"),
    }
}

#[test]
fn errors_are_typed() {
    let tracker = tiny_tracker();
    let small = Small::new();
    let options = TrackOptions {
        iters: 1,
        resolution: Resolution::Native,
        ..Default::default()
    };
    let mut s = tracker.online(small.setup(), &options).unwrap();
    // Wrong frame size.
    let short = vec![0u8; 10];
    let mut f = small.frame(0);
    f[1] = &short;
    let e = online_error(s.push(&f, None).unwrap_err());
    assert!(
        matches!(e, OnlineError::FrameSize { frame: 0, view: 1, found: 10, expected, .. } if expected == 48 * 64 * 3),
        "{e:?}"
    );
    // A missing view.
    let e = online_error(s.push(&small.frame(0)[..1], None).unwrap_err());
    assert_eq!(
        e,
        OnlineError::ViewCount {
            frame: 0,
            found: 1,
            expected: 2
        }
    );
    // Cameras pushed to a session with fixed cameras.
    let cams = frame_cameras(&small.scene.scene(), 0).unwrap();
    let e = online_error(s.push(&small.frame(0), Some(&cams)).unwrap_err());
    assert_eq!(
        e,
        OnlineError::Cameras {
            frame: 0,
            pushed: true
        }
    );
    // Errors pushed nothing; queries may be added until the first window.
    for t in 0..7 {
        assert!(s.push(&small.frame(t), None).unwrap().is_empty());
    }
    s.add_queries(&[3.0, 10.0, 10.0, 3.0, 20.0, 20.0]).unwrap();
    assert_eq!(s.points(), 7);
    // A query outside the frame is an input error naming it.
    let e = s
        .add_queries(&[3.0, 100.0, 10.0, 3.0, 20.0, 20.0])
        .unwrap_err();
    assert!(e.to_string().contains("query 7 of view 0"), "{e}");
    // Frame 7 completes the first window: frames 0..4 are final.
    let out = s.push(&small.frame(7), None).unwrap();
    assert_eq!(
        out.iter().map(|f| f.frame).collect::<Vec<_>>(),
        [0, 1, 2, 3]
    );
    assert!(out
        .iter()
        .all(|f| f.points == 7 && f.tracks.len() == 2 * 7 * 2));
    // A late query.
    let e = online_error(
        s.add_queries(&[9.0, 10.0, 10.0, 9.0, 20.0, 20.0])
            .unwrap_err(),
    );
    assert_eq!(
        e,
        OnlineError::LateQuery {
            first_window_frame: 7
        }
    );
    let rest = s.finish().unwrap();
    assert_eq!(
        rest.iter().map(|f| f.frame).collect::<Vec<_>>(),
        [4, 5, 6, 7]
    );
    // Push, add and finish after finish.
    for e in [
        s.push(&small.frame(8), None).unwrap_err(),
        s.add_queries(&[9.0, 10.0, 10.0, 9.0, 20.0, 20.0])
            .unwrap_err(),
        s.finish().unwrap_err(),
    ] {
        assert_eq!(online_error(e), OnlineError::Finished);
    }
}

#[test]
fn setup_and_camera_errors() {
    let tracker = tiny_tracker();
    let small = Small::new();
    let options = TrackOptions {
        iters: 1,
        resolution: Resolution::Native,
        ..Default::default()
    };
    // Per-frame cameras missing from a push.
    let mut setup = small.setup();
    setup.cameras = OnlineCameras::PerFrame;
    let mut s = tracker.online(setup, &options).unwrap();
    let e = online_error(s.push(&small.frame(0), None).unwrap_err());
    assert_eq!(
        e,
        OnlineError::Cameras {
            frame: 0,
            pushed: false
        }
    );
    // Cameras that are not rigid.
    let mut cams = frame_cameras(&small.scene.scene(), 0).unwrap();
    cams.extrinsics[0] = 3.0;
    let e = s.push(&small.frame(0), Some(&cams)).unwrap_err();
    assert!(matches!(e, Error::Input(_)), "{e}");
    // Finishing before any frame.
    assert_eq!(online_error(s.finish().unwrap_err()), OnlineError::NoFrames);
    // The camera embedding needs cameras.
    let mut setup = small.setup();
    setup.cameras = OnlineCameras::None;
    assert!(matches!(
        tracker.online(setup, &options),
        Err(Error::Input(_))
    ));
    // Queries of the wrong length.
    let mut setup = small.setup();
    setup.queries.pop();
    let e = tracker.online(setup, &options).err().unwrap();
    assert!(e.to_string().contains("queries have"), "{e}");
    // An unresizable size at native resolution.
    let mut setup = small.setup();
    setup.height = 50;
    assert!(matches!(
        tracker.online(setup, &options),
        Err(Error::Input(_))
    ));
}

#[test]
fn weights_file_tracker_online() {
    // The tiny fixture's own weights file, as a user would load it.
    let w = load_safetensors_file(&fixture_dir("mvtap_tiny").join("weights.safetensors")).unwrap();
    let tracker = Tracker::with_config(&w, &load_case("mvtap_tiny").config).unwrap();
    let small = Small::new();
    let options = TrackOptions {
        iters: 1,
        resolution: Resolution::Native,
        ..Default::default()
    };
    let mut s = tracker.online(small.setup(), &options).unwrap();
    let mut n = 0;
    for t in 0..12 {
        n += s.push(&small.frame(t), None).unwrap().len();
    }
    n += s.finish().unwrap().len();
    assert_eq!(n, 12);
}
