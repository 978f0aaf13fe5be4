//! `mvtap track --online` following frame folders while a writer adds
//! frames: rows stream out before the stream ends, and they equal the
//! offline `mvtap track` on the finished folders.

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use common::*;
use mvtap::synth::{generate, QueryMode, SynthParams};

fn mvtap() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mvtap"))
}

fn write_png(path: &Path, rgb: &[u8], w: usize, h: usize) {
    let part = path.with_extension("png.part");
    image::RgbImage::from_raw(w as u32, h as u32, rgb.to_vec())
        .unwrap()
        .save_with_format(&part, image::ImageFormat::Png)
        .unwrap();
    std::fs::rename(&part, path).unwrap();
}

#[test]
fn follows_folders_being_written() {
    let s = generate(&SynthParams {
        seed: 9800,
        views: 2,
        frames: 14,
        height: 48,
        width: 64,
        points: 5,
        supersample: 1,
        query_mode: QueryMode::Random,
        ..SynthParams::default()
    })
    .unwrap();
    let sc = s.scene();
    let (v_, t_, n_, h, w) = (sc.views, sc.frames, sc.points, sc.height, sc.width);
    let dir = std::env::temp_dir().join(format!("mvtap-online-cli-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let frames = dir.join("frames");
    for v in 0..v_ {
        std::fs::create_dir_all(frames.join(format!("cam{v}"))).unwrap();
    }
    // Static cameras (frame 0's) and every point queried in every view, at
    // half-pixel coordinates (exact in text).
    let (k, e) = (
        sc.intrinsics.as_ref().unwrap(),
        sc.extrinsics.as_ref().unwrap(),
    );
    let mut views = serde_json::Map::new();
    for v in 0..v_ {
        let kk = &k[v * t_ * 9..v * t_ * 9 + 9];
        let ee = &e[v * t_ * 16..v * t_ * 16 + 16];
        let rows = |m: &[f32], n: usize| -> Vec<Vec<f64>> {
            m.chunks(n)
                .map(|r| r.iter().map(|&x| x as f64).collect())
                .collect()
        };
        views.insert(
            format!("cam{v}"),
            serde_json::json!({ "K": rows(kk, 3), "matrix": rows(ee, 4) }),
        );
    }
    let cams = dir.join("cameras.json");
    std::fs::write(
        &cams,
        serde_json::json!({ "convention": "world_to_camera", "views": views }).to_string(),
    )
    .unwrap();
    let mut q = String::from("view,t,x,y,point\n");
    for v in 0..v_ {
        for p in 0..n_ {
            let t = (p * 3 + v) % t_;
            q += &format!(
                "cam{v},{t},{},{},{p}\n",
                4.5 + 9.0 * p as f32,
                6.5 + 7.0 * p as f32
            );
        }
    }
    let queries = dir.join("queries.csv");
    std::fs::write(&queries, q).unwrap();
    let weights = fixture_dir("mvtap_tiny").join("weights.safetensors");
    let common_args = |c: &mut Command| {
        c.args(["track", "--quiet", "--resolution", "native", "--iters", "2"])
            .arg("--weights")
            .arg(&weights)
            .arg("--video")
            .arg(&frames)
            .arg("--queries")
            .arg(&queries)
            .arg("--cameras")
            .arg(&cams);
    };
    let mut online = mvtap();
    common_args(&mut online);
    let mut child = online
        .args(["--online", "--idle-timeout", "4", "--output", "-"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel::<String>();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            if tx.send(line.unwrap()).is_err() {
                break;
            }
        }
    });
    let write_frame = |t: usize| {
        for v in 0..v_ {
            write_png(
                &frames.join(format!("cam{v}")).join(format!("{t}.png")),
                s.frame(v, t),
                w,
                h,
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    // Not frames: another extension, and a file still being written.
    std::fs::write(frames.join("cam0").join("notes.txt"), "x").unwrap();
    std::fs::write(frames.join("cam1").join("99.png.part"), "partial").unwrap();
    // The first window (8 frames for this model) makes frames 0..4 final:
    // their rows must come out while the stream is still open.
    for t in 0..8 {
        write_frame(t);
    }
    let mut lines = Vec::new();
    while !lines.iter().any(|l: &String| l.starts_with("1,0,")) {
        lines.push(
            rx.recv_timeout(Duration::from_secs(300))
                .expect("frame 0's rows before the stream ends"),
        );
    }
    for t in 8..t_ {
        write_frame(t);
    }
    let status = child.wait().unwrap();
    reader.join().unwrap();
    lines.extend(rx.try_iter());
    assert!(status.success());
    assert_eq!(lines[0], mvtap::track_files::CSV_HEADER);
    assert_eq!(lines.len(), 1 + v_ * t_ * n_);
    // Frames in order.
    let frame_of = |l: &str| l.split(',').nth(1).unwrap().parse::<usize>().unwrap();
    assert!(lines[1..]
        .windows(2)
        .all(|p| frame_of(&p[0]) <= frame_of(&p[1])));
    // The offline run over the finished folders gives the same rows.
    std::fs::remove_file(frames.join("cam1").join("99.png.part")).unwrap();
    let off = dir.join("offline.csv");
    let mut offline = mvtap();
    common_args(&mut offline);
    assert!(offline
        .arg("--output")
        .arg(&off)
        .status()
        .unwrap()
        .success());
    let mut want: Vec<String> = std::fs::read_to_string(&off)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    let mut got = lines;
    want.sort();
    got.sort();
    assert_eq!(got, want);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn online_errors_name_the_flag() {
    let dir = std::env::temp_dir().join(format!("mvtap-online-err-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("cam0")).unwrap();
    let run = |extra: &[&str]| {
        let out = mvtap()
            .args(["track", "--online", "--video"])
            .arg(&dir)
            .args(extra)
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    let weights = fixture_dir("mvtap_tiny").join("weights.safetensors");
    let weights = weights.to_str().unwrap();
    // Without weights the weight-free tracker runs online too: it waits
    // for frames like the learned ones.
    let e = run(&["--grid", "2", "--output", "-", "--idle-timeout", "0.3"]);
    assert!(e.contains("no frame arrived"), "{e}");
    let e = run(&["--weights", weights, "--grid", "2", "--output", "x.npz"]);
    assert!(e.contains("--output must be a .csv file or -"), "{e}");
    let e = run(&[
        "--weights",
        weights,
        "--grid",
        "2",
        "--output",
        "-",
        "--idle-timeout",
        "0.3",
    ]);
    assert!(e.contains("no frame arrived"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
