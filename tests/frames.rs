//! Frame sources on real files written by the tests: PNG folders (and,
//! with ffmpeg on PATH, video files) track exactly like the in-memory npz
//! scene; natural order, view selection, and every bad input names what
//! is wrong.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use common::{fixture_dir, has_ffmpeg, output_ok};
use mvtap::io::frames::{self, folder::ImageSequence, FrameSource, ViewFrames};
use mvtap::synth::{generate, SynthParams, SynthScene};
use mvtap::tracker::{Klt, NoObserver, PointTracker, Triangulated};
use mvtap::{OwnedScene, Resolution, Scene, TrackOptions, Tracker, Tracks};

/// A fresh folder under the system temp dir, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let p = std::env::temp_dir().join(format!("mvtap_frames_{}_{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// 3 views x 12 frames at 64x64 (the tiny model's native size).
fn synth() -> SynthScene {
    generate(&SynthParams {
        seed: 7,
        views: 3,
        frames: 12,
        height: 64,
        width: 64,
        points: 20,
        supersample: 1,
        ..SynthParams::default()
    })
    .unwrap()
}

fn save_png(path: &Path, h: usize, w: usize, rgb: &[u8]) {
    image::RgbImage::from_raw(w as u32, h as u32, rgb.to_vec())
        .unwrap()
        .save(path)
        .unwrap();
}

/// Writes `DIR/cam<v>/<t>.png` with unpadded numbers (so `10.png` sorts
/// after `9.png` only in natural order) and returns DIR.
fn write_folders(scene: &Scene, dir: &Path) -> PathBuf {
    let root = dir.join("frames");
    for v in 0..scene.views {
        let d = root.join(format!("cam{v}"));
        std::fs::create_dir_all(&d).unwrap();
        for t in 0..scene.frames {
            save_png(
                &d.join(format!("{t}.png")),
                scene.height,
                scene.width,
                &scene.frame(v, t).unwrap(),
            );
        }
    }
    root
}

/// The npz path (written and read back) and the same scene streamed from
/// PNG folders.
fn both(dir: &Path) -> (OwnedScene, OwnedScene) {
    let s = synth();
    let npz = dir.join("scene.npz");
    s.scene().write_npz(&npz).unwrap();
    let memory = Scene::from_npz(&npz).unwrap();
    let root = write_folders(&memory, dir);
    let source: Arc<dyn FrameSource> = Arc::new(frames::open(&[root], None).unwrap());
    let streamed = Scene::streamed(
        source,
        memory.queries.clone(),
        memory.intrinsics.clone(),
        memory.extrinsics.clone(),
    )
    .unwrap();
    (memory, streamed)
}

fn bits(x: &[f32]) -> Vec<u32> {
    x.iter().map(|v| v.to_bits()).collect()
}

fn assert_same(a: &Tracks, b: &Tracks) {
    assert_eq!((a.views, a.frames, a.points), (b.views, b.frames, b.points));
    assert_eq!(bits(&a.tracks), bits(&b.tracks));
    assert_eq!(bits(&a.visibility), bits(&b.visibility));
    assert_eq!(bits(&a.confidence), bits(&b.confidence));
}

#[test]
fn png_folders_read_back_the_frames_in_natural_order() {
    let dir = TempDir::new("order");
    let (memory, streamed) = both(&dir.0);
    assert!(streamed.video.bytes().is_none(), "the folder scene streams");
    assert_eq!(streamed.view_name(1), "cam1");
    let seq = ImageSequence::open(&dir.0.join("frames/cam0")).unwrap();
    let names: Vec<String> = seq
        .files()
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    let expected: Vec<String> = (0..12).map(|t| format!("{t}.png")).collect();
    assert_eq!(names, expected);
    for v in 0..memory.views {
        for t in 0..memory.frames {
            assert_eq!(
                memory.frame(v, t).unwrap(),
                streamed.frame(v, t).unwrap(),
                "view {v} frame {t}"
            );
        }
    }
}

