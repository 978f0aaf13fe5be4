//! What each fuzz target does with its bytes: the readers mvtap runs on
//! files from outside, on arbitrary input. Every call must return (an
//! error is fine); a panic, an abort or a hang is a bug. Shared by the
//! libFuzzer targets (`fuzz/fuzz_targets/*.rs`) and the stable replay test
//! (`tests/fuzz_regressions.rs`), so that a kept input replays through
//! exactly the code it crashed.

use std::io::Write;
use std::path::Path;

use mvtap::io::cameras::{colmap, json as camera_json, opencv_yaml, CameraRequest};
use mvtap::io::queries::{parse_queries, QueryRequest};

/// The reader targets, by name (`fuzz/corpus/<name>/`).
pub const TARGETS: [&str; 11] = [
    "npz",
    "npy",
    "colmap",
    "opencv_yaml",
    "camera_json",
    "queries",
    "tracks_csv",
    "tracks_json",
    "occlusion_model",
    "frame",
    "scene",
];

/// Runs target `name` on `data`.
pub fn run(name: &str, data: &[u8]) {
    match name {
        "npz" => npz(data),
        "npy" => npy(data),
        "colmap" => colmap_text(data),
        "opencv_yaml" => yaml(data),
        "camera_json" => cameras_json(data),
        "queries" => queries(data),
        "tracks_csv" => tracks_csv(data),
        "tracks_json" => tracks_json(data),
        "occlusion_model" => occlusion_model(data),
        "frame" => frame(data),
        "scene" => scene(data),
        other => panic!("no fuzz target {other}"),
    }
}

fn text(data: &[u8]) -> String {
    String::from_utf8_lossy(data).into_owned()
}

/// Every array of an npz archive, read as each type.
pub fn npz(data: &[u8]) {
    // A small per-array limit: fuzzing must not allocate what a real
    // video would.
    let Ok(r) = mvtap::io::npz::NpzReader::new(std::io::Cursor::new(data), "f.npz".into()) else {
        return;
    };
    let mut r = r.with_limit(1 << 24);
    for name in r.names() {
        let _ = r.shape(&name);
        let _ = r.read_f32(&name);
        let _ = r.read_u8(&name);
        let _ = r.read_bool(&name);
        if let Ok(a) = r.read_f64(&name) {
            assert_eq!(a.data.len(), a.shape.iter().product::<usize>());
        }
    }
}

/// One `.npy` file, as the only member of an npz.
pub fn npy(data: &[u8]) {
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let opts =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    if zip.start_file("a.npy", opts).is_err() || zip.write_all(data).is_err() {
        return;
    }
    let Ok(bytes) = zip.finish() else { return };
    npz(&bytes.into_inner());
}

fn views() -> Vec<String> {
    vec!["cam0".into(), "cam1".into()]
}

fn frame_files() -> Vec<Vec<String>> {
    vec![
        vec!["0.png".into(), "1.png".into()],
        vec!["0.png".into(), "1.png".into()],
    ]
}

/// COLMAP `cameras.txt` and `images.txt`, split at the first `\0`.
pub fn colmap_text(data: &[u8]) {
    let t = text(data);
    let (cams, imgs) = t.split_once('\0').unwrap_or((&t, ""));
    let (v, f) = (views(), frame_files());
    for files in [&f[..], &[]] {
        let request = CameraRequest {
            views: &v,
            frame_files: files,
            frames: 2,
            image_size: Some((64, 48)),
        };
        let _ = colmap::parse(Path::new("model"), cams, imgs, &request);
    }
}

/// OpenCV FileStorage YAML.
pub fn yaml(data: &[u8]) {
    if let Ok(f) = opencv_yaml::parse(Path::new("intri.yml"), &text(data)) {
        for key in f.entries.keys() {
            let _ = f.matrix(key, &[(3, 3), (1, 5), (5, 1), (3, 1), (1, 3)]);
        }
    }
}

