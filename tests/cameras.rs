//! Camera files: a synthetic scene's cameras written by these tests as
//! COLMAP text, OpenCV YAML and mvtap JSON (both conventions) read back to
//! the same K and extrinsics and track to the same results as the scene's
//! own cameras; lens distortion; every error names its file.

mod common;

use std::path::{Path, PathBuf};

use common::fixture_dir;
use glam::DVec2;
use mvtap::geometry::triangulate::triangulate_dlt;
use mvtap::geometry::{Distortion, PinholeCamera};
use mvtap::io::cameras::{detect_format, read_cameras, CameraArrays, CameraFormat, CameraRequest};
use mvtap::synth::{generate, SynthParams, SynthScene};
use mvtap::tracker::{NoObserver, WeightFree};
use mvtap::{OwnedScene, PointTracker, Resolution, TrackOptions, Tracker, Tracks};

fn synth(moving: bool) -> SynthScene {
    generate(&SynthParams {
        seed: 7,
        views: 3,
        frames: 10,
        height: 64,
        width: 64,
        points: 12,
        moving_cameras: moving,
        supersample: 1,
        ..SynthParams::default()
    })
    .unwrap()
}

const VIEWS: [&str; 3] = ["cam_a", "cam_b", "cam_c"];

fn view_names() -> Vec<String> {
    VIEWS.iter().map(|s| s.to_string()).collect()
}

fn frame_files(frames: usize) -> Vec<Vec<String>> {
    (0..VIEWS.len())
        .map(|_| (0..frames).map(|f| format!("{f:06}.png")).collect())
        .collect()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mvtap-cameras-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn read(path: &Path, s: &SynthScene) -> Result<CameraArrays, String> {
    let views = view_names();
    let files = frame_files(s.params.frames);
    read_cameras(
        path,
        &CameraRequest {
            views: &views,
            frame_files: &files,
            frames: s.params.frames,
            image_size: Some((s.params.width, s.params.height)),
        },
    )
    .map_err(|e| e.to_string())
}

/// K, R (row-major) and t of view v, frame f, as f64.
fn krt(s: &SynthScene, v: usize, f: usize) -> ([f64; 9], [f64; 9], [f64; 3]) {
    let i = v * s.params.frames + f;
    let k: [f64; 9] = std::array::from_fn(|j| s.intrinsics[i * 9 + j] as f64);
    let e = &s.extrinsics[i * 16..i * 16 + 16];
    let r: [f64; 9] = std::array::from_fn(|j| e[(j / 3) * 4 + j % 3] as f64);
    let t = [e[3] as f64, e[7] as f64, e[11] as f64];
    (k, r, t)
}

/// A unit quaternion (w, x, y, z) of R (Shepperd's method).
fn quaternion(r: &[f64; 9]) -> [f64; 4] {
    let m = |i: usize, j: usize| r[i * 3 + j];
    let tr = m(0, 0) + m(1, 1) + m(2, 2);
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (m(2, 1) - m(1, 2)) / s,
            (m(0, 2) - m(2, 0)) / s,
            (m(1, 0) - m(0, 1)) / s,
        ]
    } else if m(0, 0) > m(1, 1) && m(0, 0) > m(2, 2) {
        let s = (1.0 + m(0, 0) - m(1, 1) - m(2, 2)).sqrt() * 2.0;
        [
            (m(2, 1) - m(1, 2)) / s,
            0.25 * s,
            (m(0, 1) + m(1, 0)) / s,
            (m(0, 2) + m(2, 0)) / s,
        ]
    } else if m(1, 1) > m(2, 2) {
        let s = (1.0 + m(1, 1) - m(0, 0) - m(2, 2)).sqrt() * 2.0;
        [
            (m(0, 2) - m(2, 0)) / s,
            (m(0, 1) + m(1, 0)) / s,
            0.25 * s,
            (m(1, 2) + m(2, 1)) / s,
        ]
    } else {
        let s = (1.0 + m(2, 2) - m(0, 0) - m(1, 1)).sqrt() * 2.0;
        [
            (m(1, 0) - m(0, 1)) / s,
            (m(0, 2) + m(2, 0)) / s,
            (m(1, 2) + m(2, 1)) / s,
            0.25 * s,
        ]
    };
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    q.map(|x| x / n)
}

