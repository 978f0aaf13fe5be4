//! PyTorch checkpoints: the fixture checkpoints convert bit for bit and
//! every layout and storage type is read (hostile files are in
//! `checkpoint_hostile.rs`).

mod checkpoint_common;
mod common;

use checkpoint_common::*;
use mvtap::checkpoint::{
    write_safetensors, ConfigOverrides, Layout, Limits, OutDType, TorchCheckpoint,
};
use mvtap::config::{Family, ModelConfig};
use safetensors::SafeTensors;

// ---------------------------------------------------------------- fixtures

#[test]
fn lightning_ckpt_converts_bit_for_bit() {
    let ckpt = TorchCheckpoint::open(&fixture("checkpoint.ckpt"), &Limits::default()).unwrap();
    assert_eq!(ckpt.layout(), Layout::LightningStateDict);
    // The configuration comes from the shapes plus the OmegaConf hyper-parameters.
    assert_eq!(
        ckpt.config(&ConfigOverrides::default()).unwrap(),
        case_config()
    );
    let out = tmp("ckpt.safetensors");
    let n = write_safetensors(&ckpt, &out, OutDType::F32, &case_config()).unwrap();
    assert_eq!(n, 114);
    let written = std::fs::read(&out).unwrap();
    assert_same_tensors(
        &written,
        &std::fs::read(fixture("weights.safetensors")).unwrap(),
    );
    assert_eq!(stored_config(&written), case_config());
}

#[test]
fn bare_pth_converts_bit_for_bit() {
    let ckpt = TorchCheckpoint::open(&fixture("checkpoint.pth"), &Limits::default()).unwrap();
    assert_eq!(ckpt.layout(), Layout::Bare);
    assert!(ckpt.hyper_parameters().is_none());
    // Shapes cannot tell the model resolution; everything else is inferred.
    let inferred = ckpt.config(&ConfigOverrides::default()).unwrap();
    assert_eq!(inferred.model_resolution, [384, 512]);
    let overrides = ConfigOverrides {
        model_resolution: Some([96, 128]),
        ..Default::default()
    };
    assert_eq!(ckpt.config(&overrides).unwrap(), case_config());
    let out = tmp("pth.safetensors");
    write_safetensors(&ckpt, &out, OutDType::F32, &case_config()).unwrap();
    assert_same_tensors(
        &std::fs::read(&out).unwrap(),
        &std::fs::read(fixture("weights.safetensors")).unwrap(),
    );
}

#[test]
fn fixture_tensors_are_mapped_in_place_and_equal() {
    let reference = mvtap::weights::load_safetensors_file(&fixture("weights.safetensors")).unwrap();
    for file in ["checkpoint.ckpt", "checkpoint.pth"] {
        let store = mvtap::checkpoint::load_any(&fixture(file)).unwrap();
        assert_eq!(store.len(), reference.len(), "{file}");
        for name in reference.names() {
            let (a, b) = (store.get(name).unwrap(), reference.get(name).unwrap());
            assert!(a.is_mapped(), "{file}: {name} was copied");
            assert_eq!(a.shape(), b.shape());
            let bits = |t: &mvtap::weights::Tensor| {
                t.data().iter().map(|x| x.to_bits()).collect::<Vec<_>>()
            };
            assert_eq!(bits(a), bits(b), "{file}: {name}");
        }
        assert_eq!(store.config().unwrap().family, Family::Mvtap);
    }
    // And from memory: the same values, owned.
    let bytes = std::fs::read(fixture("checkpoint.ckpt")).unwrap();
    let ckpt = TorchCheckpoint::from_bytes(&bytes, &Limits::default()).unwrap();
    let store = ckpt.to_weight_store(&ConfigOverrides::default()).unwrap();
    let t = store.get("fnet.conv1.weight").unwrap();
    assert!(!t.is_mapped());
    assert_eq!(t.data(), reference.get("fnet.conv1.weight").unwrap().data());
    assert_eq!(store.config().unwrap(), case_config());
}