/// mvtap's camera JSON.
pub fn cameras_json(data: &[u8]) {
    let (v, f) = (views(), frame_files());
    let request = CameraRequest {
        views: &v,
        frame_files: &f,
        frames: 2,
        image_size: Some((64, 48)),
    };
    let _ = camera_json::parse(Path::new("cams.json"), &text(data), &request);
}

/// Query CSV or JSON.
pub fn queries(data: &[u8]) {
    let v = views();
    let request = QueryRequest {
        views: &v,
        frames: 4,
        width: 64,
        height: 48,
    };
    if let Ok(q) = parse_queries(Path::new("q.csv"), &text(data), &request) {
        assert_eq!(q.queries.len(), v.len() * q.points * 3);
    }
}

/// A prediction CSV (`eval --pred`).
pub fn tracks_csv(data: &[u8]) {
    if let Ok(t) = mvtap::Tracks::parse_csv(Path::new("p.csv"), &text(data)) {
        assert_eq!(t.visibility.len(), t.views * t.frames * t.points);
    }
}

/// A prediction JSON (`eval --pred`).
pub fn tracks_json(data: &[u8]) {
    if let Ok(t) = mvtap::Tracks::parse_json(Path::new("p.json"), &text(data)) {
        assert_eq!(t.tracks.len(), 2 * t.views * t.frames * t.points);
    }
}

/// An occlusion model (`--occlusion-model`), read and checked as the CLI does.
pub fn occlusion_model(data: &[u8]) {
    if let Ok(m) = serde_json::from_str::<mvtap::occlusion::OcclusionModel>(&text(data)) {
        let _ = m.validate();
    }
}

/// One PNG/JPEG frame through the frame reader's checks and decoder.
pub fn frame(data: &[u8]) {
    if let Ok(img) = mvtap::io::frames::folder::decode_frame(Path::new("f.png"), data, None) {
        assert_eq!(
            img.as_raw().len(),
            img.width() as usize * img.height() as usize * 3
        );
    }
}

/// The scene the C and wasm entry points build from flat arrays: the
/// dimensions and values come from the input, the buffers have the
/// lengths the dimensions imply (capped so that fuzzing stays small).
pub fn scene(data: &[u8]) {
    if data.len() < 12 {
        return;
    }
    let dim = |i: usize| u16::from_le_bytes([data[2 * i], data[2 * i + 1]]) as usize;
    let (v, t, h, w, n) = (dim(0) % 9, dim(1) % 33, dim(2), dim(3), dim(4) % 65);
    let flags = data[10];
    let rest = &data[12..];
    let floats: Vec<f32> = rest
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let at = |i: usize| floats.get(i % floats.len().max(1)).copied().unwrap_or(0.0);
    let video_len = v * t * h * w * 3;
    if video_len > 1 << 22 {
        return;
    }
    let video: Vec<u8> = (0..video_len)
        .map(|i| rest.get(i % rest.len().max(1)).copied().unwrap_or(0))
        .collect();
    let queries: Vec<f32> = (0..v * n * 3).map(at).collect();
    let cams = flags & 1 != 0;
    let scene = mvtap::Scene {
        video: video.into(),
        queries,
        intrinsics: cams.then(|| (0..v * t * 9).map(|i| at(i + 7)).collect()),
        extrinsics: cams.then(|| (0..v * t * 16).map(|i| at(i + 13)).collect()),
        distortion: (flags & 2 != 0).then(|| (0..v * t * 5).map(|i| at(i + 3)).collect()),
        views: v,
        frames: t,
        height: h,
        width: w,
        points: n,
    };
    if scene.validate().is_ok() && flags & 4 != 0 && video_len <= 1 << 16 {
        // Small valid scenes are tracked too (the weight-free tracker).
        use mvtap::PointTracker;
        let _ = mvtap::tracker::Klt::default().track(
            &scene,
            &mvtap::TrackOptions::default(),
            &mut mvtap::tracker::NoObserver,
        );
    }
}