/// A Rodrigues vector of R (via the quaternion).
fn rodrigues(r: &[f64; 9]) -> [f64; 3] {
    let q = quaternion(r);
    let s = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if s < 1e-15 {
        return [0.0; 3];
    }
    let angle = 2.0 * s.atan2(q[0]);
    [q[1] / s * angle, q[2] / s * angle, q[3] / s * angle]
}

/// Writes COLMAP's cameras.txt and images.txt: one PINHOLE camera per view
/// (principal point +0.5: COLMAP's pixel centres), images in reverse order,
/// each view's frames (all of them, or frame 0 only when `static_rig`).
fn write_colmap(dir: &Path, s: &SynthScene, static_rig: bool) {
    let mut cams = String::from("# Camera list with one line of data per camera:\n");
    let mut imgs = String::from("# Image list with two lines of data per image:\n");
    let mut lines = Vec::new();
    let t_n = if static_rig { 1 } else { s.params.frames };
    for (v, name) in VIEWS.iter().enumerate() {
        let (k, _, _) = krt(s, v, 0);
        cams += &format!(
            "{} PINHOLE {} {} {} {} {} {}\n",
            v + 1,
            s.params.width,
            s.params.height,
            k[0],
            k[4],
            k[2] + 0.5,
            k[5] + 0.5
        );
        for f in 0..t_n {
            let (_, r, t) = krt(s, v, f);
            let q = quaternion(&r);
            lines.push(format!(
                "{} {} {} {} {} {} {} {} {} {name}/{f:06}.png\n1.0 2.0 -1 3.0 4.0 7\n",
                v * 100 + f + 1,
                q[0],
                q[1],
                q[2],
                q[3],
                t[0],
                t[1],
                t[2],
                v + 1
            ));
        }
    }
    lines.reverse();
    imgs += &lines.concat();
    std::fs::write(dir.join("cameras.txt"), cams).unwrap();
    std::fs::write(dir.join("images.txt"), imgs).unwrap();
}

fn yaml_matrix(key: &str, rows: usize, cols: usize, data: &[f64]) -> String {
    // Four values per line, as cv::FileStorage wraps long data.
    let items: Vec<String> = data.iter().map(|x| format!("{x:?}")).collect();
    let body = items
        .chunks(4)
        .map(|c| c.join(", "))
        .collect::<Vec<_>>()
        .join(",\n       ");
    format!(
        "{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {body} ]\n"
    )
}

/// Writes EasyMocap's intri.yml and extri.yml (frame 0's cameras: a static
/// rig); `rot`: write the 3x3 `Rot_` as well as the Rodrigues `R_`.
fn write_yaml(dir: &Path, s: &SynthScene, rot: bool, dist: Option<[f64; 5]>) {
    let mut intri = String::from("%YAML:1.0\n---\nnames:\n");
    let mut extri = intri.clone();
    for name in VIEWS.iter().rev() {
        intri += &format!("   - \"{name}\"\n");
        extri += &format!("   - \"{name}\"\n");
    }
    for (v, name) in VIEWS.iter().enumerate() {
        let (k, r, t) = krt(s, v, 0);
        intri += &yaml_matrix(&format!("K_{name}"), 3, 3, &k);
        intri += &yaml_matrix(&format!("dist_{name}"), 1, 5, &dist.unwrap_or([0.0; 5]));
        extri += &yaml_matrix(&format!("R_{name}"), 3, 1, &rodrigues(&r));
        if rot {
            extri += &yaml_matrix(&format!("Rot_{name}"), 3, 3, &r);
        }
        extri += &yaml_matrix(&format!("T_{name}"), 3, 1, &t);
    }
    std::fs::write(dir.join("intri.yml"), intri).unwrap();
    std::fs::write(dir.join("extri.yml"), extri).unwrap();
}

