//! The weight-free tracker online: every frame final when pushed, the
//! chunking of the pushes irrelevant, per-view Lucas-Kanade online equal to
//! the offline forward pass from each query frame on, queries accepted
//! until their frame is pushed, typed errors, and `mvtap track --online`
//! without weights.

mod common;

use std::path::Path;
use std::process::Command;

use common::{output_ok, write_frame0_cameras};
use mvtap::klt::{track_klt, KltParams};
use mvtap::synth::{generate, QueryMode, SynthParams, SynthScene};
use mvtap::tracker::{
    replay_online, FinalFrame, FrameCameras, Klt, KltOccluded, OnlineCameras, OnlineSetup,
    WeightFree,
};
use mvtap::{Error, OnlineError, PointTracker, Scene, TrackOptions};

fn scene(seed: u64, query_mode: QueryMode) -> SynthScene {
    generate(&SynthParams {
        seed,
        views: 3,
        frames: 12,
        height: 48,
        width: 64,
        points: 10,
        supersample: 1,
        query_mode,
        ..SynthParams::default()
    })
    .unwrap()
}

fn frame_cameras(scene: &Scene, t: usize) -> FrameCameras {
    let (k, e) = (
        scene.intrinsics.as_ref().unwrap(),
        scene.extrinsics.as_ref().unwrap(),
    );
    let tt = scene.frames;
    let pick = |a: &[f32], len: usize| -> Vec<f32> {
        (0..scene.views)
            .flat_map(|v| a[(v * tt + t) * len..(v * tt + t + 1) * len].to_vec())
            .collect()
    };
    FrameCameras {
        intrinsics: pick(k, 9),
        extrinsics: pick(e, 16),
        distortion: scene.distortion.as_ref().map(|d| pick(d, 5)),
    }
}

fn setup(scene: &Scene, cameras: OnlineCameras) -> OnlineSetup {
    OnlineSetup {
        views: scene.views,
        height: scene.height,
        width: scene.width,
        points: scene.points,
        queries: scene.queries.clone(),
        cameras,
    }
}

/// The frames of `scene` pushed `chunk` at a time (cameras per frame when
/// `cameras`); every frame returned, in push order.
fn run_chunked(
    tracker: &dyn PointTracker,
    scene: &Scene,
    chunk: usize,
    cameras: bool,
) -> Vec<FinalFrame> {
    let kind = if cameras {
        OnlineCameras::PerFrame
    } else {
        OnlineCameras::None
    };
    let mut session = tracker
        .online(setup(scene, kind), &TrackOptions::default())
        .unwrap();
    let owned: Vec<Vec<Vec<u8>>> = (0..scene.frames)
        .map(|t| {
            (0..scene.views)
                .map(|v| scene.frame(v, t).unwrap().to_vec())
                .collect()
        })
        .collect();
    let mut out = Vec::new();
    let mut t0 = 0;
    while t0 < scene.frames {
        let t1 = (t0 + chunk).min(scene.frames);
        let frames: Vec<Vec<&[u8]>> = owned[t0..t1]
            .iter()
            .map(|f| f.iter().map(Vec::as_slice).collect())
            .collect();
        let cams: Option<Vec<FrameCameras>> =
            cameras.then(|| (t0..t1).map(|t| frame_cameras(scene, t)).collect());
        let got = session.push_chunk(&frames, cams.as_deref()).unwrap();
        // No delay: a push returns exactly the frames it brought.
        assert_eq!(
            got.iter().map(|f| f.frame).collect::<Vec<_>>(),
            (t0..t1).collect::<Vec<_>>()
        );
        out.extend(got);
        t0 = t1;
    }
    assert!(session.finish().unwrap().is_empty());
    out
}

#[test]
fn pushes_of_1_3_and_8_frames_give_the_same_frames_once_each_in_order() {
    let s = scene(31, QueryMode::Random);
    let sc = s.scene();
    let tracker = WeightFree::default();
    let one = run_chunked(&tracker, &sc, 1, true);
    assert_eq!(
        one.iter().map(|f| f.frame).collect::<Vec<_>>(),
        (0..sc.frames).collect::<Vec<_>>()
    );
    for f in &one {
        assert_eq!((f.views, f.points), (sc.views, sc.points));
        assert!(f.tracks.iter().all(|x| x.is_finite()));
        assert!(f
            .visibility
            .iter()
            .chain(&f.confidence)
            .all(|p| (0.0..=1.0).contains(p)));
    }
    for chunk in [3, 8] {
        assert_eq!(
            run_chunked(&tracker, &sc, chunk, true),
            one,
            "chunk {chunk}"
        );
    }
    // Without cameras (per-view Lucas-Kanade) too.
    let one = run_chunked(&tracker, &sc, 1, false);
    assert_eq!(run_chunked(&tracker, &sc, 3, false), one);
    assert_eq!(run_chunked(&tracker, &sc, 8, false), one);
}

