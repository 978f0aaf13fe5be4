//! The `mvtap` binary end to end.

mod common;

use std::process::Command;

use common::*;
use mvtap::io::npz::NpzReader;

fn mvtap() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mvtap"))
}

#[test]
fn track_native_reproduces_the_fixture() {
    let dir = fixture_dir("mvtap_tiny");
    let out = std::env::temp_dir().join(format!("mvtap-cli-{}.npz", std::process::id()));
    let status = mvtap()
        .args(["track", "--quiet", "--resolution", "native", "--weights"])
        .arg(dir.join("weights.safetensors"))
        .arg("--input")
        .arg(dir.join("input.npz"))
        .arg("--output")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let mut pred = NpzReader::open(&out).unwrap();
    let mut exp = NpzReader::open(dir.join("expected.npz")).unwrap();
    let tracks = pred.read_f32("tracks").unwrap();
    assert_eq!(tracks.shape, vec![2, 12, 5, 2]);
    assert_close_abs(
        "tracks",
        &tracks.data,
        &exp.read_f32("tracks").unwrap().data,
        TRACK_TOL,
    );
    for key in ["visibility", "confidence"] {
        let p = pred.read_f32(key).unwrap();
        assert_eq!(p.shape, vec![2, 12, 5]);
        assert_close_abs(key, &p.data, &exp.read_f32(key).unwrap().data, PROB_TOL);
    }
    std::fs::remove_file(out).ok();
}

#[test]
fn errors_are_one_line_and_non_zero() {
    let dir = fixture_dir("mvtap_tiny");
    let out = mvtap()
        .args([
            "track",
            "--weights",
            "/definitely/missing.safetensors",
            "--output",
            "/tmp/x.npz",
            "--input",
        ])
        .arg(dir.join("input.npz"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.starts_with("mvtap: error: loading weights"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");

    let out = mvtap()
        .args(["track", "--resolution", "50x50", "--weights"])
        .arg(dir.join("weights.safetensors"))
        .arg("--input")
        .arg(dir.join("input.npz"))
        .args(["--output", "/tmp/x.npz"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("divisible by the stride"));
}

/// Runs `mvtap args` in `dir`; its stdout, or a panic with its stderr.
fn mvtap_in(dir: &std::path::Path, args: &[&str]) -> String {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mvtap"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "mvtap {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// A fresh temporary folder for one test.
fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("mvtap_cli_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `mvtap lift --output x.csv` writes the query file `--queries` reads: the
/// lifted queries track exactly like the lifted scene npz.
#[test]
fn lift_csv_queries_track_like_the_lifted_npz() {
    let dir = temp_dir("lift_csv");
    let run = |args: &[&str]| mvtap_in(&dir, args);
    run(&[
        "synth",
        "--seed",
        "5",
        "--views",
        "2",
        "--frames",
        "8",
        "--size",
        "96x128",
        "--points",
        "10",
        "--output",
        "scene.npz",
    ]);
    run(&[
        "lift",
        "--input",
        "scene.npz",
        "--view",
        "0",
        "--output",
        "lifted.csv",
    ]);
    run(&[
        "lift",
        "--input",
        "scene.npz",
        "--view",
        "0",
        "--output",
        "lifted.npz",
    ]);
    let csv = std::fs::read_to_string(dir.join("lifted.csv")).unwrap();
    assert!(
        csv.starts_with("point,view,t,x,y\n") && csv.lines().count() > 10,
        "{csv}"
    );
    run(&[
        "track",
        "--input",
        "scene.npz",
        "--queries",
        "lifted.csv",
        "--output",
        "a.npz",
    ]);
    run(&["track", "--input", "lifted.npz", "--output", "b.npz"]);
    assert_eq!(
        std::fs::read(dir.join("a.npz")).unwrap(),
        std::fs::read(dir.join("b.npz")).unwrap(),
        "tracks from the lifted CSV differ from the lifted npz"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `mvtap eval` scores the CSV and JSON files `mvtap track` writes exactly
/// as it scores its npz: same numbers from the three formats.
#[test]
fn eval_reads_track_csv_and_json() {
    let dir = temp_dir("eval_files");
    let run = |args: &[&str]| mvtap_in(&dir, args);
    run(&[
        "synth",
        "--seed",
        "4",
        "--views",
        "2",
        "--frames",
        "6",
        "--size",
        "64x80",
        "--points",
        "8",
        "--output",
        "scene.npz",
    ]);
    let mut scores = Vec::new();
    for pred in ["pred.npz", "pred.csv", "pred.json"] {
        run(&["track", "--input", "scene.npz", "--output", pred]);
        scores.push(run(&[
            "eval",
            "--gt",
            "scene.npz",
            "--pred",
            pred,
            "--json",
        ]));
    }
    assert!(scores[0].contains("average_jaccard"), "{}", scores[0]);
    assert_eq!(scores[0], scores[1], "csv scores differ from npz");
    assert_eq!(scores[0], scores[2], "json scores differ from npz");
    let _ = std::fs::remove_dir_all(&dir);
}
