//! `mvtap quality --dir`: the quality table on a folder of scene files
//! equals the table of the same scenes scored in memory, and bad folders
//! or files give errors that name them.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::output_ok;
use mvtap::eval::quality::{markdown_table, LabelledScene, Method, QualityTally};
use mvtap::eval::scene_dir::{benchmark_files, scene_files, SceneDirError};
use mvtap::geometry::refine::RefineParams;
use mvtap::io::npz::NpzWriter;
use mvtap::klt::KltParams;
use mvtap::occlusion::OcclusionModel;
use mvtap::synth::{generate, SynthParams, SynthScene};

const METHODS: [Method; 4] = [
    Method::PerView,
    Method::TriangulateFinal,
    Method::TriangulateWindow(4),
    Method::Occlusion,
];

fn small(seed: u64) -> SynthScene {
    generate(&SynthParams {
        seed,
        views: 3,
        frames: 8,
        height: 96,
        width: 128,
        points: 40,
        ..SynthParams::default()
    })
    .unwrap()
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mvtap-quality-dir-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Two scenes written to a folder (file names out of seed order, to check
/// the name ordering) and the same scenes in memory, in file-name order.
fn folder_and_scenes(name: &str) -> (PathBuf, Vec<SynthScene>) {
    let dir = temp_dir(name);
    let a = small(31);
    let b = small(32);
    b.write_npz(dir.join("a_32.npz")).unwrap();
    a.write_npz(dir.join("b_31.npz")).unwrap();
    std::fs::write(dir.join("notes.txt"), "not a scene").unwrap();
    (dir, vec![b, a])
}

#[test]
fn a_folder_scores_like_the_scenes_in_memory() {
    let (dir, scenes) = folder_and_scenes("lib");
    let (klt, refine) = (KltParams::default(), RefineParams::default());
    let files = scene_files(&dir).unwrap();
    assert_eq!(files.len(), 2, "{files:?}");
    let mut seen = Vec::new();
    let (rows, always) = benchmark_files(
        &files,
        &METHODS,
        &klt,
        &refine,
        &OcclusionModel::fitted(),
        None,
        |p| seen.push(p.to_path_buf()),
    )
    .unwrap();
    assert_eq!(seen, files);

    let occlusion = OcclusionModel::fitted();
    let mut tally = QualityTally::new(&METHODS, &klt, &refine, &occlusion, None);
    for s in &scenes {
        tally.add(&LabelledScene::from_synth(s)).unwrap();
    }
    let (expected, expected_always) = tally.finish().unwrap();
    assert_eq!(rows.len(), METHODS.len());
    assert_eq!(always, expected_always);
    assert!(always > 0.0 && always < 1.0, "{always}");
    for (r, e) in rows.iter().zip(&expected) {
        assert_eq!(r.label, e.label);
        assert_eq!(r.metrics, e.metrics, "{}", r.label);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The table without its time column.
fn without_times(table: &str) -> Vec<String> {
    table
        .lines()
        .filter(|l| l.starts_with("| "))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').collect();
            cells[..cells.len() - 2].join("|")
        })
        .collect()
}

#[test]
fn the_cli_prints_the_same_table() {
    let (dir, scenes) = folder_and_scenes("cli");
    let out = output_ok(
        Command::new(env!("CARGO_BIN_EXE_mvtap"))
            .args(["quality", "--no-opencv", "--window", "4", "--dir"])
            .arg(&dir),
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let (klt, refine) = (KltParams::default(), RefineParams::default());
    let occlusion = OcclusionModel::fitted();
    let mut tally = QualityTally::new(&METHODS, &klt, &refine, &occlusion, None);
    for s in &scenes {
        tally.add(&LabelledScene::from_synth(s)).unwrap();
    }
    let (rows, always) = tally.finish().unwrap();
    assert_eq!(without_times(&text), without_times(&markdown_table(&rows)));
    assert!(
        text.contains(&format!(
            "always visible would score OA {:.1}",
            100.0 * always
        )),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_cli_refuses_dir_with_a_set() {
    let dir = temp_dir("conflict");
    let out = Command::new(env!("CARGO_BIN_EXE_mvtap"))
        .args(["quality", "--set", "heldout", "--dir"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cannot be used with"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

fn error_of(dir: &Path) -> SceneDirError {
    let files = match scene_files(dir) {
        Ok(f) => f,
        Err(e) => return e,
    };
    let (klt, refine) = (KltParams::default(), RefineParams::default());
    benchmark_files(
        &files,
        &METHODS[..1],
        &klt,
        &refine,
        &OcclusionModel::fitted(),
        None,
        |_| {},
    )
    .unwrap_err()
}

#[test]
fn bad_folders_and_files_are_named_in_the_error() {
    let missing = std::env::temp_dir().join("mvtap-quality-dir-no-such-folder");
    let e = error_of(&missing);
    assert!(matches!(e, SceneDirError::Dir { .. }), "{e}");
    assert!(e.to_string().contains("no-such-folder"), "{e}");

    let empty = temp_dir("empty");
    let e = error_of(&empty);
    assert!(matches!(e, SceneDirError::Empty { .. }), "{e}");

    // a scene without ground truth
    let no_gt = temp_dir("nogt");
    let s = small(33);
    s.scene().write_npz(&no_gt.join("bare.npz")).unwrap();
    let e = error_of(&no_gt);
    assert!(e.to_string().contains("bare.npz"), "{e}");

    // ground truth for another number of points than the queries
    let bad = temp_dir("mismatch");
    let (v, t, n) = (s.params.views, s.params.frames, s.params.points);
    let path = bad.join("short.npz");
    let mut z = NpzWriter::create(&path).unwrap();
    z.add_u8(
        "video",
        &[v, t, s.params.height, s.params.width, 3],
        &s.video,
    )
    .unwrap();
    z.add_f32("queries", &[v, n, 3], &s.queries).unwrap();
    z.add_f32("intrinsics", &[v, t, 3, 3], &s.intrinsics)
        .unwrap();
    z.add_f32("extrinsics", &[v, t, 4, 4], &s.extrinsics)
        .unwrap();
    let keep = n - 1;
    let tracks: Vec<f32> = s
        .gt_tracks
        .chunks_exact(2 * n)
        .flat_map(|c| c[..2 * keep].to_vec())
        .collect();
    let vis: Vec<bool> = s
        .gt_visibility
        .chunks_exact(n)
        .flat_map(|c| c[..keep].to_vec())
        .collect();
    z.add_f32("gt_tracks", &[v, t, keep, 2], &tracks).unwrap();
    z.add_bool("gt_visibility", &[v, t, keep], &vis).unwrap();
    z.finish().unwrap();
    let e = error_of(&bad);
    assert!(e.to_string().contains("short.npz"), "{e}");
    for d in [empty, no_gt, bad] {
        let _ = std::fs::remove_dir_all(&d);
    }
}