#[test]
fn klt_on_png_folders_equals_the_npz_bit_for_bit() {
    let dir = TempDir::new("klt");
    let (memory, streamed) = both(&dir.0);
    let o = TrackOptions::default();
    let a = Klt::default().track(&memory, &o, &mut NoObserver).unwrap();
    let b = Klt::default()
        .track(&streamed, &o, &mut NoObserver)
        .unwrap();
    assert_same(&a, &b);
    let tri = Triangulated::<Klt>::default();
    let a = tri.track(&memory, &o, &mut NoObserver).unwrap();
    let b = tri.track(&streamed, &o, &mut NoObserver).unwrap();
    assert_same(&a, &b);
}

#[test]
fn learned_model_on_png_folders_equals_the_npz_bit_for_bit() {
    let dir = TempDir::new("learned");
    let (memory, streamed) = both(&dir.0);
    let tracker =
        Tracker::from_file(&fixture_dir("mvtap_tiny").join("weights.safetensors")).unwrap();
    let o = TrackOptions {
        iters: 4,
        resolution: Resolution::Native,
        ..Default::default()
    };
    let a = tracker.track(&memory, &o).unwrap();
    let b = tracker.track(&streamed, &o).unwrap();
    assert_same(&a, &b);
    // Resized to a fixed resolution on the way in: the same again.
    let o = TrackOptions {
        resolution: Resolution::Fixed {
            height: 48,
            width: 56,
        },
        ..o
    };
    assert_same(
        &tracker.track(&memory, &o).unwrap(),
        &tracker.track(&streamed, &o).unwrap(),
    );
}

#[test]
fn views_are_picked_and_ordered_by_name() {
    let dir = TempDir::new("views");
    let (memory, _) = both(&dir.0);
    let root = dir.0.join("frames");
    let pick = ["cam2".to_string(), "cam0".to_string()];
    let src = frames::open(std::slice::from_ref(&root), Some(&pick)).unwrap();
    assert_eq!(src.names(), &pick);
    let mut buf = vec![0u8; 64 * 64 * 3];
    src.read_frame(0, 5, &mut buf).unwrap();
    assert_eq!(&buf[..], &memory.frame(2, 5).unwrap()[..]);
    src.read_frame(1, 11, &mut buf).unwrap();
    assert_eq!(&buf[..], &memory.frame(0, 11).unwrap()[..]);
    // Each path one view (repeated --video), in the order given.
    let src = frames::open(&[root.join("cam1"), root.join("cam0")], None).unwrap();
    assert_eq!(src.names(), &["cam1".to_string(), "cam0".to_string()]);
    let err = frames::open(&[root], Some(&["cam9".to_string()]))
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("cam9") && err.contains("cam0, cam1, cam2"),
        "{err}"
    );
}

#[test]
fn mismatched_views_are_errors_naming_the_view() {
    let dir = TempDir::new("mismatch");
    let (memory, _) = both(&dir.0);
    let root = dir.0.join("frames");
    std::fs::remove_file(root.join("cam1/11.png")).unwrap();
    let err = frames::open(std::slice::from_ref(&root), None)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("view cam1") && err.contains("11 frames"),
        "{err}"
    );
    std::fs::remove_dir_all(root.join("cam1")).unwrap();
    // cam2's frames at another size.
    for t in 0..12 {
        let small: Vec<u8> = memory.frame(2, t).unwrap()[..32 * 64 * 3].to_vec();
        save_png(&root.join(format!("cam2/{t}.png")), 32, 64, &small);
    }
    let err = frames::open(std::slice::from_ref(&root), None)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("view cam2") && err.contains("64x32"), "{err}");
    // Within one folder, a frame of another size names the file.
    save_png(&root.join("cam0/3.png"), 32, 64, &vec![0u8; 32 * 64 * 3]);
    let err = ImageSequence::open(&root.join("cam0"))
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("3.png"), "{err}");
}

