//! A run killed or interrupted while it writes never leaves a truncated
//! output and never destroys the result an earlier run left there: outputs
//! go to a hidden temporary file that is renamed over the target whole
//! (`mvtap::io::output`), and Ctrl-C ends a run cleanly (exit 130, a write
//! already begun completed first, no temporary file left behind).
#![cfg(unix)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn mvtap() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mvtap"))
}

/// A weight-free run over a scene large enough that writing its JSON
/// takes a visible moment.
struct Setup {
    dir: tempfile::TempDir,
    scene: PathBuf,
    /// What a complete run writes.
    fresh: Vec<u8>,
}

const OLD: &[u8] = b"{\"an older result\": true}\n";

impl Setup {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let scene = dir.path().join("scene.npz");
        let ok = mvtap()
            .args(["synth", "--seed", "7", "--views", "2", "--frames", "16"])
            .args(["--size", "96x128", "--points", "400", "--output"])
            .arg(&scene)
            .stderr(Stdio::null())
            .status()
            .unwrap();
        assert!(ok.success());
        let out = dir.path().join("reference.json");
        let ok = mvtap()
            .args(["track", "--quiet", "--input"])
            .arg(&scene)
            .arg("--output")
            .arg(&out)
            .status()
            .unwrap();
        assert!(ok.success());
        let fresh = std::fs::read(&out).unwrap();
        Self { dir, scene, fresh }
    }

    /// A folder holding an older result `out.json`, and a run writing it.
    fn start(&self, name: &str) -> (PathBuf, Child) {
        let folder = self.dir.path().join(name);
        std::fs::create_dir(&folder).unwrap();
        let target = folder.join("out.json");
        std::fs::write(&target, OLD).unwrap();
        let child = mvtap()
            .args(["track", "--quiet", "--input"])
            .arg(&self.scene)
            .arg("--output")
            .arg(&target)
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        (target, child)
    }
}

/// The names in `dir` other than `keep`.
fn others(dir: &Path, keep: &str) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != keep)
        .collect()
}

/// Waits (polling tightly) until the run's temporary output appears in
/// `dir`; false when the run ended first.
fn wait_for_temporary(dir: &Path, child: &mut Child) -> bool {
    let deadline = Instant::now() + Duration::from_secs(120);
    while Instant::now() < deadline {
        if !others(dir, "out.json").is_empty() {
            return true;
        }
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_micros(50));
    }
    panic!("the run neither wrote nor ended in 120 s");
}

fn signal(child: &Child, name: &str) {
    let ok = Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success(), "kill -{name}");
}

#[test]
fn a_run_killed_while_writing_leaves_the_older_result_whole() {
    let setup = Setup::new();
    let mut caught = 0;
    for attempt in 0..6 {
        let (target, mut child) = setup.start(&format!("kill{attempt}"));
        let dir = target.parent().unwrap();
        let mid_write = wait_for_temporary(dir, &mut child);
        let _ = child.kill(); // SIGKILL: no handler, no clean-up
        child.wait().unwrap();
        let now = std::fs::read(&target).unwrap();
        let leftovers = others(dir, "out.json");
        if now == OLD {
            caught += 1;
            assert!(
                mid_write,
                "attempt {attempt}: killed before writing but no temporary seen"
            );
        } else {
            assert!(
                now == setup.fresh,
                "attempt {attempt}: out.json is neither the older result nor a whole new one \
                 ({} bytes)",
                now.len()
            );
        }
        // Only the hidden temporary of the interrupted write may remain.
        for name in &leftovers {
            assert!(
                name.starts_with(".out.json.") && name.ends_with(".tmp"),
                "attempt {attempt}: unexpected file {name}"
            );
        }
    }
    assert!(caught > 0, "no attempt killed the run while it was writing");
}

#[test]
fn ctrl_c_before_the_write_stops_cleanly_and_keeps_the_older_result() {
    let setup = Setup::new();
    let (target, mut child) = setup.start("int");
    std::thread::sleep(Duration::from_millis(300));
    signal(&child, "INT");
    let status = child.wait().unwrap();
    let dir = target.parent().unwrap();
    assert_eq!(
        others(dir, "out.json"),
        Vec::<String>::new(),
        "files left behind"
    );
    let now = std::fs::read(&target).unwrap();
    if status.success() {
        // The run had already finished: then it wrote the whole result.
        assert_eq!(now, setup.fresh);
    } else {
        assert_eq!(status.code(), Some(130), "{status:?}");
        assert_eq!(now, OLD);
    }
}

#[test]
fn ctrl_c_while_writing_finishes_the_write_whole() {
    let setup = Setup::new();
    let (target, mut child) = setup.start("intw");
    let dir = target.parent().unwrap();
    let mid_write = wait_for_temporary(dir, &mut child);
    if mid_write {
        signal(&child, "INT");
    }
    let status = child.wait().unwrap();
    // The write that had begun is completed, then the process ends.
    assert_eq!(std::fs::read(&target).unwrap(), setup.fresh);
    if mid_write {
        assert!(status.success() || status.code() == Some(130), "{status:?}");
    }
    assert_eq!(
        others(dir, "out.json"),
        Vec::<String>::new(),
        "files left behind"
    );
}