/// Writes mvtap's JSON: every frame's camera, in either convention.
fn write_json(path: &Path, s: &SynthScene, camera_to_world: bool, dist: Option<[f64; 5]>) {
    let mut views = serde_json::Map::new();
    for (v, name) in VIEWS.iter().enumerate() {
        let frames: Vec<serde_json::Value> = (0..s.params.frames)
            .map(|f| {
                let (k, r, t) = krt(s, v, f);
                let rows =
                    |m: &[f64]| -> Vec<Vec<f64>> { m.chunks(3).map(<[f64]>::to_vec).collect() };
                let (r, t) = if camera_to_world {
                    let rt: [f64; 9] = std::array::from_fn(|j| r[(j % 3) * 3 + j / 3]);
                    let c: [f64; 3] =
                        std::array::from_fn(|i| -(0..3).map(|j| rt[i * 3 + j] * t[j]).sum::<f64>());
                    (rt, c)
                } else {
                    (r, t)
                };
                let mut o = serde_json::json!({ "K": rows(&k), "R": rows(&r), "t": t });
                if let Some(d) = dist {
                    o["distortion"] = serde_json::json!(d);
                }
                o
            })
            .collect();
        views.insert(name.to_string(), serde_json::json!({ "frames": frames }));
    }
    let doc = serde_json::json!({
        "convention": if camera_to_world { "camera_to_world" } else { "world_to_camera" },
        "views": views,
    });
    std::fs::write(path, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// The scene with `cams` in place of its own.
fn with_cameras(s: &SynthScene, cams: &CameraArrays) -> OwnedScene {
    let mut scene = s.scene().into_owned();
    scene.intrinsics = Some(cams.intrinsics.clone());
    scene.extrinsics = Some(cams.extrinsics.clone());
    scene.distortion = cams.distortion.clone();
    scene.validate().unwrap();
    scene
}

fn klt(scene: &OwnedScene) -> Tracks {
    WeightFree::default()
        .track(scene, &TrackOptions::default(), &mut NoObserver)
        .unwrap()
}

fn learned(scene: &OwnedScene) -> Tracks {
    let tracker =
        Tracker::from_file(&fixture_dir("mvtap_tiny").join("weights.safetensors")).unwrap();
    let options = TrackOptions {
        resolution: Resolution::Native,
        ..TrackOptions::default()
    };
    tracker.track(scene, &options).unwrap()
}

fn assert_same_tracks(what: &str, a: &Tracks, b: &Tracks) {
    assert_eq!(a.tracks, b.tracks, "{what}: tracks differ");
    assert_eq!(a.visibility, b.visibility, "{what}: visibility differs");
    assert_eq!(a.confidence, b.confidence, "{what}: confidence differs");
}

#[test]
fn json_world_to_camera_and_yaml_rot_read_back_exactly_and_track_the_same() {
    let moving = synth(true);
    let still = synth(false);
    let dir = tmp("exact");
    let w2c = dir.join("w2c.json");
    write_json(&w2c, &moving, false, None);
    let yaml = dir.join("yaml");
    std::fs::create_dir_all(&yaml).unwrap();
    write_yaml(&yaml, &still, true, None);
    assert_eq!(detect_format(&w2c).unwrap(), CameraFormat::Json);
    assert_eq!(detect_format(&yaml).unwrap(), CameraFormat::OpencvYaml);
    for (what, path, s) in [("json w2c", &w2c, &moving), ("yaml Rot", &yaml, &still)] {
        let cams = read(path, s).unwrap();
        assert!(cams.distortion.is_none());
        assert_eq!(cams.intrinsics, s.intrinsics, "{what}: K");
        assert_eq!(cams.extrinsics, s.extrinsics, "{what}: extrinsics");
        let scene = with_cameras(s, &cams);
        assert_same_tracks(
            &format!("{what} klt"),
            &klt(&scene),
            &klt(&s.scene().into_owned()),
        );
        assert_same_tracks(
            &format!("{what} mvtap"),
            &learned(&scene),
            &learned(&s.scene().into_owned()),
        );
    }
}

/// Formats that cannot carry the scene's f32 R and t bit for bit: COLMAP's
/// quaternion and the Rodrigues vector re-derive R, and a camera-to-world
/// pose inverts back through an R that f32 made not quite orthonormal
/// (R R^T t differs from t by ~1e-7). The extrinsics agree within f32
/// rounding and the tracks within a thousandth of a pixel.
#[test]
fn colmap_camera_to_world_and_rodrigues_read_back_within_f32_rounding() {
    for (what, moving) in [("colmap", true), ("colmap", false), ("c2w", true)] {
        let s = synth(moving);
        let dir = tmp(&format!("{what}-{moving}"));
        let path = if what == "colmap" {
            write_colmap(&dir, &s, !moving);
            assert_eq!(detect_format(&dir).unwrap(), CameraFormat::Colmap);
            dir.clone()
        } else {
            write_json(&dir.join("c2w.json"), &s, true, None);
            dir.join("c2w.json")
        };
        let cams = read(&path, &s).unwrap();
        // K is stored as given (COLMAP's principal point shift is exact).
        assert_eq!(cams.intrinsics, s.intrinsics);
        let d = max_diff(&cams.extrinsics, &s.extrinsics);
        assert!(d <= 1e-6, "{what} extrinsics differ by {d}");
        for (a, b) in cams.extrinsics.chunks(4).zip(s.extrinsics.chunks(4)) {
            if what == "colmap" {
                assert_eq!(a[3], b[3], "t differs");
            } else {
                assert_eq!(a[..3], b[..3], "R differs");
            }
        }
        // Tracks through the rotations' f32 rounding: the same to well
        // under a thousandth of a pixel, the same visibility decisions.
        let scene = with_cameras(&s, &cams);
        let (a, b) = (klt(&scene), klt(&s.scene().into_owned()));
        assert!(
            max_diff(&a.tracks, &b.tracks) < 1e-3,
            "{}",
            max_diff(&a.tracks, &b.tracks)
        );
        let visible = |t: &Tracks| t.visibility.iter().map(|v| *v > 0.5).collect::<Vec<_>>();
        assert_eq!(visible(&a), visible(&b));
        let (a, b) = (learned(&scene), learned(&s.scene().into_owned()));
        assert!(
            max_diff(&a.tracks, &b.tracks) < 1e-3,
            "{}",
            max_diff(&a.tracks, &b.tracks)
        );
    }
    // Rodrigues only (no Rot_): within f32 rounding too.
    let s = synth(false);
    let dir = tmp("rodrigues");
    write_yaml(&dir, &s, false, None);
    let cams = read(&dir, &s).unwrap();
    assert_eq!(cams.intrinsics, s.intrinsics);
    assert!(max_diff(&cams.extrinsics, &s.extrinsics) <= 1e-6);
}

#[test]
fn colmap_distortion_models_map_to_opencv_order() {
    let s = synth(false);
    let dir = tmp("colmap-models");
    write_colmap(&dir, &s, true);
    let (k, _, _) = krt(&s, 0, 0);
    let (w, h) = (s.params.width, s.params.height);
    let lines = [
        format!(
            "1 OPENCV {w} {h} {} {} {} {} -0.1 0.02 0.001 -0.002",
            k[0],
            k[4],
            k[2] + 0.5,
            k[5] + 0.5
        ),
        format!(
            "2 RADIAL {w} {h} {} {} {} -0.2 0.03",
            k[0],
            k[2] + 0.5,
            k[5] + 0.5
        ),
        format!(
            "3 SIMPLE_RADIAL {w} {h} {} {} {} 0.05",
            k[0],
            k[2] + 0.5,
            k[5] + 0.5
        ),
    ];
    std::fs::write(dir.join("cameras.txt"), lines.join("\n")).unwrap();
    let cams = read(&dir, &s).unwrap();
    let d = cams.distortion.expect("distortion");
    let t = s.params.frames;
    assert_eq!(&d[0..5], &[-0.1, 0.02, 0.001, -0.002, 0.0]);
    assert_eq!(&d[t * 5..t * 5 + 5], &[-0.2, 0.03, 0.0, 0.0, 0.0]);
    assert_eq!(&d[2 * t * 5..2 * t * 5 + 5], &[0.05, 0.0, 0.0, 0.0, 0.0]);
    // SIMPLE_* models: fy = fx; every frame of a static view the same.
    assert_eq!(cams.intrinsics[t * 9 + 4], k[0] as f32);
    assert_eq!(&d[5..10], &d[0..5]);
}

#[test]
fn distortion_round_trips() {
    let models = [
        [-0.28, 0.07, 0.0, 0.0, 0.0],
        [-0.4, 0.2, 0.001, -0.002, -0.05],
        [0.15, -0.05, -0.003, 0.002, 0.01],
    ];
    for c in models {
        let d = Distortion::from_coefficients(c);
        for i in -10..=10 {
            for j in -10..=10 {
                let p = DVec2::new(i as f64 * 0.06, j as f64 * 0.05);
                let back = d.undistort(d.distort(p));
                assert!((back - p).length() < 1e-10, "{c:?} {p:?} -> {back:?}");
            }
        }
    }
    // A camera with distortion: projection and back-projection agree, and
    // triangulating distorted pixels recovers the point.
    let s = synth(false);
    let cam = |v: usize| {
        let i = v * s.params.frames;
        PinholeCamera::from_rows(
            &s.intrinsics[i * 9..i * 9 + 9],
            &s.extrinsics[i * 16..i * 16 + 16],
        )
        .with_distortion(&[-0.3, 0.1, 0.001, -0.001, 0.0])
    };
    let cams: Vec<PinholeCamera> = (0..3).map(cam).collect();
    // A point seen near view 0's corner, where the distortion is strong.
    let x = PinholeCamera {
        distortion: None,
        ..cams[0]
    }
    .unproject(DVec2::new(6.0, 7.0), 11.0);
    let pixels: Vec<DVec2> = cams.iter().map(|c| c.project(x).unwrap().0).collect();
    let pinhole: Vec<DVec2> = cams
        .iter()
        .map(|c| {
            PinholeCamera {
                distortion: None,
                ..*c
            }
            .project(x)
            .unwrap()
            .0
        })
        .collect();
    assert!(
        (pixels[0] - pinhole[0]).length() > 0.01,
        "the distortion moves the pixel"
    );
    for (c, p) in cams.iter().zip(&pixels) {
        let depth = c.to_camera(x).z;
        assert!((c.unproject(*p, depth) - x).length() < 1e-8);
    }
    let refs: Vec<&PinholeCamera> = cams.iter().collect();
    let tri = triangulate_dlt(&refs, &pixels, &[1.0; 3]).unwrap();
    assert!((tri - x).length() < 1e-6, "{tri:?} vs {x:?}");
}

#[test]
fn zero_distortion_changes_nothing_and_distortion_reaches_the_model() {
    let s = synth(true);
    let base = s.scene().into_owned();
    let mut zero = base.clone();
    zero.distortion = Some(vec![0.0; 3 * s.params.frames * 5]);
    assert_same_tracks("zero distortion, mvtap", &learned(&zero), &learned(&base));
    assert_same_tracks("zero distortion, klt", &klt(&zero), &klt(&base));
    let mut bent = base.clone();
    bent.distortion = Some([-0.2f32, 0.05, 0.0, 0.0, 0.0].repeat(3 * s.params.frames));
    assert_ne!(
        learned(&bent).tracks,
        learned(&base).tracks,
        "the camera embedding sees the distortion"
    );
    let mut bad = base.clone();
    bad.distortion = Some(vec![0.0; 7]);
    assert!(bad
        .validate()
        .unwrap_err()
        .to_string()
        .contains("distortion has 7 values"));
}

/// Writes `files` into a fresh folder and reads it, returning the error.
fn error_of(tag: &str, files: &[(&str, String)], s: &SynthScene) -> String {
    let dir = tmp(tag);
    for (name, text) in files {
        std::fs::write(dir.join(name), text).unwrap();
    }
    let target = if files.len() == 1 {
        dir.join(files[0].0)
    } else {
        dir.clone()
    };
    read(&target, s).expect_err(tag)
}

fn assert_mentions(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "`{msg}` should mention `{p}`");
    }
}

