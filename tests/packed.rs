//! Prepacked weight files (`mvtap convert --pack`): outputs bit-identical to
//! the plain weights' on every golden fixture, exact and fast, with no
//! packed copy on the heap; damaged or mismatched files refused with a
//! typed error.

mod common;

use std::path::PathBuf;

use common::*;
use mvtap::checkpoint::{load_any, load_any_with, pack_file, write_packed_store, ConfigOverrides};
use mvtap::weights::PackedFileError;
use mvtap::{Error, Precision, Resolution, Scene, TrackOptions, Tracker, Tracks};

fn temp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("packed");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(format!("{name}-{}.safetensors", std::process::id()))
}

fn run(tracker: &Tracker, scene: &Scene<'_>, iters: usize, precision: Precision) -> Tracks {
    let options = TrackOptions {
        iters,
        resolution: Resolution::Native,
        precision,
    };
    tracker.track(scene, &options).unwrap()
}

fn bits(t: &Tracks) -> Vec<u32> {
    t.tracks
        .iter()
        .chain(&t.visibility)
        .chain(&t.confidence)
        .map(|v| v.to_bits())
        .collect()
}

/// Packs fixture `name`'s weights, loads the packed file and compares
/// every output bit with the plain weights', in both precisions; the exact
/// outputs also against the fixture's expected values.
fn same_outputs(name: &str) {
    let mut case = load_case(name);
    let path = temp(name);
    write_packed_store(&case.weights, &case.config, name, 1, &path).unwrap();
    let plain = Tracker::with_config(&case.weights, &case.config).unwrap();
    let packed = Tracker::from_file(&path).unwrap();
    assert_eq!(packed.config(), &case.config, "{name}: stored config");
    assert_eq!(
        packed.packed_bytes(),
        0,
        "{name}: packed copies on the heap"
    );
    let scene = Scene::from_npz(&fixture_dir(name).join("input.npz")).unwrap();
    for precision in [Precision::Exact, Precision::Fast] {
        let (a, b) = (
            run(&plain, &scene, case.iters, precision),
            run(&packed, &scene, case.iters, precision),
        );
        assert!(
            bits(&a) == bits(&b),
            "{name} {}: packed file's outputs differ",
            precision.name()
        );
        if precision == Precision::Exact {
            let want = case.expected.read_f32("tracks").unwrap();
            assert_close_abs(&format!("{name} tracks"), &b.tracks, &want.data, TRACK_TOL);
        }
    }
    // The fast run read the file's bf16 tiles: none were made on the heap.
    assert_eq!(packed.packed_bytes(), 0, "{name}: bf16 copies made");
    // The same file held in memory (copied once) gives the same outputs.
    let bytes = std::fs::read(&path).unwrap();
    let in_memory = Tracker::from_bytes(&bytes).unwrap();
    let exact = run(&packed, &scene, case.iters, Precision::Exact);
    assert!(bits(&run(&in_memory, &scene, case.iters, Precision::Exact)) == bits(&exact));
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn packed_mvtap_tiny_gives_the_same_outputs() {
    same_outputs("mvtap_tiny");
}

#[test]
fn packed_tiny_variants_give_the_same_outputs() {
    same_outputs("mvtap_tiny_noview");
    same_outputs("mvtap_tiny_zeros");
}

#[test]
fn packed_mvtap_full_gives_the_same_outputs() {
    same_outputs("mvtap_full");
}

#[test]
fn packed_cotracker3_full_gives_the_same_outputs() {
    same_outputs("cotracker3_full");
}

/// A packed copy of the tiny fixture's weights and its bytes.
fn tiny_packed(tag: &str) -> (PathBuf, Vec<u8>) {
    let src = fixture_dir("mvtap_tiny").join("weights.safetensors");
    let path = temp(tag);
    let summary = pack_file(&src, &path, &ConfigOverrides::default()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(summary.bytes, bytes.len() as u64);
    (path, bytes)
}

/// The packed error `Tracker::from_file` gives for `bytes` written to a
/// file.
fn refusal(tag: &str, bytes: &[u8]) -> Error {
    let path = temp(tag);
    std::fs::write(&path, bytes).unwrap();
    let e = Tracker::from_file(&path).err().expect("refused");
    std::fs::remove_file(&path).unwrap();
    e
}

fn packed_source<'a>(e: &'a Error, path_tail: Option<&str>) -> &'a PackedFileError {
    match e {
        Error::Packed { path, source } => {
            if let Some(tail) = path_tail {
                assert!(path.to_string_lossy().contains(tail), "{e}");
            }
            source
        }
        other => panic!("not a packed-file error: {other}"),
    }
}

/// The header of a safetensors file as text and where its data starts.
fn header(bytes: &[u8]) -> (String, usize) {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    (String::from_utf8(bytes[8..8 + n].to_vec()).unwrap(), 8 + n)
}

/// `bytes` with the header text edited by `edit` (same length).
fn edit_header(bytes: &[u8], edit: impl Fn(&str) -> String) -> Vec<u8> {
    let (text, start) = header(bytes);
    let new = edit(&text);
    assert_eq!(new.len(), text.len(), "edit changes the header length");
    assert_ne!(new, text, "edit changed nothing");
    let mut out = bytes.to_vec();
    out[8..start].copy_from_slice(new.as_bytes());
    out
}

