//! Every input the fuzzers keep (`fuzz/regressions/<target>/`: crashes,
//! hangs and allocations found and fixed) and every seed of their corpora
//! (`fuzz/corpus/<target>/`), replayed through the same reader code the
//! fuzz targets run (`fuzz/readers.rs`), on stable Rust: a fixed crash
//! stays fixed without nightly or cargo-fuzz.

#[path = "../fuzz/readers.rs"]
mod readers;

use std::path::Path;

fn replay(kind: &str) -> usize {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz")
        .join(kind);
    let mut count = 0;
    for target in readers::TARGETS {
        let dir = root.join(target);
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut files: Vec<_> = entries.map(|e| e.unwrap().path()).collect();
        files.sort();
        for file in files.iter().filter(|f| f.is_file()) {
            let data = std::fs::read(file).unwrap();
            let run = std::panic::catch_unwind(|| readers::run(target, &data));
            assert!(run.is_ok(), "{target}: {} panics", file.display());
            count += 1;
        }
    }
    count
}

#[test]
fn every_corpus_seed_reads_without_a_panic() {
    let n = replay("corpus");
    assert!(n >= 2 * readers::TARGETS.len(), "only {n} seeds found");
}

#[test]
fn every_kept_crash_stays_fixed() {
    replay("regressions");
}

#[test]
fn the_seeds_are_read_as_the_formats_they_are() {
    // The seeds are worth fuzzing from only if they are valid inputs: the
    // fuzzer then starts deep inside each reader.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    let read = |t: &str, f: &str| std::fs::read(root.join(t).join(f)).unwrap();
    let text = |t: &str, f: &str| String::from_utf8(read(t, f)).unwrap();
    let v = vec!["cam0".to_string(), "cam1".to_string()];
    let request = mvtap::io::queries::QueryRequest {
        views: &v,
        frames: 4,
        width: 64,
        height: 48,
    };
    for f in ["plain.csv", "points.csv", "list.json", "object.json"] {
        mvtap::io::queries::parse_queries(Path::new(f), &text("queries", f), &request).unwrap();
    }
    mvtap::Tracks::parse_csv(Path::new("t"), &text("tracks_csv", "two.csv")).unwrap();
    mvtap::Tracks::parse_json(Path::new("t"), &text("tracks_json", "two.json")).unwrap();
    let m: mvtap::occlusion::OcclusionModel =
        serde_json::from_str(&text("occlusion_model", "fitted.json")).unwrap();
    assert_eq!(m, mvtap::occlusion::OcclusionModel::fitted());
    mvtap::io::cameras::opencv_yaml::parse(Path::new("i"), &text("opencv_yaml", "intri.yml"))
        .unwrap();
    mvtap::io::frames::folder::decode_frame(Path::new("f"), &read("frame", "rgb.png"), None)
        .unwrap();
    let files = vec![
        vec!["0.png".to_string(), "1.png".to_string()],
        vec!["0.png".to_string(), "1.png".to_string()],
    ];
    let cams = mvtap::io::cameras::CameraRequest {
        views: &v,
        frame_files: &files,
        frames: 2,
        image_size: Some((64, 48)),
    };
    mvtap::io::cameras::json::parse(Path::new("c"), &text("camera_json", "static.json"), &cams)
        .unwrap();
    let colmap = text("colmap", "per_frame");
    let (c, i) = colmap.split_once('\0').unwrap();
    mvtap::io::cameras::colmap::parse(Path::new("m"), c, i, &cams).unwrap();
}