#[test]
fn queries_sit_on_their_query_frames_and_the_replay_gathers_every_frame() {
    let s = scene(32, QueryMode::Random);
    let sc = s.scene();
    let tracks = replay_online(&WeightFree::default(), &sc, &TrackOptions::default()).unwrap();
    let n = sc.points;
    for v in 0..sc.views {
        for p in 0..n {
            let q = &sc.queries[(v * n + p) * 3..][..3];
            if q[0] as usize >= sc.frames {
                continue; // not queried in this view
            }
            let i = tracks.index(v, q[0] as usize, p);
            assert_eq!(
                [tracks.tracks[2 * i], tracks.tracks[2 * i + 1]],
                [q[1], q[2]]
            );
            assert_eq!((tracks.visibility[i], tracks.confidence[i]), (1.0, 1.0));
            // Before its query frame a point is not tracked (no backward
            // pass): never called visible.
            for f in 0..q[0] as usize {
                assert_eq!(tracks.visibility[tracks.index(v, f, p)], 0.0);
            }
        }
    }
}

#[test]
fn per_view_online_is_the_offline_forward_pass_from_each_query_frame() {
    let s = scene(33, QueryMode::Random);
    let sc = s.scene();
    let klt = Klt::default();
    let offline = track_klt(&sc, &KltParams::default()).unwrap();
    let online = run_chunked(&klt, &sc, 1, false);
    let n = sc.points;
    let mut compared = 0;
    for f in &online {
        for v in 0..sc.views {
            for p in 0..n {
                let qt = sc.queries[(v * n + p) * 3] as usize;
                if f.frame < qt {
                    continue;
                }
                let (i, j) = (offline.index(v, f.frame, p), v * n + p);
                assert_eq!(
                    (f.tracks[2 * j], f.tracks[2 * j + 1]),
                    (offline.tracks[2 * i], offline.tracks[2 * i + 1]),
                    "view {v} frame {} point {p}",
                    f.frame
                );
                assert_eq!(f.visibility[j], offline.visibility[i]);
                assert_eq!(f.confidence[j], offline.confidence[i]);
                compared += 1;
            }
        }
    }
    assert!(compared > sc.views * n * 2, "{compared} entries compared");
}

/// `[V][M][3]` queries of points `range` of every view.
fn query_slice(queries: &[f32], views: usize, n: usize, range: std::ops::Range<usize>) -> Vec<f32> {
    (0..views)
        .flat_map(|v| queries[(v * n + range.start) * 3..(v * n + range.end) * 3].to_vec())
        .collect()
}

/// `scene`'s frames pushed one at a time into a session whose setup has
/// the first `initial` points of every view; the rest are added after
/// `added_at` frames (the first push refused when one of them is at an
/// earlier frame is checked by the caller).
fn run_with_late_queries(
    tracker: &dyn PointTracker,
    s: &SynthScene,
    scene: &Scene,
    cameras: bool,
    initial: usize,
    added_at: usize,
) -> Vec<FinalFrame> {
    let (v, n) = (scene.views, scene.points);
    let kind = if cameras {
        OnlineCameras::PerFrame
    } else {
        OnlineCameras::None
    };
    let mut first = setup(scene, kind);
    first.points = initial;
    first.queries = query_slice(&scene.queries, v, n, 0..initial);
    let late = query_slice(&scene.queries, v, n, initial..n);
    let mut session = tracker.online(first, &TrackOptions::default()).unwrap();
    let mut out = Vec::new();
    for t in 0..scene.frames {
        if t == added_at {
            if added_at > 0 {
                // A query at a frame already pushed is refused, naming both.
                let mut passed = late.clone();
                passed[0] = (added_at - 1) as f32;
                let e = session.add_queries(&passed).unwrap_err();
                assert!(
                    matches!(
                        e,
                        Error::Online(OnlineError::QueryFramePassed { query_frame, pushed })
                            if query_frame == added_at - 1 && pushed == added_at
                    ),
                    "{e}"
                );
                assert_eq!(session.points(), initial);
            }
            session.add_queries(&late).unwrap();
            assert_eq!(session.points(), n);
        }
        let frames: Vec<&[u8]> = (0..v).map(|view| s.frame(view, t)).collect();
        let cams = cameras.then(|| frame_cameras(scene, t));
        let mut got = session.push(&frames, cams.as_ref()).unwrap();
        assert_eq!(got.len(), 1);
        out.push(got.remove(0));
    }
    out
}