#[test]
fn f16_and_bf16_outputs_round_from_f32() {
    let ckpt = TorchCheckpoint::open(&fixture("checkpoint.pth"), &Limits::default()).unwrap();
    for (dtype, st) in [
        (OutDType::F16, safetensors::Dtype::F16),
        (OutDType::BF16, safetensors::Dtype::BF16),
    ] {
        let out = tmp(&format!("half-{dtype:?}.safetensors"));
        write_safetensors(&ckpt, &out, dtype, &case_config()).unwrap();
        let bytes = std::fs::read(&out).unwrap();
        let s = SafeTensors::deserialize(&bytes).unwrap();
        let t = s.tensor("fnet.conv1.weight").unwrap();
        assert_eq!(t.dtype(), st);
        let src = ckpt
            .tensors()
            .iter()
            .find(|t| t.name == "fnet.conv1.weight")
            .unwrap();
        let f = f32::from_le_bytes(ckpt.bytes(src)[..4].try_into().unwrap());
        let h = match dtype {
            OutDType::F16 => half::f16::from_le_bytes([t.data()[0], t.data()[1]]).to_f32(),
            _ => half::bf16::from_le_bytes([t.data()[0], t.data()[1]]).to_f32(),
        };
        assert!((f - h).abs() <= f.abs() * 1e-2, "{f} vs {h}");
        assert_ne!(f, 0.0);
    }
}

/// Tracks the fixture scene natively with `store` (and its own
/// configuration) and compares with `expected.npz` at the fixture README's
/// tolerances.
fn track_fixture(store: &mvtap::weights::WeightStore) {
    use mvtap::io::npz::NpzReader;
    use mvtap::{Resolution, Scene, TrackOptions, Tracker};
    let config = store.config().unwrap();
    assert_eq!(config, case_config());
    let scene = Scene::from_npz(&fixture("input.npz")).unwrap();
    let options = TrackOptions {
        iters: 4,
        resolution: Resolution::Native,
        ..Default::default()
    };
    let out = Tracker::with_config(store, &config)
        .unwrap()
        .track(&scene, &options)
        .unwrap();
    let mut exp = NpzReader::open(fixture("expected.npz")).unwrap();
    common::assert_close_abs(
        "tracks",
        &out.tracks,
        &exp.read_f32("tracks").unwrap().data,
        common::TRACK_TOL,
    );
    common::assert_close_abs(
        "visibility",
        &out.visibility,
        &exp.read_f32("visibility").unwrap().data,
        common::PROB_TOL,
    );
    common::assert_close_abs(
        "confidence",
        &out.confidence,
        &exp.read_f32("confidence").unwrap().data,
        common::PROB_TOL,
    );
}

#[test]
fn tracking_from_the_lightning_ckpt_matches_expected() {
    // The configuration (model resolution included) comes from the checkpoint.
    track_fixture(&mvtap::checkpoint::load_any(&fixture("checkpoint.ckpt")).unwrap());
}

#[test]
fn tracker_from_file_accepts_checkpoints() {
    // What `mvtap track --weights` uses.
    let t = mvtap::Tracker::from_file(&fixture("checkpoint.ckpt")).unwrap();
    assert_eq!(t.config(), &case_config());
    let t = mvtap::Tracker::from_file(&fixture("checkpoint.pth")).unwrap();
    assert_eq!(t.config().model_resolution, [384, 512]);
}

#[test]
fn tracking_from_the_bare_pth_matches_expected() {
    let overrides = ConfigOverrides {
        model_resolution: Some([96, 128]),
        ..Default::default()
    };
    track_fixture(
        &mvtap::checkpoint::load_any_with(&fixture("checkpoint.pth"), &overrides).unwrap(),
    );
}

// ------------------------------------------------------- hand-made files