#[test]
fn colmap_errors_name_file_and_line() {
    let s = synth(true);
    let dir = tmp("colmap-good");
    write_colmap(&dir, &s, false);
    let cams = std::fs::read_to_string(dir.join("cameras.txt")).unwrap();
    let imgs = std::fs::read_to_string(dir.join("images.txt")).unwrap();
    let files = |c: &str, i: &str| {
        vec![
            ("cameras.txt", c.to_string()),
            ("images.txt", i.to_string()),
        ]
    };
    // A non-unit quaternion on the first image line (line 2).
    let mut bad_q: Vec<String> = imgs.lines().map(String::from).collect();
    let mut f: Vec<String> = bad_q[1].split(' ').map(String::from).collect();
    f[1] = "2.0".into();
    bad_q[1] = f.join(" ");
    let m = error_of("colmap-q", &files(&cams, &bad_q.join("\n")), &s);
    assert_mentions(&m, &["images.txt:2:", "not a rotation"]);
    // Non-positive focal length on line 3 of cameras.txt (view 2's camera).
    let bad_f = cams
        .replacen(" PINHOLE 64 64 ", " PINHOLE 64 64 -", 3)
        .replacen(" PINHOLE 64 64 -", " PINHOLE 64 64 ", 2);
    let m = error_of("colmap-f", &files(&bad_f, &imgs), &s);
    assert_mentions(&m, &["cameras.txt:4:", "focal lengths must be positive"]);
    // NaN parameter.
    let nan = cams.replacen(" PINHOLE 64 64 ", " PINHOLE 64 64 nan ", 1);
    let m = error_of("colmap-nan", &files(&nan, &imgs), &s);
    assert_mentions(&m, &["cameras.txt:2:", "not a finite number"]);
    // images.txt without the images whose line matches `drop`.
    let without = |drop: &str| -> String {
        let lines: Vec<&str> = imgs.lines().collect();
        let mut out = format!("{}\n", lines[0]);
        for pair in lines[1..].chunks(2) {
            if !pair[0].contains(drop) {
                out += &format!("{}\n{}\n", pair[0], pair[1]);
            }
        }
        out
    };
    // A view with no images at all.
    let m = error_of("colmap-view", &files(&cams, &without("cam_b/")), &s);
    assert_mentions(&m, &["images.txt", "no image for view cam_b"]);
    // Some but not all frames of a view.
    let m = error_of(
        "colmap-partial",
        &files(&cams, &without("cam_c/000004.png")),
        &s,
    );
    assert_mentions(
        &m,
        &["images.txt", "view cam_c has 9 images", "cam_c/000004.png"],
    );
    // An image calibrated at another size.
    let resized = cams.replace(" PINHOLE 64 64 ", " PINHOLE 128 128 ");
    let m = error_of("colmap-size", &files(&resized, &imgs), &s);
    assert_mentions(&m, &["images.txt:", "128x128", "64x64"]);
    let odd = cams.replacen("PINHOLE", "FISHEYE", 1);
    let m = error_of("colmap-model", &files(&odd, &imgs), &s);
    assert_mentions(&m, &["cameras.txt:2:", "FISHEYE is not supported"]);
}

