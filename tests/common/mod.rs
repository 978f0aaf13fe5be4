//! Shared test support: fixture cases, formula weights, stage collection
//! and allclose-style comparisons.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::PathBuf;

use mvtap::config::ModelConfig;
use mvtap::io::npz::{Array, NpzReader};
use mvtap::weights::{formula::formula_store, load_safetensors_file, WeightStore};
use mvtap::Observer;

pub fn fixture_dir(case: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(case)
}

/// One golden case: configuration, iterations and its weights.
pub struct Case {
    pub name: String,
    pub config: ModelConfig,
    pub iters: usize,
    pub weights: WeightStore,
    pub expected: NpzReader,
}

pub fn load_case(name: &str) -> Case {
    let dir = fixture_dir(name);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("case.json")).unwrap()).unwrap();
    let config: ModelConfig = serde_json::from_value(json["config"].clone()).unwrap();
    let weights = match json["weights"].as_str().unwrap() {
        "formula" => formula_store(&config).unwrap(),
        file => load_safetensors_file(&dir.join(file)).unwrap(),
    };
    Case {
        name: name.to_string(),
        config,
        iters: json["iters"].as_u64().unwrap() as usize,
        weights,
        expected: NpzReader::open(dir.join("expected.npz")).unwrap(),
    }
}

/// Collects every stage tensor the model reports, keyed by name.
#[derive(Default)]
pub struct Collector {
    pub stages: HashMap<String, Array<f32>>,
    /// (view, frame) -> encoder output `[C][H/4][W/4]`.
    pub encoder: HashMap<(usize, usize), Array<f32>>,
}

impl Observer for Collector {
    fn wants_stages(&self) -> bool {
        true
    }
    fn encoder_output(&mut self, view: usize, frame: usize, shape: [usize; 3], data: &[f32]) {
        self.encoder.insert(
            (view, frame),
            Array {
                shape: shape.to_vec(),
                data: data.to_vec(),
            },
        );
    }
    fn stage(&mut self, key: &str, first_view: usize, shape: &[usize], data: &[f32]) {
        if first_view == 0 {
            self.stages.insert(
                key.to_string(),
                Array {
                    shape: shape.to_vec(),
                    data: data.to_vec(),
                },
            );
        }
    }
}

/// Largest absolute difference; panics on a shape mismatch.
pub fn max_abs_diff(name: &str, got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(
        got.len(),
        want.len(),
        "{name}: {} values, expected {}",
        got.len(),
        want.len()
    );
    got.iter()
        .zip(want)
        .map(|(a, b)| {
            if a.is_finite() {
                (a - b).abs()
            } else {
                f32::INFINITY
            }
        })
        .fold(0.0, f32::max)
}

/// Asserts |got - want| <= tol everywhere.
pub fn assert_close_abs(name: &str, got: &[f32], want: &[f32], tol: f32) {
    let d = max_abs_diff(name, got, want);
    assert!(d <= tol, "{name}: max abs diff {d:e} > {tol:e}");
}

/// max |got - want| / max |want| (0 when `want` is all zeros and matched).
pub fn rel_max_diff(name: &str, got: &[f32], want: &[f32]) -> f32 {
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs()));
    let d = max_abs_diff(name, got, want);
    if d == 0.0 {
        0.0
    } else {
        d / scale
    }
}

/// Asserts |got - want| <= rel * max|want| everywhere; returns the ratio.
pub fn assert_close_rel_max(name: &str, got: &[f32], want: &[f32], rel: f32) -> f32 {
    let r = rel_max_diff(name, got, want);
    assert!(r <= rel, "{name}: max abs diff {r:e} x max|want| > {rel:e}");
    r
}

/// Tolerances of fixtures/README.md.
pub const TRACK_TOL: f32 = 2e-3;
pub const PROB_TOL: f32 = 2e-4;
pub const STAGE_REL: f32 = 2e-4;

/// Runs `cmd` and returns its output, panicking with the command and its
/// stderr unless it succeeded.
pub fn output_ok(cmd: &mut std::process::Command) -> std::process::Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Whether `ffmpeg` and `ffprobe` run (tests of video files skip, and say
/// so, without them).
pub fn has_ffmpeg() -> bool {
    ["ffmpeg", "ffprobe"].iter().all(|t| {
        std::process::Command::new(t)
            .arg("-version")
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

/// Writes `scene`'s frame-0 cameras to `path` as mvtap camera JSON, views
/// named `cam0`, `cam1`, ... (static cameras, as the online CLI reads them).
pub fn write_frame0_cameras(scene: &mvtap::Scene, path: &std::path::Path) {
    let t_ = scene.frames;
    let (k, e) = (
        scene.intrinsics.as_ref().unwrap(),
        scene.extrinsics.as_ref().unwrap(),
    );
    let rows = |m: &[f32], n: usize| -> Vec<Vec<f64>> {
        m.chunks(n)
            .map(|r| r.iter().map(|&x| x as f64).collect())
            .collect()
    };
    let mut views = serde_json::Map::new();
    for v in 0..scene.views {
        views.insert(
            format!("cam{v}"),
            serde_json::json!({
                "K": rows(&k[v * t_ * 9..v * t_ * 9 + 9], 3),
                "matrix": rows(&e[v * t_ * 16..v * t_ * 16 + 16], 4),
            }),
        );
    }
    std::fs::write(
        path,
        serde_json::json!({ "convention": "world_to_camera", "views": views }).to_string(),
    )
    .unwrap();
}