#[test]
fn corrupt_png_is_an_error_naming_the_file() {
    let dir = TempDir::new("corrupt");
    let (_, _) = both(&dir.0);
    let root = dir.0.join("frames");
    // Not an image at all: found when the headers are read.
    std::fs::write(root.join("cam1/4.png"), b"this is not a png").unwrap();
    let err = frames::open(std::slice::from_ref(&root), None)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("4.png"), "{err}");
    // A PNG cut short after its header: found when the tracker reads it.
    let dir2 = TempDir::new("corrupt2");
    let (memory, _) = both(&dir2.0);
    let root = dir2.0.join("frames");
    let path = root.join("cam2/7.png");
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let source: Arc<dyn FrameSource> = Arc::new(frames::open(&[root], None).unwrap());
    let streamed = Scene::streamed(
        source,
        memory.queries.clone(),
        memory.intrinsics.clone(),
        memory.extrinsics.clone(),
    )
    .unwrap();
    let err = Klt::default()
        .track(&streamed, &TrackOptions::default(), &mut NoObserver)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("cam2") && err.contains("7.png"), "{err}");
}

#[test]
fn csv_and_json_round_trip() {
    let dir = TempDir::new("tracks");
    let (memory, _) = both(&dir.0);
    let mut tr = Klt::default()
        .track(&memory, &TrackOptions::default(), &mut NoObserver)
        .unwrap();
    // Values the formats must carry exactly: a fraction, a NaN.
    tr.visibility[0] = 0.123_456_79;
    tr.tracks[3] = f32::NAN;
    let csv = dir.0.join("t.csv");
    tr.write_file(&csv, 0.5, &[]).unwrap();
    let back = Tracks::from_csv(&csv).unwrap();
    assert_same(&tr, &back);
    // The visible column follows the threshold given.
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "view,frame,point,x,y,visible,visibility,confidence"
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), tr.views * tr.frames * tr.points);
    for (i, row) in rows.iter().enumerate() {
        let f: Vec<&str> = row.split(',').collect();
        let (v, t, p) = (
            i / (tr.frames * tr.points),
            i / tr.points % tr.frames,
            i % tr.points,
        );
        assert_eq!(f[..3], [v.to_string(), t.to_string(), p.to_string()]);
        let visible = tr.visibility[i] * tr.confidence[i] > 0.5;
        assert_eq!(f[5], if visible { "1" } else { "0" }, "row {i}");
    }
    let json = dir.0.join("t.json");
    let names = vec!["a".to_string(), "b".to_string(), "c".to_string()];
    tr.write_file(&json, 0.6, &names).unwrap();
    let back = Tracks::from_json(&json).unwrap();
    assert_same(&tr, &back);
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(doc["view_names"], serde_json::json!(["a", "b", "c"]));
    assert!(
        doc["tracks"][0][0][1][1].is_null(),
        "NaN is written as null"
    );
    let i = (2 * tr.frames + 5) * tr.points + 3;
    assert_eq!(
        doc["visible"][2][5][3].as_bool().unwrap(),
        tr.visibility[i] * tr.confidence[i] > 0.6
    );
    let err = tr
        .write_file(&dir.0.join("t.txt"), 0.6, &[])
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("t.txt") && err.contains(".csv"), "{err}");
}

fn mvtap() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mvtap"))
}