#[test]
fn yaml_errors_name_file_and_line() {
    let s = synth(false);
    let dir = tmp("yaml-good");
    write_yaml(&dir, &s, true, None);
    let intri = std::fs::read_to_string(dir.join("intri.yml")).unwrap();
    let extri = std::fs::read_to_string(dir.join("extri.yml")).unwrap();
    let files = |i: &str, e: &str| vec![("intri.yml", i.to_string()), ("extri.yml", e.to_string())];
    let line_of =
        |text: &str, key: &str| text.lines().position(|l| l.starts_with(key)).unwrap() + 1;
    // Rot_ with a mirrored axis (det -1): flip the sign of its first row,
    // and drop the Rodrigues vectors so that only Rot_ is read.
    let (_, r, _) = krt(&s, 1, 0);
    let mut mirrored = r;
    for x in &mut mirrored[0..3] {
        *x = -*x;
    }
    let good_rot = yaml_matrix("Rot_cam_b", 3, 3, &r);
    let bad_rot = yaml_matrix("Rot_cam_b", 3, 3, &mirrored);
    let no_rvec: String = {
        let mut out = String::new();
        let mut skip = false;
        for l in extri.lines() {
            if !l.starts_with(' ') {
                skip = l.starts_with("R_");
            }
            if !skip {
                out += l;
                out += "\n";
            }
        }
        out
    };
    let e = no_rvec.replace(&good_rot, &bad_rot);
    let m = error_of("yaml-rot", &files(&intri, &e), &s);
    assert_mentions(
        &m,
        &[
            &format!("extri.yml:{}:", line_of(&e, "Rot_cam_b")),
            "camera cam_b",
            "not a rotation",
        ],
    );
    // Rot_ and R_ disagreeing.
    let e = extri.replace(&good_rot, &bad_rot);
    let m = error_of("yaml-disagree", &files(&intri, &e), &s);
    assert_mentions(&m, &["extri.yml:", "disagree"]);
    // Negative focal length.
    let (k, _, _) = krt(&s, 2, 0);
    let i = intri.replace(
        &yaml_matrix("K_cam_c", 3, 3, &k),
        &yaml_matrix(
            "K_cam_c",
            3,
            3,
            &[-k[0], 0.0, k[2], 0.0, k[4], k[5], 0.0, 0.0, 1.0],
        ),
    );
    let m = error_of("yaml-f", &files(&i, &extri), &s);
    assert_mentions(
        &m,
        &[
            &format!("intri.yml:{}:", line_of(&i, "K_cam_c")),
            "focal lengths must be positive",
        ],
    );
    // A view with no camera.
    let i = intri.replace("   - \"cam_a\"\n", "");
    let m = error_of("yaml-view", &files(&i, &extri), &s);
    assert_mentions(&m, &["intri.yml", "no camera for view cam_a"]);
    // NaN and unterminated data.
    let i = intri.replacen("data: [ ", "data: [ .nan, ", 1);
    let m = error_of("yaml-nan", &files(&i, &extri), &s);
    assert_mentions(&m, &["intri.yml:", "`.nan` is not a finite number"]);
    let i = intri.replacen(" ]\n", "\n", 1);
    let m = error_of("yaml-open", &files(&i, &extri), &s);
    assert_mentions(&m, &["intri.yml:", "K_cam_"]);
    let m = error_of(
        "yaml-header",
        &files(&intri.replace("%YAML:1.0\n", ""), &extri),
        &s,
    );
    assert_mentions(&m, &["intri.yml:1:", "%YAML"]);
}

