//! `mvtap track --manifest FILE --shard I/N`: the shards, run as separate
//! processes as a scheduler would, write exactly the files of one serial run.

use std::path::{Path, PathBuf};
use std::process::Command;

fn mvtap(dir: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_mvtap"));
    c.current_dir(dir);
    for var in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_ARRAY_TASK_COUNT",
        "JOB_COMPLETION_INDEX",
    ] {
        c.env_remove(var);
    }
    c
}

fn ok(c: &mut Command) -> String {
    let out = c.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{c:?}: {stderr}");
    stderr
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mvtap_manifest_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Five small synthetic clips (four scene npz files and one frame folder)
/// and a manifest listing them, relative to its folder.
fn clips(dir: &Path) {
    std::fs::create_dir_all(dir.join("clips")).unwrap();
    // One small clip: `mvtap synth` with `seed` and `extra` arguments.
    let synth = |seed: &str, extra: &[&str]| {
        ok(mvtap(dir)
            .args(["synth", "--seed", seed, "--views", "2", "--frames", "6"])
            .args(["--size", "48x64", "--points", "6", "--supersample", "1"])
            .args(extra));
    };
    for seed in 0..4 {
        synth(
            &seed.to_string(),
            &["--output", &format!("clips/c{seed}.npz")],
        );
    }
    synth(
        "9",
        &["--output", "clips/f.npz", "--frames-dir", "clips/frames"],
    );
    std::fs::write(
        dir.join("clips/list.txt"),
        "# four scenes and one frame folder\nc0.npz\nc1.npz\n\nc2.npz\nc3.npz\nframes\n",
    )
    .unwrap();
}

fn track(dir: &Path, out: &str, extra: &[&str]) -> Command {
    let mut c = mvtap(dir);
    c.args([
        "track",
        "--manifest",
        "clips/list.txt",
        "--output",
        &format!("{out}/{{clip}}.npz"),
        "--grid",
        "3",
    ])
    .args(extra);
    c
}

fn outputs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

#[test]
fn shards_as_processes_equal_one_serial_run() {
    let dir = temp_dir("shards");
    clips(&dir);
    ok(&mut track(&dir, "serial", &[]));
    let serial = outputs(&dir.join("serial"));
    let names: Vec<&str> = serial.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        ["c0.npz", "c1.npz", "c2.npz", "c3.npz", "frames.npz"]
    );

    // Three shards by flag, run at the same time.
    let running: Vec<_> = (0..3)
        .map(|i| {
            track(&dir, "flag", &["--shard", &format!("{i}/3")])
                .spawn()
                .unwrap()
        })
        .collect();
    for mut child in running {
        assert!(child.wait().unwrap().success());
    }
    assert_eq!(outputs(&dir.join("flag")), serial);

    // Two shards from a Slurm array (--array=1-2) and two from a
    // Kubernetes Indexed Job.
    for id in ["1", "2"] {
        let stderr = ok(track(&dir, "slurm", &[])
            .env("SLURM_ARRAY_TASK_ID", id)
            .env("SLURM_ARRAY_TASK_MIN", "1")
            .env("SLURM_ARRAY_TASK_COUNT", "2"));
        let index = id.parse::<usize>().unwrap() - 1;
        assert!(stderr.contains(&format!("shard {index}/2")), "{stderr}");
    }
    assert_eq!(outputs(&dir.join("slurm")), serial);
    for index in ["0", "1"] {
        ok(track(&dir, "k8s", &["--shards", "2"]).env("JOB_COMPLETION_INDEX", index));
    }
    assert_eq!(outputs(&dir.join("k8s")), serial);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_manifests_and_shards_are_refused() {
    let dir = temp_dir("bad");
    std::fs::create_dir_all(dir.join("clips")).unwrap();
    std::fs::write(dir.join("clips/list.txt"), "missing.npz\n").unwrap();
    let fails = |c: &mut Command| {
        let out = c.output().unwrap();
        assert!(!out.status.success(), "{c:?} succeeded");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = fails(&mut track(&dir, "out", &["--shard", "3/3"]));
    assert!(e.contains("0 <= I < N"), "{e}");
    let e = fails(mvtap(&dir).args([
        "track",
        "--manifest",
        "clips/list.txt",
        "--output",
        "out.npz",
    ]));
    assert!(e.contains("{clip}"), "{e}");
    // A clip that fails is named, and the process fails.
    let e = fails(&mut track(&dir, "out", &[]));
    assert!(e.contains("missing") && e.contains("1 clip(s)"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
