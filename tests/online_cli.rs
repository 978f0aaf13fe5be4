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

/// A synthetic rig written out for the command line: the clip, cameras
/// (static, frame 0's) and every point queried in every view at
/// half-pixel coordinates (exact in text), and empty view folders
/// `frames/cam{v}`.
struct Rig {
    s: mvtap::synth::SynthScene,
    dir: std::path::PathBuf,
    frames: std::path::PathBuf,
    cams: std::path::PathBuf,
    queries: std::path::PathBuf,
}

impl Rig {
    fn new(name: &str) -> Self {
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
        let dir = std::env::temp_dir().join(format!("mvtap-{name}-{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        let frames = dir.join("frames");
        let sc = s.scene();
        let (v_, t_, n_) = (sc.views, sc.frames, sc.points);
        for v in 0..v_ {
            std::fs::create_dir_all(frames.join(format!("cam{v}"))).unwrap();
        }
        let cams = dir.join("cameras.json");
        write_frame0_cameras(&sc, &cams);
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
        Self {
            s,
            dir,
            frames,
            cams,
            queries,
        }
    }

    /// `mvtap track` on the tiny fixture model with this rig's queries and
    /// cameras, reading `videos`.
    fn track(&self, videos: &[std::path::PathBuf]) -> Command {
        let weights = fixture_dir("mvtap_tiny").join("weights.safetensors");
        let mut c = mvtap();
        c.args(["track", "--quiet", "--resolution", "native", "--iters", "2"])
            .arg("--weights")
            .arg(weights)
            .arg("--queries")
            .arg(&self.queries)
            .arg("--cameras")
            .arg(&self.cams);
        for v in videos {
            c.arg("--video").arg(v);
        }
        c
    }

    /// Frame `t` of view `v` as a PNG in its folder.
    fn write_frame(&self, v: usize, t: usize) {
        let sc = self.s.scene();
        write_png(
            &self.frames.join(format!("cam{v}")).join(format!("{t}.png")),
            self.s.frame(v, t),
            sc.width,
            sc.height,
        );
    }
}

/// The rows of a CSV file written by `mvtap track`.
fn csv_rows(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect()
}

#[test]
fn follows_folders_being_written() {
    let rig = Rig::new("online-cli");
    let sc = rig.s.scene();
    let (v_, t_, n_) = (sc.views, sc.frames, sc.points);
    let (dir, frames) = (&rig.dir, &rig.frames);
    let mut online = rig.track(std::slice::from_ref(frames));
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
            rig.write_frame(v, t);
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
    assert!(rig
        .track(std::slice::from_ref(frames))
        .arg("--output")
        .arg(&off)
        .status()
        .unwrap()
        .success());
    let mut want = csv_rows(&off);
    let mut got = lines;
    want.sort();
    got.sort();
    assert_eq!(got, want);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn ffmpeg_sources_track_like_the_offline_run() {
    if !has_ffmpeg() {
        eprintln!("ffmpeg not on PATH: ffmpeg sources not tested");
        return;
    }
    let rig = Rig::new("online-ffmpeg");
    let sc = rig.s.scene();
    let (v_, t_, n_) = (sc.views, sc.frames, sc.points);
    // One lossless video per view, named after it (the view names the
    // cameras and queries use).
    let mut videos = Vec::new();
    for v in 0..v_ {
        for t in 0..t_ {
            rig.write_frame(v, t);
        }
        let video = rig.dir.join(format!("cam{v}.mkv"));
        let ok = Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-framerate", "10", "-i"])
            .arg(rig.frames.join(format!("cam{v}")).join("%d.png"))
            .args(["-c:v", "ffv1", "-pix_fmt", "bgr0"])
            .arg(&video)
            .status()
            .unwrap();
        assert!(ok.success(), "ffmpeg encoding {}", video.display());
        videos.push(video);
    }
    let online_csv = rig.dir.join("online.csv");
    output_ok(
        rig.track(&videos)
            .args(["--online", "--output"])
            .arg(&online_csv),
    );
    let offline_csv = rig.dir.join("offline.csv");
    assert!(rig
        .track(&videos)
        .arg("--output")
        .arg(&offline_csv)
        .status()
        .unwrap()
        .success());
    let mut got = csv_rows(&online_csv);
    let mut want = csv_rows(&offline_csv);
    assert_eq!(got.len(), 1 + v_ * t_ * n_);
    got.sort();
    want.sort();
    assert_eq!(got, want);
    // A source ffmpeg cannot open is an error naming it.
    let out = rig
        .track(&[rig.dir.join("missing.mkv")])
        .args(["--online", "--output", "-"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("--video") && e.contains("missing.mkv"), "{e}");
    std::fs::remove_dir_all(&rig.dir).ok();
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