#[test]
fn json_errors_name_file_and_view() {
    let s = synth(true);
    let dir = tmp("json-good");
    let good = dir.join("c.json");
    write_json(&good, &s, false, Some([-0.1, 0.01, 0.0, 0.0, 0.0]));
    let cams = read(&good, &s).unwrap();
    assert_eq!(cams.distortion.unwrap()[..5], [-0.1, 0.01, 0.0, 0.0, 0.0]);
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&good).unwrap()).unwrap();
    let variant = |tag: &str, edit: &dyn Fn(&mut serde_json::Value)| {
        let mut d = doc.clone();
        edit(&mut d);
        error_of(
            tag,
            &[("c.json", serde_json::to_string_pretty(&d).unwrap())],
            &s,
        )
    };
    let m = variant("json-conv", &|d| {
        d.as_object_mut().unwrap().remove("convention");
    });
    assert_mentions(&m, &["c.json", "`convention` is required"]);
    let m = variant("json-rot", &|d| {
        d["views"]["cam_b"]["frames"][3]["R"][0] = serde_json::json!([2.0, 0.0, 0.0]);
    });
    assert_mentions(&m, &["c.json", "view cam_b frame 3", "R is not a rotation"]);
    let m = variant("json-f", &|d| {
        d["views"]["cam_a"]["frames"][0]["K"][0][0] = serde_json::json!(0.0)
    });
    assert_mentions(
        &m,
        &[
            "c.json",
            "view cam_a frame 0",
            "focal lengths must be positive",
        ],
    );
    let m = variant("json-count", &|d| {
        d["views"]["cam_c"]["frames"].as_array_mut().unwrap().pop();
    });
    assert_mentions(
        &m,
        &[
            "c.json",
            "view cam_c: 9 per-frame cameras, the scene has 10 frames",
        ],
    );
    let m = variant("json-view", &|d| {
        d["views"].as_object_mut().unwrap().remove("cam_a");
    });
    assert_mentions(&m, &["c.json", "no camera for view cam_a"]);
    let m = variant("json-nan", &|d| {
        d["views"]["cam_a"]["frames"][1]["t"][2] = serde_json::json!("NaN")
    });
    assert_mentions(&m, &["c.json", "view cam_a frame 1", "not a finite number"]);
    let m = error_of(
        "json-syntax",
        &[(
            "c.json",
            "{\n \"convention\": \"world_to_camera\",\n \"views\": {,\n}".into(),
        )],
        &s,
    );
    assert_mentions(&m, &["c.json:3:", "invalid JSON"]);
}