#[test]
fn layouts_bare_lightning_and_model_key() {
    let data = f32_bytes(&[1.0, 2.0, 3.0]);
    let mut p = P::new();
    p.op(b"}(").str("epoch").int(3).str("state_dict").op(b"}(");
    p.str("model.a.weight")
        .tensor("FloatStorage", "0", 3, 0, &[3], &[1])
        .op(b"u");
    p.str("hyper_parameters")
        .op(b"}(")
        .str("lr")
        .op(b"G?\x1a6\xe2\xeb\x1cC-")
        .op(b"u");
    p.op(b"u");
    let ck = read(&archive(&p.done(), &[("0", data.clone())], false, &[])).unwrap();
    assert_eq!(ck.layout(), Layout::LightningStateDict);
    assert_eq!(ck.tensors()[0].name, "a.weight");
    assert_eq!(values(&ck, "a.weight"), vec![1.0, 2.0, 3.0]);

    let mut p = P::new();
    p.op(b"}(")
        .str("model")
        .op(b"}(")
        .str("b")
        .tensor("FloatStorage", "0", 3, 0, &[3], &[1]);
    p.op(b"u").str("optimizer").op(b"}u");
    let ck = read(&archive(&p.done(), &[("0", data.clone())], false, &[])).unwrap();
    assert_eq!(ck.layout(), Layout::ModelKey);
    assert_eq!(ck.tensors()[0].name, "b");

    let ck = read(&archive(
        &one_tensor(3, 0, &[3], &[1]),
        &[("0", data)],
        true,
        &[],
    ))
    .unwrap();
    assert_eq!(ck.layout(), Layout::Bare);
    assert_eq!(values(&ck, "w"), vec![1.0, 2.0, 3.0]);
}

#[test]
fn strides_offsets_and_shared_storage() {
    // Storage 0..12; `t` is its 3x4 transpose (stride 1, 3) from offset 0,
    // `s` a 2x2 slice at offset 5 with stride (4, 1), `e` an expanded row.
    let data = f32_bytes(&(0..12).map(|i| i as f32).collect::<Vec<_>>());
    let mut p = P::new();
    p.op(b"}(");
    p.str("t")
        .tensor("FloatStorage", "0", 12, 0, &[4, 3], &[1, 4]);
    p.str("s")
        .tensor("FloatStorage", "0", 12, 5, &[2, 2], &[4, 1]);
    p.str("e")
        .tensor("FloatStorage", "0", 12, 2, &[3, 2], &[0, 1]);
    p.str("c")
        .tensor("FloatStorage", "0", 12, 4, &[2, 1, 3], &[3, 7, 1]);
    let pkl = p.op(b"u").done();
    let ck = read(&archive(&pkl, &[("0", data)], false, &[])).unwrap();
    assert_eq!(
        values(&ck, "t"),
        vec![0., 4., 8., 1., 5., 9., 2., 6., 10., 3., 7., 11.]
    );
    assert_eq!(values(&ck, "s"), vec![5., 6., 9., 10.]);
    assert_eq!(values(&ck, "e"), vec![2., 3., 2., 3., 2., 3.]);
    assert_eq!(values(&ck, "c"), vec![4., 5., 6., 7., 8., 9.]);
}