#[test]
fn the_packed_file_is_laid_out_as_documented() {
    let (path, bytes) = tiny_packed("layout");
    let (text, start) = header(&bytes);
    assert_eq!(start % 64, 0, "data section not 64-byte aligned");
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let meta = &json["__metadata__"];
    assert_eq!(meta["format"], "mvtap-packed");
    assert_eq!(
        meta["layout_version"],
        kernels::gemm::LAYOUT_VERSION.to_string()
    );
    let src = fixture_dir("mvtap_tiny").join("weights.safetensors");
    let src_hash = mvtap::weights::packed::hash_file(&src).unwrap();
    assert_eq!(meta["source_hash"], format!("{src_hash:016x}"));
    assert_eq!(meta["source"], "weights.safetensors");
    // Every packed tensor starts on a 64-byte line; packed weights are
    // not stored again.
    let store = load_any(&path).unwrap();
    let mut packed = 0;
    for (name, t) in json.as_object().unwrap() {
        if name.contains('@') {
            packed += 1;
            let begin = t["data_offsets"][0].as_u64().unwrap() as usize;
            assert_eq!((start + begin) % 64, 0, "{name} not 64-byte aligned");
        }
    }
    assert!(packed > 0);
    assert!(store.get("fnet.conv1.weight").is_none());
    assert!(store.get("fnet.conv1.bias").is_some());
    assert!(store
        .packed_names()
        .any(|n| n == "fnet.layer1.0.conv1.weight@winograd.15.bf16"));
    // Packing a packed file is refused.
    let again = pack_file(&path, &temp("again"), &ConfigOverrides::default());
    assert!(matches!(again, Err(Error::WeightFormat(m)) if m.contains("already a packed file")));
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_damaged_packed_file_is_refused() {
    let (path, bytes) = tiny_packed("damaged");
    let (_, start) = header(&bytes);
    // One flipped bit in the middle of the data, and in its last byte.
    for at in [start + (bytes.len() - start) / 2, bytes.len() - 1] {
        let mut b = bytes.clone();
        b[at] ^= 0x10;
        let e = refusal("flipped", &b);
        assert!(
            matches!(
                packed_source(&e, Some("flipped")),
                PackedFileError::Hash { .. }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("damaged"), "{e}");
    }
    // Truncated: the header promises more data than there is.
    let e = refusal("truncated", &bytes[..bytes.len() - 100]);
    assert!(matches!(e, Error::WeightFormat(_)), "{e}");
    // The recorded hash altered.
    let b = edit_header(&bytes, |h| {
        let at = h.find("\"packed_hash\":\"").unwrap() + 15;
        let flip = if &h[at..at + 1] == "0" { "1" } else { "0" };
        format!("{}{flip}{}", &h[..at], &h[at + 1..])
    });
    let e = refusal("rehashed", &b);
    assert!(
        matches!(packed_source(&e, None), PackedFileError::Hash { .. }),
        "{e}"
    );
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_packed_file_of_another_kernel_layout_is_refused() {
    let (path, bytes) = tiny_packed("version");
    let now = format!("\"layout_version\":\"{}\"", kernels::gemm::LAYOUT_VERSION);
    let other = format!(
        "\"layout_version\":\"{}\"",
        (kernels::gemm::LAYOUT_VERSION + 1) % 10
    );
    assert_eq!(now.len(), other.len());
    let b = edit_header(&bytes, |h| h.replace(&now, &other));
    let e = refusal("other-version", &b);
    assert!(
        matches!(packed_source(&e, None), PackedFileError::LayoutVersion { expected, .. } if *expected == kernels::gemm::LAYOUT_VERSION),
        "{e}"
    );
    assert!(e.to_string().contains("mvtap convert --pack"), "{e}");
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_packed_file_for_another_configuration_is_refused() {
    let (path, bytes) = tiny_packed("config");
    // Asked for another configuration than the one it was packed for.
    let mut cfg = load_case("mvtap_tiny").config;
    cfg.model_resolution = [64, 64];
    let overrides = ConfigOverrides {
        config: Some(cfg),
        ..Default::default()
    };
    let e = load_any_with(&path, &overrides).err().expect("refused");
    assert!(
        matches!(packed_source(&e, Some("config")), PackedFileError::Config { field } if field == "model_resolution"),
        "{e}"
    );
    // The stored configuration edited to one the packed matrices do not
    // fit (a wider latent: every encoder matrix has other shapes).
    let b = edit_header(&bytes, |h| {
        h.replace(r#"\"latent_dim\":32"#, r#"\"latent_dim\":64"#)
    });
    let e = refusal("edited", &b);
    assert!(
        matches!(packed_source(&e, None), PackedFileError::Layout { .. }),
        "{e}"
    );
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn packing_the_checkpoint_formats_gives_their_outputs() {
    // The tiny checkpoint as safetensors, .pth and .ckpt: each packed, and
    // the packed file against the plain one.
    let dir = fixture_dir("mvtap_tiny");
    let case = load_case("mvtap_tiny");
    let scene = Scene::from_npz(&dir.join("input.npz")).unwrap();
    for file in ["weights.safetensors", "checkpoint.pth", "checkpoint.ckpt"] {
        let path = temp(&format!("format-{file}"));
        pack_file(&dir.join(file), &path, &ConfigOverrides::default()).unwrap();
        let plain = Tracker::from_file(&dir.join(file)).unwrap();
        let packed = Tracker::from_file(&path).unwrap();
        assert_eq!(packed.config(), plain.config(), "{file}");
        let want = bits(&run(&plain, &scene, case.iters, Precision::Exact));
        let got = bits(&run(&packed, &scene, case.iters, Precision::Exact));
        assert!(got == want, "{file}: the packed file's outputs differ");
        std::fs::remove_file(&path).unwrap();
    }
}