#[test]
fn cli_tracks_with_camera_and_query_files() {
    let s = synth(true);
    let dir = tmp("cli");
    let npz = dir.join("scene.npz");
    // The npz without cameras: --cameras supplies them (views "0", "1", "2").
    let mut bare = s.scene().into_owned();
    bare.intrinsics = None;
    bare.extrinsics = None;
    bare.write_npz(&npz).unwrap();
    let json = dir.join("cams.json");
    write_json(&json, &s, false, None);
    let text = std::fs::read_to_string(&json)
        .unwrap()
        .replace("\"cam_a\"", "\"0\"")
        .replace("\"cam_b\"", "\"1\"")
        .replace("\"cam_c\"", "\"2\"");
    std::fs::write(&json, text).unwrap();
    let run = |out: &Path, extra: &[&str]| {
        let status = std::process::Command::new(env!("CARGO_BIN_EXE_mvtap"))
            .args(["track", "--quiet", "--input"])
            .arg(&npz)
            .arg("--output")
            .arg(out)
            .arg("--cameras")
            .arg(&json)
            .args(extra)
            .output()
            .unwrap();
        assert!(
            status.status.success(),
            "{}",
            String::from_utf8_lossy(&status.stderr)
        );
        Tracks::from_npz(out).unwrap()
    };
    let got = run(&dir.join("a.npz"), &[]);
    assert_same_tracks("cli --cameras", &got, &klt(&s.scene().into_owned()));
    let grid = run(&dir.join("b.npz"), &["--grid", "2", "--support-grid", "2"]);
    assert_eq!((grid.views, grid.frames, grid.points), (3, 10, 12));
    // Queries of view 0 only from a CSV, lifted to the others, tracked
    // forward and back.
    let csv = dir.join("q.csv");
    let mut text = String::from("view,t,x,y\n");
    let n = s.params.points;
    for p in 0..n {
        let q = &s.queries[p * 3..p * 3 + 3];
        if (q[0] as usize) < s.params.frames {
            text += &format!("0,{},{},{}\n", q[0], q[1], q[2]);
        }
    }
    std::fs::write(&csv, &text).unwrap();
    let rows = text.lines().count() - 1;
    let lifted = run(
        &dir.join("c.npz"),
        &["--queries", csv.to_str().unwrap(), "--lift", "--backward"],
    );
    assert_eq!((lifted.views, lifted.points), (3, rows));
    assert!(lifted.tracks.iter().all(|x| x.is_finite()));
    // A bad camera file is an error naming it.
    let bad = dir.join("bad.json");
    std::fs::write(&bad, "{\"views\": {}}").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mvtap"))
        .args(["track", "--quiet", "--input"])
        .arg(&npz)
        .arg("--output")
        .arg(dir.join("never_written.npz"))
        .arg("--cameras")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert_mentions(
        &String::from_utf8_lossy(&out.stderr),
        &["bad.json", "convention"],
    );
}