#[test]
fn track_writes_csv_and_overlay_and_checks_the_extension_first() {
    let dir = TempDir::new("cli");
    let (_, _) = both(&dir.0);
    let npz = dir.0.join("scene.npz");
    let csv = dir.0.join("out.csv");
    let bad = mvtap()
        .args(["track", "--quiet", "--input"])
        .arg(&npz)
        .arg("--output")
        .arg(dir.0.join("out.xyz"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let msg = String::from_utf8_lossy(&bad.stderr);
    assert!(msg.contains("out.xyz") && msg.contains(".json"), "{msg}");
    // Without ffmpeg on PATH the overlay falls back to PNGs.
    let png_dir = dir.0.join("overlay_png");
    output_ok(
        mvtap()
            .env("PATH", "")
            .args(["track", "--quiet", "--input"])
            .arg(&npz)
            .arg("--output")
            .arg(&csv)
            .arg("--overlay")
            .arg(&png_dir),
    );
    let tr = Tracks::from_csv(&csv).unwrap();
    assert_eq!((tr.views, tr.frames), (3, 12));
    for v in 0..3 {
        for t in 0..12 {
            let p = png_dir.join(format!("view_{v}/frame_{t:05}.png"));
            let img = image::open(&p).unwrap();
            assert_eq!((img.width(), img.height()), (64, 64), "{}", p.display());
        }
    }
    if has_ffmpeg() {
        let mp4_dir = dir.0.join("overlay_mp4");
        output_ok(
            mvtap()
                .args(["track", "--quiet", "--input"])
                .arg(&npz)
                .arg("--output")
                .arg(dir.0.join("out.json"))
                .arg("--overlay")
                .arg(&mp4_dir),
        );
        for v in 0..3 {
            let mp4 =
                frames::ffmpeg::FfmpegVideo::open(&mp4_dir.join(format!("view_{v}.mp4"))).unwrap();
            assert_eq!((mp4.frames(), mp4.size()), (12, (64, 64)));
        }
    } else {
        eprintln!("ffmpeg not on PATH: MP4 overlay not tested");
    }
}

#[test]
fn video_files_through_ffmpeg_equal_the_frames() {
    let dir = TempDir::new("ffmpeg");
    let (memory, _) = both(&dir.0);
    let root = dir.0.join("frames");
    let videos = dir.0.join("videos");
    std::fs::create_dir_all(&videos).unwrap();
    let files: Vec<PathBuf> = (0..3).map(|v| videos.join(format!("cam{v}.mkv"))).collect();
    // Without ffmpeg on PATH: an error naming the tool and the file.
    std::fs::write(&files[0], b"not decoded").unwrap();
    let out = mvtap()
        .env("PATH", "")
        .args(["track", "--grid", "2", "--video"])
        .arg(&files[0])
        .args(["--output", "x.csv"])
        .output()
        .unwrap();
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && msg.contains("ffprobe") && msg.contains("cam0.mkv"),
        "{msg}"
    );
    if !has_ffmpeg() {
        eprintln!("ffmpeg not on PATH: video decoding not tested");
        return;
    }
    // Lossless RGB (FFV1) so the decoded frames must equal the PNGs.
    for (v, f) in files.iter().enumerate() {
        let ok = Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-framerate", "10", "-i"])
            .arg(root.join(format!("cam{v}/%d.png")))
            .args(["-c:v", "ffv1", "-pix_fmt", "bgr0"])
            .arg(f)
            .status()
            .unwrap();
        assert!(ok.success());
    }
    let src: Arc<dyn FrameSource> = Arc::new(frames::open(&[videos], None).unwrap());
    assert_eq!(
        (src.views(), src.frames(), src.height(), src.width()),
        (3, 12, 64, 64)
    );
    assert_eq!(src.view_name(2), "cam2");
    let streamed = Scene::streamed(
        src.clone(),
        memory.queries.clone(),
        memory.intrinsics.clone(),
        memory.extrinsics.clone(),
    )
    .unwrap();
    // Forwards, backwards (decoder restarts) and jumping about.
    let mut buf = vec![0u8; 64 * 64 * 3];
    for &(v, t) in &[
        (0, 0),
        (0, 11),
        (0, 3),
        (1, 10),
        (1, 9),
        (2, 0),
        (0, 2),
        (1, 11),
    ] {
        src.read_frame(v, t, &mut buf).unwrap();
        assert_eq!(
            &buf[..],
            &memory.frame(v, t).unwrap()[..],
            "view {v} frame {t}"
        );
    }
    let o = TrackOptions::default();
    assert_same(
        &Klt::default().track(&memory, &o, &mut NoObserver).unwrap(),
        &Klt::default()
            .track(&streamed, &o, &mut NoObserver)
            .unwrap(),
    );
    // A file that is not a video names the file.
    std::fs::write(dir.0.join("broken.mp4"), b"garbage").unwrap();
    let err = frames::open(&[dir.0.join("broken.mp4")], None)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("broken.mp4"), "{err}");
}