#[test]
fn a_query_is_accepted_until_its_frame_is_pushed() {
    let s = scene(34, QueryMode::First);
    let sc = s.scene();
    let (v, n, late_t) = (sc.views, sc.points, 6);
    // The last 3 points of every view start at frame 6.
    let mut queries = sc.queries.clone();
    for view in 0..v {
        for p in n - 3..n {
            let i = (view * n + p) * 3;
            let gt = &s.gt_tracks[((view * sc.frames + late_t) * n + p) * 2..][..2];
            queries[i] = late_t as f32;
            queries[i + 1] = gt[0].clamp(0.0, sc.width as f32 - 1.0);
            queries[i + 2] = gt[1].clamp(0.0, sc.height as f32 - 1.0);
        }
    }
    let all = Scene {
        queries,
        ..sc.clone()
    };
    // Per view, points are independent: adding the late ones just before
    // their frame gives what the session with every query at the start
    // gives, from that frame on; before it, the first points' tracks.
    let klt = Klt::default();
    let whole = run_chunked(&klt, &all, 1, false);
    let late = run_with_late_queries(&klt, &s, &all, false, n - 3, late_t);
    assert_eq!(late[late_t..], whole[late_t..]);
    for (got, want) in late[..late_t].iter().zip(&whole[..late_t]) {
        assert_eq!(got.points, n - 3);
        for view in 0..v {
            for p in 0..n - 3 {
                let (i, j) = (view * (n - 3) + p, view * n + p);
                assert_eq!(got.tracks[2 * i..2 * i + 2], want.tracks[2 * j..2 * j + 2]);
                assert_eq!(got.visibility[i], want.visibility[j]);
                assert_eq!(got.confidence[i], want.confidence[j]);
            }
        }
    }
    // With the occlusion model the points share evidence (neighbours, the
    // z-buffer, a neighbour radius from the point count), so the exact
    // check is for queries added before the first push; added later they
    // are accepted and start on their query.
    let tracker = WeightFree::default();
    let whole = run_chunked(&tracker, &all, 1, true);
    assert_eq!(
        run_with_late_queries(&tracker, &s, &all, true, n - 3, 0),
        whole
    );
    let late = run_with_late_queries(&tracker, &s, &all, true, n - 3, late_t);
    for view in 0..v {
        for p in n - 3..n {
            let (i, q) = (view * n + p, &all.queries[(view * n + p) * 3..][..3]);
            assert_eq!(late[late_t].tracks[2 * i..2 * i + 2], q[1..3]);
            assert_eq!(late[late_t].visibility[i], 1.0);
        }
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
    let s = scene(35, QueryMode::First);
    let sc = s.scene();
    let (v, h, w) = (sc.views, sc.height, sc.width);
    let tracker = WeightFree::default();
    let mut session = tracker
        .online(
            setup(&sc, OnlineCameras::PerFrame),
            &TrackOptions::default(),
        )
        .unwrap();
    let cams = frame_cameras(&sc, 0);
    let frames: Vec<&[u8]> = (0..v).map(|view| s.frame(view, 0)).collect();
    // Wrong frame size.
    let mut short = frames.clone();
    short[1] = &frames[1][..10];
    let e = online_error(session.push(&short, Some(&cams)).unwrap_err());
    assert!(
        matches!(e, OnlineError::FrameSize { frame: 0, view: 1, found: 10, expected, .. } if expected == h * w * 3),
        "{e}"
    );
    // A view missing.
    let e = online_error(session.push(&frames[..v - 1], Some(&cams)).unwrap_err());
    assert_eq!(
        e,
        OnlineError::ViewCount {
            frame: 0,
            found: v - 1,
            expected: v
        }
    );
    // No cameras where they come per frame.
    let e = online_error(session.push(&frames, None).unwrap_err());
    assert_eq!(
        e,
        OnlineError::Cameras {
            frame: 0,
            pushed: false
        }
    );
    // Nothing was pushed by the refused calls.
    assert_eq!(session.frames_pushed(), 0);
    assert_eq!(session.push(&frames, Some(&cams)).unwrap()[0].frame, 0);
    assert!(session.finish().unwrap().is_empty());
    // After finish.
    let e = online_error(session.push(&frames, Some(&cams)).unwrap_err());
    assert_eq!(e, OnlineError::Finished);
    assert_eq!(
        online_error(session.finish().unwrap_err()),
        OnlineError::Finished
    );
    // The occlusion tracker needs cameras; a window larger than the frame
    // is refused at setup.
    let e = KltOccluded::default()
        .online(setup(&sc, OnlineCameras::None), &TrackOptions::default())
        .err()
        .unwrap();
    assert!(
        matches!(&e, Error::Input(m) if m.contains("needs cameras")),
        "{e}"
    );
    let small = Klt {
        params: KltParams {
            window: 101,
            ..KltParams::default()
        },
    };
    let e = small
        .online(setup(&sc, OnlineCameras::None), &TrackOptions::default())
        .err()
        .unwrap();
    assert!(matches!(&e, Error::Input(m) if m.contains("window")), "{e}");
}

fn write_png(path: &Path, rgb: &[u8], w: usize, h: usize) {
    image::RgbImage::from_raw(w as u32, h as u32, rgb.to_vec())
        .unwrap()
        .save_with_format(path, image::ImageFormat::Png)
        .unwrap();
}

#[test]
fn mvtap_track_online_runs_the_weight_free_default() {
    let s = scene(36, QueryMode::Random);
    let sc = s.scene();
    let (v_, t_, n_, h, w) = (sc.views, sc.frames, sc.points, sc.height, sc.width);
    let dir = std::env::temp_dir().join(format!("mvtap-online-wf-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let frames = dir.join("frames");
    for v in 0..v_ {
        let d = frames.join(format!("cam{v}"));
        std::fs::create_dir_all(&d).unwrap();
        for t in 0..t_ {
            write_png(&d.join(format!("{t}.png")), s.frame(v, t), w, h);
        }
    }
    // Static cameras (frame 0's), queries at half pixels (exact in text).
    let cams = dir.join("cameras.json");
    write_frame0_cameras(&sc, &cams);
    let mut q = String::from("view,t,x,y,point\n");
    let mut queries = Vec::new();
    for v in 0..v_ {
        for p in 0..n_ {
            let t = (p * 3 + v) % t_;
            let (x, y) = (4.5 + 5.0 * p as f32, 6.5 + 3.0 * p as f32);
            q += &format!("cam{v},{t},{x},{y},{p}\n");
            queries.extend([t as f32, x, y]);
        }
    }
    let qfile = dir.join("queries.csv");
    std::fs::write(&qfile, q).unwrap();
    let out = output_ok(
        Command::new(env!("CARGO_BIN_EXE_mvtap"))
            .args(["track", "--quiet", "--online", "--idle-timeout", "1"])
            .arg("--video")
            .arg(&frames)
            .arg("--queries")
            .arg(&qfile)
            .arg("--cameras")
            .arg(&cams)
            .args(["--output", "-"]),
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], mvtap::track_files::CSV_HEADER);
    assert_eq!(lines.len(), 1 + v_ * t_ * n_);
    // The library's session on the same frames, cameras and queries.
    let fixed = frame_cameras(&sc, 0);
    let setup = OnlineSetup {
        views: v_,
        height: h,
        width: w,
        points: n_,
        queries,
        cameras: OnlineCameras::Fixed(fixed),
    };
    let tracker = WeightFree::default();
    let mut session = tracker.online(setup, &TrackOptions::default()).unwrap();
    let mut want = vec![mvtap::track_files::CSV_HEADER.to_string()];
    for t in 0..t_ {
        let f: Vec<&[u8]> = (0..v_).map(|v| s.frame(v, t)).collect();
        for fr in session.push(&f, None).unwrap() {
            for v in 0..v_ {
                for p in 0..n_ {
                    let i = v * n_ + p;
                    let visible = fr.visibility[i] * fr.confidence[i] > 0.6;
                    want.push(format!(
                        "{v},{},{p},{},{},{},{},{}",
                        fr.frame,
                        fr.tracks[2 * i],
                        fr.tracks[2 * i + 1],
                        u8::from(visible),
                        fr.visibility[i],
                        fr.confidence[i]
                    ));
                }
            }
        }
    }
    assert_eq!(lines, want);
    std::fs::remove_dir_all(&dir).ok();
}