#[test]
fn static_cameras_with_distortion_from_yaml_json_and_npz() {
    let s = synth(false);
    let dist = [-0.12, 0.03, 0.0005, -0.0007, 0.004];
    let dir = tmp("static-dist");
    write_yaml(&dir, &s, true, Some(dist));
    let yaml = read(&dir, &s).unwrap();
    assert_eq!(yaml.intrinsics, s.intrinsics);
    assert_eq!(yaml.extrinsics, s.extrinsics);
    let want: Vec<f32> = dist.map(|d| d as f32).repeat(3 * s.params.frames);
    assert_eq!(yaml.distortion.as_deref(), Some(&want[..]));
    // Static JSON views: R and t for one, a 4x4 matrix for the others,
    // distortion with 4 values (k3 = 0).
    let mut views = serde_json::Map::new();
    for (v, name) in VIEWS.iter().enumerate() {
        let (k, r, t) = krt(&s, v, 0);
        let rows =
            |m: &[f64], n: usize| -> Vec<Vec<f64>> { m.chunks(n).map(<[f64]>::to_vec).collect() };
        let cam = if v == 0 {
            serde_json::json!({ "K": rows(&k, 3), "R": rows(&r, 3), "t": t, "distortion": &dist[..4] })
        } else {
            let i = v * s.params.frames * 16;
            let m: Vec<f64> = s.extrinsics[i..i + 16].iter().map(|&x| x as f64).collect();
            serde_json::json!({ "K": rows(&k, 3), "matrix": rows(&m, 4) })
        };
        views.insert(name.to_string(), cam);
    }
    let path = dir.join("static.json");
    let doc = serde_json::json!({ "convention": "world_to_camera", "views": views });
    std::fs::write(&path, doc.to_string()).unwrap();
    let json = read(&path, &s).unwrap();
    assert_eq!(json.intrinsics, s.intrinsics);
    assert_eq!(json.extrinsics, s.extrinsics);
    let d = json.distortion.unwrap();
    let t = s.params.frames;
    assert_eq!(d[..5], [-0.12f32, 0.03, 0.0005, -0.0007, 0.0]);
    assert_eq!(d[(t - 1) * 5..t * 5], d[..5]);
    assert!(d[t * 5..].iter().all(|&x| x == 0.0));
    // The npz carries distortion (V, T, 5).
    let scene = with_cameras(&s, &yaml);
    let npz = dir.join("scene.npz");
    scene.write_npz(&npz).unwrap();
    let back = mvtap::Scene::from_npz(&npz).unwrap();
    assert_eq!(back.distortion, scene.distortion);
    assert_same_tracks("npz distortion", &klt(&back), &klt(&scene));
}
