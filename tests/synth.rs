//! Tests of `mvtap synth`: determinism, geometric consistency of the ground
//! truth, colour consistency across views, occlusion, argument errors.

use glam::{DMat3, DVec2, DVec3};
use mvtap::synth::{generate, QueryMode, SynthParams, SynthScene, TARGET};

fn small(seed: u64) -> SynthParams {
    SynthParams {
        seed,
        views: 3,
        frames: 6,
        height: 64,
        width: 80,
        points: 96,
        ..SynthParams::default()
    }
}

fn scene(p: &SynthParams) -> SynthScene {
    generate(p).expect("valid parameters")
}

/// Asserts that two renders of one scene (e.g. with and without an
/// appearance option) have the same queries and ground truth.
fn assert_same_ground_truth(a: &SynthScene, b: &SynthScene) {
    assert_eq!(a.queries, b.queries);
    assert_eq!(a.gt_tracks, b.gt_tracks);
    assert_eq!(a.gt_visibility, b.gt_visibility);
}

struct Cam {
    k: DMat3,
    r: DMat3,
    t: DVec3,
}

/// Camera of view v at frame t, read back from the f32 arrays.
fn cam(s: &SynthScene, v: usize, t: usize) -> Cam {
    let i = (v * s.params.frames + t) * 9;
    let e = (v * s.params.frames + t) * 16;
    let k = &s.intrinsics[i..i + 9];
    let x = &s.extrinsics[e..e + 16];
    let f = |a: &[f32]| DVec3::new(a[0] as f64, a[1] as f64, a[2] as f64);
    // Row-major arrays: build columns from rows by transposing.
    let k = DMat3::from_cols(f(&k[0..3]), f(&k[3..6]), f(&k[6..9])).transpose();
    let r = DMat3::from_cols(f(&x[0..3]), f(&x[4..7]), f(&x[8..11])).transpose();
    let t = DVec3::new(x[3] as f64, x[7] as f64, x[11] as f64);
    assert_eq!(&x[12..16], &[0.0, 0.0, 0.0, 1.0]);
    Cam { k, r, t }
}