#[test]
fn every_storage_type_and_byte_order() {
    let mut p = P::new();
    p.op(b"}(");
    p.str("h").tensor("HalfStorage", "h", 2, 0, &[2], &[1]);
    p.str("b").tensor("BFloat16Storage", "b", 2, 0, &[2], &[1]);
    p.str("d").tensor("DoubleStorage", "d", 2, 0, &[2], &[1]);
    p.str("step").tensor("LongStorage", "l", 1, 0, &[], &[]);
    p.str("mask").tensor("BoolStorage", "m", 2, 0, &[2], &[1]);
    p.str("n_calls").int(7);
    let pkl = p.op(b"u").done();
    let h: Vec<u8> = [1.5f32, -2.0]
        .iter()
        .flat_map(|&x| half::f16::from_f32(x).to_le_bytes())
        .collect();
    let b: Vec<u8> = [0.25f32, 3.0]
        .iter()
        .flat_map(|&x| half::bf16::from_f32(x).to_le_bytes())
        .collect();
    let d: Vec<u8> = [0.1f64, 1e300]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let storages = [
        ("h", h),
        ("b", b),
        ("d", d),
        ("l", 42i64.to_le_bytes().to_vec()),
        ("m", vec![1, 0]),
    ];
    let ck = read(&archive(&pkl, &storages, false, &[])).unwrap();
    assert_eq!(values(&ck, "h"), vec![1.5, -2.0]);
    assert_eq!(values(&ck, "b"), vec![0.25, 3.0]);
    assert_eq!(values(&ck, "d"), vec![0.1f64 as f32, f32::INFINITY]);
    // int64 / bool are listed, not weights.
    let names: Vec<_> = ck
        .tensors()
        .iter()
        .map(|t| (t.name.as_str(), t.elem.name()))
        .collect();
    assert!(names.contains(&("step", "int64")) && names.contains(&("mask", "bool")));
    let store = ck.to_weight_store(&ConfigOverrides::default()).unwrap();
    assert!(store.get("step").is_none() && store.get("mask").is_none());
    assert_eq!(ck.skipped(), &[("n_calls".to_string(), "int".to_string())]);

    // Big-endian archives are swapped.
    let be: Vec<u8> = [1.0f32, -3.5]
        .iter()
        .flat_map(|x| x.to_be_bytes())
        .collect();
    let pkl = one_tensor(2, 0, &[2], &[1]);
    let ck = read(&archive(
        &pkl,
        &[("0", be)],
        false,
        &[("byteorder", b"big")],
    ))
    .unwrap();
    assert!(!ck.little_endian());
    assert_eq!(values(&ck, "w"), vec![1.0, -3.5]);
}

#[test]
fn aligned_stored_entries_are_viewed_in_place() {
    let path = tmp("aligned.pth");
    let pkl = one_tensor(4, 1, &[3], &[1]);
    std::fs::write(
        &path,
        archive(&pkl, &[("0", f32_bytes(&[9.0, 1.0, 2.0, 3.0]))], false, &[]),
    )
    .unwrap();
    let store = mvtap::checkpoint::load_any(&path).unwrap();
    let t = store.get("w").unwrap();
    assert!(t.is_mapped());
    assert_eq!(t.data(), &[1.0, 2.0, 3.0]);
}

#[cfg(feature = "cli")]
#[test]
fn cli_convert_and_inspect() {
    let bin = env!("CARGO_BIN_EXE_mvtap");
    let out = tmp("cli.safetensors");
    let st = std::process::Command::new(bin)
        .args([
            "convert",
            fixture("checkpoint.ckpt").to_str().unwrap(),
            out.to_str().unwrap(),
        ])
        .status()
        .unwrap();
    assert!(st.success());
    let written = std::fs::read(&out).unwrap();
    assert_same_tensors(
        &written,
        &std::fs::read(fixture("weights.safetensors")).unwrap(),
    );
    assert_eq!(stored_config(&written), case_config());
    let o = std::process::Command::new(bin)
        .args([
            "inspect",
            fixture("checkpoint.pth").to_str().unwrap(),
            "--model-resolution",
            "96x128",
        ])
        .output()
        .unwrap();
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.contains("layout: bare state dict"), "{text}");
    assert!(
        text.contains("fnet.conv1.weight") && text.contains("[16, 3, 7, 7]"),
        "{text}"
    );
    let cfg = text
        .lines()
        .find_map(|l| l.strip_prefix("config: "))
        .unwrap();
    assert_eq!(
        serde_json::from_str::<ModelConfig>(cfg).unwrap(),
        case_config()
    );
    // Errors are one line, non-zero exit.
    let o = std::process::Command::new(bin)
        .args([
            "convert",
            fixture("input.npz").to_str().unwrap(),
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("data.pkl"));
}