#[test]
fn track_video_with_a_grid_equals_the_npz_with_that_grid() {
    let dir = TempDir::new("cli_video");
    let (_, _) = both(&dir.0);
    let run = |input: &[&std::ffi::OsStr], out: &Path| {
        let o = mvtap()
            .args(["track", "--quiet", "--refine", "none", "--grid", "3"])
            .args(input)
            .arg("--output")
            .arg(out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read(out).unwrap()
    };
    let npz = dir.0.join("scene.npz");
    let frames = dir.0.join("frames");
    let a = run(&["--input".as_ref(), npz.as_os_str()], &dir.0.join("a.csv"));
    let b = run(
        &["--video".as_ref(), frames.as_os_str()],
        &dir.0.join("b.csv"),
    );
    assert_eq!(a, b, "the CSV from frame folders differs from the npz's");
    let o = mvtap()
        .args(["track", "--video"])
        .arg(&frames)
        .arg("--output")
        .arg(dir.0.join("c.csv"))
        .output()
        .unwrap();
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && msg.contains("--queries"), "{msg}");
}

/// `src` rewritten with every entry deflated (as `np.savez_compressed`).
fn deflate_npz(src: &Path, dst: &Path) {
    use std::io::{Read, Write};
    let mut z = zip::ZipArchive::new(std::fs::File::open(src).unwrap()).unwrap();
    let mut w = zip::ZipWriter::new(std::fs::File::create(dst).unwrap());
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    for i in 0..z.len() {
        let mut f = z.by_index(i).unwrap();
        let mut data = Vec::new();
        f.read_to_end(&mut data).unwrap();
        w.start_file(f.name(), opts).unwrap();
        w.write_all(&data).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn an_uncompressed_npz_video_streams_from_the_file_with_the_same_tracks() {
    let dir = TempDir::new("npz_stream");
    let npz = dir.0.join("scene.npz");
    synth().scene().write_npz(&npz).unwrap();
    let memory = Scene::from_npz(&npz).unwrap();
    let streamed = Scene::open_npz(&npz).unwrap();
    assert!(memory.video.bytes().is_some());
    assert!(streamed.video.bytes().is_none(), "a stored video streams");
    assert_eq!(streamed.layout(), memory.layout());
    assert_eq!(streamed.queries, memory.queries);
    assert_eq!(streamed.view_name(1), memory.view_name(1));
    for v in 0..memory.views {
        for t in 0..memory.frames {
            assert_eq!(streamed.frame(v, t).unwrap(), memory.frame(v, t).unwrap());
        }
    }
    let tracker =
        Tracker::from_file(&fixture_dir("mvtap_tiny").join("weights.safetensors")).unwrap();
    let o = TrackOptions {
        iters: 2,
        resolution: Resolution::Native,
        ..Default::default()
    };
    assert_same(
        &tracker.track(&memory, &o).unwrap(),
        &tracker.track(&streamed, &o).unwrap(),
    );
    let k = TrackOptions::default();
    assert_same(
        &Klt::default().track(&memory, &k, &mut NoObserver).unwrap(),
        &Klt::default()
            .track(&streamed, &k, &mut NoObserver)
            .unwrap(),
    );
    // A compressed video cannot be read in place: it is read whole.
    let deflated = dir.0.join("deflated.npz");
    deflate_npz(&npz, &deflated);
    let whole = Scene::open_npz(&deflated).unwrap();
    assert_eq!(whole.video.bytes(), memory.video.bytes());
    // The file cut short under an open scene: an error naming it, not a
    // panic or made-up frames.
    std::fs::write(&npz, b"").unwrap();
    let e = tracker.track(&streamed, &o).unwrap_err().to_string();
    assert!(e.contains("scene.npz"), "{e}");
}