fn point(s: &SynthScene, t: usize, n: usize) -> DVec3 {
    let o = (t * s.params.points + n) * 3;
    let p = &s.gt_points3d[o..o + 3];
    DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

fn track(s: &SynthScene, v: usize, t: usize, n: usize) -> DVec2 {
    let o = ((v * s.params.frames + t) * s.params.points + n) * 2;
    DVec2::new(s.gt_tracks[o] as f64, s.gt_tracks[o + 1] as f64)
}

fn vis(s: &SynthScene, v: usize, t: usize, n: usize) -> bool {
    s.gt_visibility[(v * s.params.frames + t) * s.params.points + n]
}

#[test]
fn same_arguments_same_bytes_any_thread_count() {
    let p = small(11);
    #[cfg(feature = "threads")]
    let (a, b) = {
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let three = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        (one.install(|| scene(&p)), three.install(|| scene(&p)))
    };
    #[cfg(not(feature = "threads"))]
    let (a, b) = (scene(&p), scene(&p));
    assert_eq!(a.video, b.video);
    assert_same_ground_truth(&a, &b);
    assert_eq!(a.gt_points3d, b.gt_points3d);
    assert_eq!(a.intrinsics, b.intrinsics);
    assert_eq!(a.extrinsics, b.extrinsics);

    #[cfg(feature = "npz")]
    {
        let dir = std::env::temp_dir().join(format!("mvtap-synth-det-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        a.write_npz(dir.join("a.npz")).unwrap();
        b.write_npz(dir.join("b.npz")).unwrap();
        a.write_json(dir.join("a.json")).unwrap();
        b.write_json(dir.join("b.json")).unwrap();
        let read = |n: &str| std::fs::read(dir.join(n)).unwrap();
        assert_eq!(read("a.npz"), read("b.npz"));
        assert_eq!(read("a.json"), read("b.json"));
        std::fs::remove_dir_all(&dir).ok();
    }

    let c = scene(&small(12));
    assert_ne!(a.video, c.video, "different seeds gave the same video");
}

#[cfg(feature = "npz")]
#[test]
fn npz_has_track_arrays_with_shapes_and_types() {
    let p = small(3);
    let s = scene(&p);
    let dir = std::env::temp_dir().join(format!("mvtap-synth-npz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("scene.npz");
    s.write_npz(&path).unwrap();
    let mut r = mvtap::io::npz::NpzReader::open(&path).unwrap();
    let (v, t, h, w, n) = (p.views, p.frames, p.height, p.width, p.points);
    let video = r.read_u8("video").unwrap();
    assert_eq!(video.shape, vec![v, t, h, w, 3]);
    assert_eq!(video.data, s.video);
    let q = r.read_f32("queries").unwrap();
    assert_eq!(q.shape, vec![v, n, 3]);
    assert_eq!(q.data, s.queries);
    assert_eq!(r.read_f32("intrinsics").unwrap().shape, vec![v, t, 3, 3]);
    assert_eq!(r.read_f32("extrinsics").unwrap().shape, vec![v, t, 4, 4]);
    let tr = r.read_f32("gt_tracks").unwrap();
    assert_eq!(tr.shape, vec![v, t, n, 2]);
    assert_eq!(tr.data, s.gt_tracks);
    let vi = r.read_bool("gt_visibility").unwrap();
    assert_eq!(vi.shape, vec![v, t, n]);
    assert_eq!(vi.data, s.gt_visibility);
    assert_eq!(r.read_f32("gt_points3d").unwrap().shape, vec![t, n, 3]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn projection_of_points3d_reproduces_tracks() {
    let s = scene(&SynthParams {
        moving_cameras: true,
        ..small(5)
    });
    let p = &s.params;
    let mut checked = 0;
    for v in 0..p.views {
        for t in 0..p.frames {
            let c = cam(&s, v, t);
            for n in 0..p.points {
                let x = c.r * point(&s, t, n) + c.t;
                if x.z <= 0.05 {
                    assert!(!vis(&s, v, t, n));
                    continue;
                }
                let u = c.k * (x / x.z);
                let err = (DVec2::new(u.x, u.y) - track(&s, v, t, n)).length();
                assert!(err < 0.01, "view {v} frame {t} point {n}: {err} px");
                checked += 1;
            }
        }
    }
    assert!(checked > p.views * p.frames * p.points / 2);
}

/// Linear (DLT) triangulation from (P, uv) pairs.
fn triangulate(obs: &[(DMat3, DVec3, DVec2)]) -> DVec3 {
    // Rows (u P3 - P1) and (v P3 - P2) with P = K [R | t]; solve A X = b.
    let mut ata = DMat3::ZERO;
    let mut atb = DVec3::ZERO;
    for (kr, kt, uv) in obs {
        let m = kr.transpose(); // columns of m are rows of K R
        let rows = [
            (m.col(0) - m.col(2) * uv.x, kt.x - kt.z * uv.x),
            (m.col(1) - m.col(2) * uv.y, kt.y - kt.z * uv.y),
        ];
        for (a, c) in rows {
            ata += DMat3::from_cols(a * a.x, a * a.y, a * a.z);
            atb += a * -c;
        }
    }
    ata.inverse() * atb
}

#[test]
fn triangulating_visible_tracks_reproduces_points3d() {
    let s = scene(&small(7));
    let p = &s.params;
    let mut checked = 0;
    for t in 0..p.frames {
        for n in 0..p.points {
            let obs: Vec<_> = (0..p.views)
                .filter(|&v| vis(&s, v, t, n))
                .map(|v| {
                    let c = cam(&s, v, t);
                    (c.k * c.r, c.k * c.t, track(&s, v, t, n))
                })
                .collect();
            if obs.len() < 2 {
                continue;
            }
            let x = triangulate(&obs);
            let err = (x - point(&s, t, n)).length();
            assert!(err < 2e-3, "frame {t} point {n}: {err} units off");
            checked += 1;
        }
    }
    assert!(
        checked > p.frames * p.points / 3,
        "only {checked} multi-view samples"
    );
}

#[test]
fn most_points_are_seen_in_several_views_and_queries_match() {
    for mode in [QueryMode::First, QueryMode::Random] {
        let s = scene(&SynthParams {
            query_mode: mode,
            ..small(9)
        });
        let p = &s.params;
        let multi = (0..p.points)
            .filter(|&n| {
                (0..p.views)
                    .filter(|&v| (0..p.frames).any(|t| vis(&s, v, t, n)))
                    .count()
                    >= 2
            })
            .count();
        assert!(
            multi * 10 >= p.points * 8,
            "{multi} of {} in >= 2 views",
            p.points
        );
        for v in 0..p.views {
            for n in 0..p.points {
                let q = &s.queries[(v * p.points + n) * 3..][..3];
                let t = q[0] as usize;
                assert_eq!(q[0], t as f32);
                let unseen = s.query_unseen[v * p.points + n];
                if t == p.frames {
                    assert!(unseen);
                    assert!((0..p.frames).all(|t| !vis(&s, v, t, n)));
                    continue;
                }
                assert!(!unseen && t < p.frames);
                assert!(vis(&s, v, t, n), "query at an invisible frame");
                assert_eq!(DVec2::new(q[1] as f64, q[2] as f64), track(&s, v, t, n));
                if mode == QueryMode::First {
                    assert!(
                        (0..t).all(|u| !vis(&s, v, u, n)),
                        "not the first visible frame"
                    );
                }
            }
        }
    }
}

/// RGB of the pixel nearest to `uv` in view v, frame t.
fn pixel(s: &SynthScene, v: usize, t: usize, uv: DVec2) -> DVec3 {
    let (w, h) = (s.params.width, s.params.height);
    let j = (uv.x.round() as usize).min(w - 1);
    let i = (uv.y.round() as usize).min(h - 1);
    let o = (i * w + j) * 3;
    let f = s.frame(v, t);
    DVec3::new(f[o] as f64, f[o + 1] as f64, f[o + 2] as f64)
}

#[test]
fn visible_points_have_the_same_colour_across_views() {
    let s = scene(&SynthParams {
        height: 128,
        width: 128,
        points: 200,
        ..small(13)
    });
    let p = &s.params;
    let (mut same, mut other) = (Vec::new(), Vec::new());
    for t in 0..p.frames {
        for n in 0..p.points {
            let seen: Vec<usize> = (0..p.views).filter(|&v| vis(&s, v, t, n)).collect();
            for (a, &va) in seen.iter().enumerate() {
                for &vb in &seen[a + 1..] {
                    let ca = pixel(&s, va, t, track(&s, va, t, n));
                    let cb = pixel(&s, vb, t, track(&s, vb, t, n));
                    same.push((ca - cb).abs().element_sum());
                    // A different visible point in view b as the baseline.
                    let m = (n * 7 + 31) % p.points;
                    if vis(&s, vb, t, m) {
                        let cm = pixel(&s, vb, t, track(&s, vb, t, m));
                        other.push((ca - cm).abs().element_sum());
                    }
                }
            }
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v[v.len() / 2]
    };
    assert!(same.len() > 200 && other.len() > 100);
    let (ms, mo) = (median(&mut same), median(&mut other));
    assert!(
        ms < 20.0 && ms * 4.0 < mo,
        "median RGB L1 difference: same point {ms}, other {mo}"
    );
}

#[test]
fn occlusion_happens_in_frame() {
    let s = scene(&SynthParams {
        points: 300,
        ..small(21)
    });
    let p = &s.params;
    let (w, h) = (p.width as f64, p.height as f64);
    // Ground points always face the cameras (which are above the ground),
    // so an in-frame, in-front ground point that is not visible is hidden
    // by an object.
    let mut hidden_ground = 0;
    let mut transitions = 0;
    for v in 0..p.views {
        for t in 0..p.frames {
            let c = cam(&s, v, t);
            for n in 0..p.points {
                let uv = track(&s, v, t, n);
                let z = (c.r * point(&s, t, n) + c.t).z;
                let inside = uv.x >= -0.5 && uv.y >= -0.5 && uv.x < w - 0.5 && uv.y < h - 0.5;
                if s.point_surface[n] == 0 && inside && z > 0.05 && !vis(&s, v, t, n) {
                    hidden_ground += 1;
                }
                if t > 0 && inside && vis(&s, v, t, n) != vis(&s, v, t - 1, n) {
                    transitions += 1;
                }
            }
        }
    }
    assert!(
        hidden_ground > 0,
        "no ground point is ever hidden by an object"
    );
    assert!(transitions > 0, "visibility never changes in frame");
    let info = s.info();
    assert!(info.occluded_in_frame_fraction > 0.05, "{info:?}");
    assert!((3..=10).contains(&s.objects.len()));
}

#[test]
fn cameras_follow_the_protocol() {
    for moving in [false, true] {
        let p = SynthParams {
            views: 6,
            moving_cameras: moving,
            ..small(17)
        };
        let s = scene(&p);
        let target = DVec3::from_array(TARGET);
        let mut dirs = Vec::new();
        for v in 0..p.views {
            let c0 = cam(&s, v, 0);
            let c1 = cam(&s, v, p.frames - 1);
            assert!((c0.r * c0.r.transpose() - DMat3::IDENTITY)
                .abs()
                .to_cols_array()
                .iter()
                .all(|&e| e < 1e-5));
            let centre = -(c0.r.transpose() * c0.t);
            let d = centre - target;
            assert!(
                (9.99..=12.01).contains(&d.length()),
                "radius {}",
                d.length()
            );
            // The target projects to the image centre.
            let x = c0.r * target + c0.t;
            let u = c0.k * (x / x.z);
            assert!((u.x - (p.width as f64 - 1.0) / 2.0).abs() < 1e-3);
            assert!((u.y - (p.height as f64 - 1.0) / 2.0).abs() < 1e-3);
            let el = (d.z / d.length()).asin().to_degrees();
            assert!((14.99..=65.01).contains(&el), "elevation {el}");
            dirs.push(d.normalize());
            let moved =
                (c0.t - c1.t).length() + (c0.r - c1.r).abs().to_cols_array().iter().sum::<f64>();
            assert_eq!(moved > 1e-3, moving, "moving = {moving}");
        }
        for pair in dirs.windows(2) {
            let a = pair[0].dot(pair[1]).clamp(-1.0, 1.0).acos().to_degrees();
            assert!(
                (9.99..=45.01).contains(&a),
                "neighbouring views {a} degrees apart"
            );
        }
        // Row 2 of the extrinsics is the optical axis: the camera looks at the target.
        let c = cam(&s, 0, 0);
        let fwd = c.r.row(2);
        let centre = -(c.r.transpose() * c.t);
        assert!(fwd.dot((target - centre).normalize()) > 0.99999);
    }
}

#[test]
fn bad_arguments_are_clear_errors() {
    let cases = [
        (
            SynthParams {
                views: 0,
                ..small(0)
            },
            "views",
        ),
        (
            SynthParams {
                frames: 0,
                ..small(0)
            },
            "frames",
        ),
        (
            SynthParams {
                height: 8,
                width: 8,
                ..small(0)
            },
            "image size",
        ),
        (
            SynthParams {
                points: 64 * 80 + 1,
                ..small(0)
            },
            "points",
        ),
        (
            SynthParams {
                points: 0,
                ..small(0)
            },
            "points",
        ),
        (
            SynthParams {
                supersample: 0,
                ..small(0)
            },
            "supersample",
        ),
        (
            SynthParams {
                min_objects: 5,
                max_objects: 2,
                ..small(0)
            },
            "objects",
        ),
        (
            SynthParams {
                fov_deg: [60.0, 40.0],
                ..small(0)
            },
            "fov",
        ),
        (
            SynthParams {
                spin_scale: -1.0,
                ..small(0)
            },
            "spin_scale",
        ),
    ];
    for (p, word) in cases {
        match generate(&p) {
            Ok(_) => panic!("{p:?} was accepted"),
            Err(e) => {
                let m = e.to_string();
                assert!(m.contains(word), "message `{m}` does not mention {word}");
            }
        }
    }
}

#[test]
fn spin_scale_multiplies_each_objects_spin_and_nothing_else() {
    let base = scene(&small(23));
    let fast = scene(&SynthParams {
        spin_scale: 2.5,
        ..small(23)
    });
    let still = scene(&SynthParams {
        spin_scale: 0.0,
        ..small(23)
    });
    assert_eq!(base.objects.len(), fast.objects.len());
    for ((a, b), c) in base.objects.iter().zip(&fast.objects).zip(&still.objects) {
        assert!(a.spin.abs() >= 0.3, "default spin {}", a.spin);
        assert!(
            (b.spin - 2.5 * a.spin).abs() < 1e-12,
            "{} vs {}",
            b.spin,
            a.spin
        );
        assert_eq!(c.spin, 0.0);
        assert_eq!((a.start, a.end), (b.start, b.end));
    }
}

#[cfg(feature = "cli")]
#[test]
fn cli_writes_scene_json_and_frames() {
    use std::process::Command;
    let dir = std::env::temp_dir().join(format!("mvtap-synth-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("scene.npz");
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_mvtap"))
            .args([
                "synth", "--seed", "4", "--views", "2", "--frames", "3", "--size", "32x48",
            ])
            .args(["--points", "20", "--output"])
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
    };
    let frames = dir.join("frames");
    let ok = run(&["--frames-dir", frames.to_str().unwrap()]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let first = std::fs::read(&out).unwrap();
    // The parameters written beside the npz.
    let written_params = || -> serde_json::Value {
        let text = std::fs::read_to_string(dir.join("scene.json")).unwrap();
        serde_json::from_str::<serde_json::Value>(&text).unwrap()["params"].clone()
    };
    assert_eq!(written_params()["width"], 48);
    assert!(frames.join("view_01").join("frame_00002.png").is_file());
    assert!(run(&[]).status.success());
    assert_eq!(std::fs::read(&out).unwrap(), first, "second run differs");
    let bad = Command::new(env!("CARGO_BIN_EXE_mvtap"))
        .args(["synth", "--size", "4x4", "--output"])
        .arg(dir.join("bad.npz"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let msg = String::from_utf8_lossy(&bad.stderr);
    assert!(msg.contains("image size 4x4"), "{msg}");
    // The rig's spacing and elevation ranges reach the generator.
    let wide = run(&["--view-spacing", "60-120", "--elevation", "5-20.5"]);
    assert!(
        wide.status.success(),
        "{}",
        String::from_utf8_lossy(&wide.stderr)
    );
    let written = written_params();
    assert_eq!(
        written["view_spacing_deg"],
        serde_json::json!([60.0, 120.0])
    );
    assert_eq!(written["elevation_deg"], serde_json::json!([5.0, 20.5]));
    for (flag, value) in [("--view-spacing", "60"), ("--elevation", "5-x")] {
        let bad = run(&[flag, value]);
        assert!(!bad.status.success(), "{flag} {value} was accepted");
        let msg = String::from_utf8_lossy(&bad.stderr);
        assert!(msg.contains(flag), "{msg}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// FNV-1a over every output array of a scene.
fn digest(s: &SynthScene) -> u64 {
    let mut h: u64 = 0xCBF2_9CE4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h = (h ^ b as u64).wrapping_mul(0x0100_0000_01B3);
        }
    };
    eat(&s.video);
    for a in [
        &s.queries,
        &s.intrinsics,
        &s.extrinsics,
        &s.gt_tracks,
        &s.gt_points3d,
    ] {
        for x in a.iter() {
            eat(&x.to_le_bytes());
        }
    }
    for b in s.gt_visibility.iter().chain(&s.query_unseen) {
        eat(&[*b as u8]);
    }
    h
}

/// Pins the output of one small scene, so a change of machine, thread
/// count, feature set (`--no-default-features` renders sequentially) or
/// compiler that alters a single byte fails here. Update the constant only
/// for an intended change of the generator.
#[test]
fn output_is_pinned_across_machines_and_features() {
    let s = scene(&small(1));
    let d = digest(&s);
    assert_eq!(d, 0x0dcc_d401_ac8a_c01e, "digest {d:#018x}");
}

#[test]
fn sensor_noise_changes_only_the_pixels_and_repeats() {
    let clean = scene(&small(11));
    let noisy_params = SynthParams {
        noise: 4.0,
        ..small(11)
    };
    let (a, b) = (scene(&noisy_params), scene(&noisy_params));
    assert_eq!(a.video, b.video, "the same seed gives the same noise");
    assert_same_ground_truth(&a, &clean);
    // Gaussian with sd 4 * sqrt((16 + l) / 144): at mid-grey about 4 grey
    // levels; clipping at 0 and 255 only shrinks it.
    let diffs: Vec<f64> = a
        .video
        .iter()
        .zip(&clean.video)
        .map(|(&x, &y)| x as f64 - y as f64)
        .collect();
    let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
    let sd =
        (diffs.iter().map(|d| (d - mean) * (d - mean)).sum::<f64>() / diffs.len() as f64).sqrt();
    assert!(mean.abs() < 0.5, "mean {mean}");
    assert!((1.5..6.0).contains(&sd), "sd {sd}");
    let bad = SynthParams {
        noise: -1.0,
        ..small(11)
    };
    assert!(generate(&bad).is_err());
}

#[test]
fn shadows_only_darken_and_keep_the_ground_truth() {
    let lit = scene(&small(12));
    let shadowed = scene(&SynthParams {
        shadows: true,
        ..small(12)
    });
    assert_same_ground_truth(&shadowed, &lit);
    // A shadow only removes sunlight: no sample gets brighter, and
    // (up to rounding) a pixel darkens where the sun's term is lost.
    let mut darker = 0usize;
    for (&s, &l) in shadowed.video.iter().zip(&lit.video) {
        assert!(s <= l, "a shadowed sample got brighter: {s} > {l}");
        darker += usize::from(l - s >= 8);
    }
    // The objects stand in the sun over a lit ground: some area falls in
    // shadow, but far from most of the image.
    let share = darker as f64 / lit.video.len() as f64;
    assert!((0.002..0.3).contains(&share), "darkened share {share}");
}

#[test]
fn camera_response_differs_per_view_and_repeats() {
    let plain = scene(&small(13));
    let params = SynthParams {
        camera_response: 1.0,
        ..small(13)
    };
    let (a, b) = (scene(&params), scene(&params));
    assert_eq!(a.video, b.video, "the same seed gives the same response");
    assert_same_ground_truth(&a, &plain);
    // Per view and channel, the mean level over the clip against the
    // plain render: the ratios differ between views (gain, white balance).
    let per_view = plain.video.len() / 3;
    let ratio = |v: usize, c: usize| -> f64 {
        let range = v * per_view..(v + 1) * per_view;
        let mean = |video: &[u8]| {
            let vals = video[range.clone()].iter().skip(c).step_by(3);
            vals.map(|&x| x as f64).sum::<f64>()
        };
        mean(&a.video) / mean(&plain.video)
    };
    let r: Vec<[f64; 3]> = (0..3)
        .map(|v| std::array::from_fn(|c| ratio(v, c)))
        .collect();
    let spread = |c: usize| {
        let vals = r.iter().map(|x| x[c]);
        vals.clone().fold(f64::MIN, f64::max) - vals.fold(f64::MAX, f64::min)
    };
    assert!(
        (0..3).any(|c| spread(c) > 0.05),
        "views respond alike: {r:?}"
    );
    let bad = SynthParams {
        camera_response: 1.5,
        ..small(13)
    };
    let msg = generate(&bad).unwrap_err().to_string();
    assert!(msg.contains("camera_response"), "{msg}");
}

/// Pins a small scene with shadows, camera response and noise the same
/// way (every optional stage of the renderer and sensor).
#[test]
fn shadowed_output_is_pinned_across_machines_and_features() {
    let s = scene(&SynthParams {
        shadows: true,
        camera_response: 1.0,
        noise: 2.0,
        ..small(1)
    });
    let d = digest(&s);
    assert_eq!(d, 0x8955_f986_43e6_c3f7, "digest {d:#018x}");
}

#[test]
fn flat_textures_smooth_the_surfaces_and_keep_the_ground_truth() {
    let plain = scene(&small(14));
    let params = SynthParams {
        flat_textures: 1.0,
        ..small(14)
    };
    let (a, b) = (scene(&params), scene(&params));
    assert_eq!(a.video, b.video, "the same seed gives the same textures");
    assert_same_ground_truth(&a, &plain);
    // Fine detail: the mean absolute difference of horizontally adjacent
    // samples. Without grain and at a lower frequency it drops clearly.
    let w = plain.params.width * 3;
    let detail = |video: &[u8]| {
        let pairs = video.chunks(w).flat_map(|row| row.windows(4).step_by(3));
        let (sum, count) = pairs.fold((0.0, 0usize), |(s, c), p| {
            (s + (p[0] as f64 - p[3] as f64).abs(), c + 1)
        });
        sum / count as f64
    };
    let (dp, da) = (detail(&plain.video), detail(&a.video));
    assert!(da < 0.8 * dp, "detail {da} flat against {dp} plain");
    let bad = SynthParams {
        flat_textures: 1.5,
        ..small(14)
    };
    let msg = generate(&bad).unwrap_err().to_string();
    assert!(msg.contains("flat_textures"), "{msg}");
}

/// Pins a small scene with photograph-like textures (with shadows), the
/// same way.
#[test]
fn flat_textured_output_is_pinned_across_machines_and_features() {
    let s = scene(&SynthParams {
        flat_textures: 0.5,
        shadows: true,
        ..small(2)
    });
    let d = digest(&s);
    assert_eq!(d, 0xc9bf_0a97_9814_eb5f, "digest {d:#018x}");
}
