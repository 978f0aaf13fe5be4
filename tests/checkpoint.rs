//! PyTorch checkpoints: the fixture checkpoints convert bit for bit, every
//! layout and storage type is read, and hostile files (written here) fail
//! with typed errors, quickly, without panicking.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mvtap::checkpoint::{
    write_safetensors, CheckpointError, ConfigOverrides, Layout, Limits, OutDType, TorchCheckpoint,
};
use mvtap::config::{Family, ModelConfig};
use mvtap::io::pickle::{self, PickleErrorKind};
use safetensors::SafeTensors;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/mvtap_tiny")
        .join(name)
}

fn case_config() -> ModelConfig {
    let text = std::fs::read_to_string(fixture("case.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    serde_json::from_value(v["config"].clone()).unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mvtap-ckpt-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Every tensor of two safetensors buffers: same names, dtypes, shapes, bytes.
fn assert_same_tensors(a: &[u8], b: &[u8]) {
    let a = SafeTensors::deserialize(a).unwrap();
    let b = SafeTensors::deserialize(b).unwrap();
    let mut na = a.names();
    let mut nb = b.names();
    na.sort();
    nb.sort();
    assert_eq!(na, nb);
    for n in na {
        let (x, y) = (a.tensor(n).unwrap(), b.tensor(n).unwrap());
        assert_eq!(x.dtype(), y.dtype(), "{n}");
        assert_eq!(x.shape(), y.shape(), "{n}");
        assert!(x.data() == y.data(), "{n}: bytes differ");
    }
}

fn stored_config(st_bytes: &[u8]) -> ModelConfig {
    let (_, meta) = SafeTensors::read_metadata(st_bytes).unwrap();
    let text = meta.metadata().as_ref().unwrap()["config"].clone();
    serde_json::from_str(&text).unwrap()
}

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

/// A protocol-2 pickle writer for the tests.
struct P(Vec<u8>);

impl P {
    fn new() -> Self {
        P(vec![0x80, 2])
    }
    fn op(&mut self, b: &[u8]) -> &mut Self {
        self.0.extend_from_slice(b);
        self
    }
    fn str(&mut self, s: &str) -> &mut Self {
        self.0.push(b'X');
        self.0.extend_from_slice(&(s.len() as u32).to_le_bytes());
        self.op(s.as_bytes())
    }
    fn int(&mut self, i: u64) -> &mut Self {
        self.0.extend_from_slice(&[0x8a, 8]);
        self.op(&i.to_le_bytes())
    }
    fn global(&mut self, m: &str, n: &str) -> &mut Self {
        self.op(format!("c{m}\n{n}\n").as_bytes())
    }
    fn ints(&mut self, v: &[u64]) -> &mut Self {
        self.op(b"(");
        for &x in v {
            self.int(x);
        }
        self.op(b"t")
    }
    /// `_rebuild_tensor_v2(storage, offset, shape, stride, False, OrderedDict())`.
    fn tensor(
        &mut self,
        class: &str,
        key: &str,
        numel: u64,
        offset: u64,
        shape: &[u64],
        stride: &[u64],
    ) -> &mut Self {
        self.global("torch._utils", "_rebuild_tensor_v2")
            .op(b"((")
            .str("storage");
        self.global("torch", class)
            .str(key)
            .str("cpu")
            .int(numel)
            .op(b"tQ");
        self.int(offset).ints(shape).ints(stride).op(b"\x89");
        self.global("collections", "OrderedDict").op(b")RtR")
    }
    fn done(&mut self) -> Vec<u8> {
        self.op(b".");
        std::mem::take(&mut self.0)
    }
}

/// A `torch.save`-style archive: `archive/data.pkl`, `archive/data/<key>`.
fn archive(
    pkl: &[u8],
    storages: &[(&str, Vec<u8>)],
    deflate: bool,
    extra: &[(&str, &[u8])],
) -> Vec<u8> {
    use zip::write::SimpleFileOptions;
    let method = if deflate {
        zip::CompressionMethod::Deflated
    } else {
        zip::CompressionMethod::Stored
    };
    let opts = SimpleFileOptions::default()
        .compression_method(method)
        .with_alignment(64);
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    w.start_file("archive/data.pkl", opts).unwrap();
    w.write_all(pkl).unwrap();
    for (name, data) in extra {
        w.start_file(format!("archive/{name}"), opts).unwrap();
        w.write_all(data).unwrap();
    }
    for (key, data) in storages {
        w.start_file(format!("archive/data/{key}"), opts).unwrap();
        w.write_all(data).unwrap();
    }
    w.finish().unwrap().into_inner()
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn read(bytes: &[u8]) -> Result<TorchCheckpoint, CheckpointError> {
    TorchCheckpoint::from_bytes(bytes, &Limits::default())
}

fn values(ckpt: &TorchCheckpoint, name: &str) -> Vec<f32> {
    let store = ckpt.to_weight_store(&ConfigOverrides::default()).unwrap();
    store.get(name).unwrap().data().to_vec()
}

/// A one-tensor state dict `{"w": f32 tensor}` over storage "0".
fn one_tensor(numel: u64, offset: u64, shape: &[u64], stride: &[u64]) -> Vec<u8> {
    let mut p = P::new();
    p.op(b"}(")
        .str("w")
        .tensor("FloatStorage", "0", numel, offset, shape, stride);
    p.op(b"u").done()
}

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

// ---------------------------------------------------------- hostile files

/// Runs `f` and checks it finished quickly (bounded time on hostile input).
fn quick<T>(f: impl FnOnce() -> T) -> T {
    let t0 = Instant::now();
    let r = f();
    assert!(
        t0.elapsed() < Duration::from_secs(10),
        "took {:?}",
        t0.elapsed()
    );
    r
}

fn pickle_kind(e: CheckpointError) -> PickleErrorKind {
    match e {
        CheckpointError::Pickle(p) => p.kind,
        other => panic!("expected a pickle error, got {other:?}"),
    }
}

#[test]
fn truncated_and_non_archives() {
    let full = std::fs::read(fixture("checkpoint.pth")).unwrap();
    for cut in [0, 3, 100, full.len() / 2, full.len() - 30, full.len() - 1] {
        let e = quick(|| read(&full[..cut])).unwrap_err();
        assert!(
            matches!(e, CheckpointError::Zip(_) | CheckpointError::NotAnArchive),
            "cut at {cut}: {e:?}"
        );
    }
    assert!(matches!(
        read(b"\x80\x02}q\x00."),
        Err(CheckpointError::LegacyFormat)
    ));
    assert!(matches!(
        read(b"hello world"),
        Err(CheckpointError::NotAnArchive)
    ));
    // A zip without data.pkl.
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    w.start_file("archive/version", zip::write::SimpleFileOptions::default())
        .unwrap();
    w.write_all(b"3\n").unwrap();
    let z = w.finish().unwrap().into_inner();
    assert!(matches!(read(&z), Err(CheckpointError::MissingEntry(_))));
}

#[test]
fn bad_crc_is_detected() {
    let mut bytes = std::fs::read(fixture("checkpoint.pth")).unwrap();
    // Flip a byte inside the data of `checkpoint/data/0`.
    let mut z = zip::ZipArchive::new(std::io::Cursor::new(&bytes[..])).unwrap();
    let start = z.by_name("checkpoint/data/0").unwrap().data_start() as usize;
    drop(z);
    bytes[start + 10] ^= 0x40;
    match read(&bytes) {
        Err(CheckpointError::Crc { entry }) => assert_eq!(entry, "checkpoint/data/0"),
        other => panic!("{other:?}"),
    }
    // The same through a memory map.
    let path = tmp("badcrc.pth");
    std::fs::write(&path, &bytes).unwrap();
    let e = mvtap::checkpoint::load_any(&path).err().expect("an error");
    assert!(
        matches!(e, mvtap::Error::Checkpoint(CheckpointError::Crc { .. })),
        "{e:?}"
    );
}

#[test]
fn unknown_opcodes_and_malformed_pickles() {
    type Check = fn(&PickleErrorKind) -> bool;
    let cases: Vec<(Vec<u8>, Check)> = vec![
        (b"\x80\x02}\xfe.".to_vec(), |k| {
            *k == PickleErrorKind::UnknownOpcode(0xfe)
        }),
        (b"\x80\x09}.".to_vec(), |k| {
            *k == PickleErrorKind::UnsupportedProtocol(9)
        }),
        (b"\x80\x02\x82\x01.".to_vec(), |k| {
            matches!(k, PickleErrorKind::UnsupportedOpcode(_))
        }),
        (b"\x80\x02}".to_vec(), |k| {
            *k == PickleErrorKind::UnexpectedEof
        }),
        (b"\x80\x02X\xff\xff\xff\xffabc.".to_vec(), |k| {
            *k == PickleErrorKind::UnexpectedEof
        }),
        (
            b"\x80\x02\x8d\xff\xff\xff\xff\xff\xff\xff\x7f.".to_vec(),
            |k| *k == PickleErrorKind::UnexpectedEof,
        ),
        (b"\x80\x02h\x07.".to_vec(), |k| {
            *k == PickleErrorKind::MemoMissing(7)
        }),
        (b"\x80\x02u.".to_vec(), |k| *k == PickleErrorKind::NoMark),
        (b"\x80\x02R.".to_vec(), |k| {
            *k == PickleErrorKind::StackUnderflow
        }),
        (b"\x80\x02K\x01)R.".to_vec(), |k| {
            matches!(k, PickleErrorKind::Invalid(_))
        }),
        (b"\x80\x02}K\x01a.".to_vec(), |k| {
            matches!(k, PickleErrorKind::Invalid(_))
        }),
        (b"\x80\x02X\x02\x00\x00\x00\xff\xfe.".to_vec(), |k| {
            matches!(k, PickleErrorKind::Invalid(_))
        }),
    ];
    for (pkl, ok) in cases {
        let e = pickle_kind(read(&archive(&pkl, &[], false, &[])).unwrap_err());
        assert!(ok(&e), "{pkl:?}: {e:?}");
    }
    // A tensor whose storage argument is not a storage.
    let mut p = P::new();
    p.op(b"}(")
        .str("w")
        .global("torch._utils", "_rebuild_tensor_v2");
    p.op(b"(").int(0).int(0).ints(&[1]).ints(&[1]).op(b"tRu");
    let e = pickle_kind(read(&archive(&p.done(), &[], false, &[])).unwrap_err());
    assert!(matches!(e, PickleErrorKind::Invalid(_)), "{e:?}");
}

#[test]
fn reduce_of_arbitrary_globals_is_never_run() {
    // {"w": tensor, "evil": os.system("touch PWNED"), "x": builtins.eval(...)}
    // with BUILD / SETITEMS on the opaque results and NEWOBJ of a class.
    let marker = tmp("PWNED");
    let _ = std::fs::remove_file(&marker);
    let cmd = format!("touch {}", marker.display());
    let mut p = P::new();
    p.op(b"}(")
        .str("w")
        .tensor("FloatStorage", "0", 1, 0, &[1], &[1]);
    p.str("evil")
        .global("os", "system")
        .str(&cmd)
        .op(b"\x85R")
        .op(b"}b");
    p.str("x")
        .global("builtins", "eval")
        .str("__import__('os').system('x')")
        .op(b"\x85R");
    p.str("y")
        .global("subprocess", "Popen")
        .op(b")\x81")
        .op(b"}(X\x01\x00\x00\x00aK\x01ub");
    p.str("z")
        .op(b"\x8c\x02os\x8c\x06system\x93")
        .str("id")
        .op(b"\x85R");
    let pkl = p.op(b"u").done();
    let ck = read(&archive(&pkl, &[("0", f32_bytes(&[1.0]))], false, &[])).unwrap();
    assert_eq!(ck.tensors().len(), 1);
    let skipped: Vec<_> = ck
        .skipped()
        .iter()
        .map(|(n, k)| format!("{n}={k}"))
        .collect();
    assert_eq!(
        skipped,
        [
            "evil=opaque os.system",
            "x=opaque builtins.eval",
            "y=opaque subprocess.Popen",
            "z=opaque os.system"
        ]
    );
    assert!(!marker.exists());
    // A root that is an opaque call is no state dict.
    let pkl = P::new()
        .global("os", "system")
        .str(&cmd)
        .op(b"\x85R")
        .done();
    let e = read(&archive(&pkl, &[], false, &[])).unwrap_err();
    assert!(matches!(e, CheckpointError::Layout(_)), "{e:?}");
    assert!(!marker.exists());
}

#[test]
fn recursion_and_memo_bombs_are_bounded() {
    // 10^6 nested MARKs: over the nesting limit.
    let mut pkl = vec![0x80, 2];
    pkl.extend(std::iter::repeat_n(b'(', 1_000_000));
    let e = quick(|| read(&archive(&pkl, &[], false, &[]))).unwrap_err();
    assert_eq!(
        pickle_kind(e),
        PickleErrorKind::LimitExceeded("nesting depth (marks)")
    );

    // A 10^6-deep tuple (no marks) inside the hyper-parameters and as a
    // state-dict value: parsed without recursion, skipped, dropped.
    let mut p = P::new();
    p.op(b"}(").str("hyper_parameters").op(b")");
    p.op(&vec![0x85u8; 1_000_000]);
    p.str("state_dict")
        .op(b"}(")
        .str("w")
        .tensor("FloatStorage", "0", 1, 0, &[1], &[1]);
    p.str("deep").op(b")").op(&vec![0x85u8; 100_000]).op(b"uu");
    let pkl = p.done();
    let ck = quick(|| read(&archive(&pkl, &[("0", f32_bytes(&[1.0]))], false, &[]))).unwrap();
    assert_eq!(ck.skipped(), &[("deep".to_string(), "tuple".to_string())]);

    // Billion laughs: l_{k+1} = [l_k] * 16 through the memo, 40 levels
    // (16^40 leaves if expanded). Reading it and its JSON view stays cheap.
    let mut p = P::new();
    p.op(b"}(")
        .str("hyper_parameters")
        .op(b"]q\x00")
        .str("lol")
        .op(b"a0");
    for k in 0..40u8 {
        p.op(b"](");
        for _ in 0..16 {
            p.op(&[b'h', k]);
        }
        p.op(b"e").op(&[b'q', k + 1]);
        if k < 39 {
            p.op(b"0");
        }
    }
    p.str("state_dict")
        .op(b"}(")
        .str("w")
        .tensor("FloatStorage", "0", 1, 0, &[1], &[1])
        .op(b"uu");
    let ck = quick(|| read(&archive(&p.done(), &[("0", f32_bytes(&[1.0]))], false, &[]))).unwrap();
    assert!(ck.hyper_parameters().is_some());

    // Memo and stack limits.
    let mut pkl = vec![0x80, 2, b'N'];
    for i in 0..1000u32 {
        pkl.push(b'r');
        pkl.extend_from_slice(&i.to_le_bytes());
    }
    pkl.push(b'.');
    let limits = pickle::Limits {
        max_memo: 100,
        ..Default::default()
    };
    let e = pickle::unpickle(&pkl, &limits).unwrap_err();
    assert_eq!(e.kind, PickleErrorKind::LimitExceeded("memo entries"));
    let mut pkl = vec![0x80, 2];
    pkl.extend(std::iter::repeat_n(b'N', 2_000_000));
    let e = quick(|| pickle::unpickle(&pkl, &pickle::Limits::default())).unwrap_err();
    assert_eq!(e.kind, PickleErrorKind::LimitExceeded("stack depth"));
    // DUP of a large list then APPEND many times stays within the item budget.
    let limits = pickle::Limits {
        max_items: 1000,
        ..Default::default()
    };
    let mut pkl = vec![0x80, 2, b']'];
    for _ in 0..2000 {
        pkl.extend_from_slice(b"Na");
    }
    pkl.push(b'.');
    let e = pickle::unpickle(&pkl, &limits).unwrap_err();
    assert_eq!(e.kind, PickleErrorKind::LimitExceeded("container items"));
}

#[test]
fn shapes_and_offsets_beyond_storage() {
    let data = || vec![("0", f32_bytes(&[0.0; 6]))];
    let oob = |pkl: Vec<u8>| match read(&archive(&pkl, &data(), false, &[])) {
        Err(CheckpointError::OutOfStorage { name, .. }) => assert_eq!(name, "w"),
        other => panic!("{other:?}"),
    };
    oob(one_tensor(6, 0, &[7], &[1]));
    oob(one_tensor(6, 4, &[3], &[1]));
    oob(one_tensor(6, 7, &[0], &[1]));
    oob(one_tensor(6, 0, &[2, 3], &[4, 1]));
    oob(one_tensor(6, 0, &[2], &[u64::MAX / 2]));
    oob(one_tensor(6, i64::MAX as u64, &[1], &[1]));
    // Negative values (8-byte LONG1 read as signed) are rejected by the unpickler.
    let e = read(&archive(
        &one_tensor(6, u64::MAX, &[1], &[1]),
        &data(),
        false,
        &[],
    ))
    .unwrap_err();
    assert!(matches!(pickle_kind(e), PickleErrorKind::Invalid(_)));
    oob(one_tensor(6, 0, &[1 << 32, 1 << 32, 1 << 32], &[1, 1, 1]));
    // Declared storage sizes must match the entry (huge ones included).
    for numel in [5, 7, 1 << 62, i64::MAX as u64] {
        let e = read(&archive(
            &one_tensor(numel, 0, &[1], &[1]),
            &data(),
            false,
            &[],
        ))
        .unwrap_err();
        assert!(
            matches!(e, CheckpointError::StorageSize { .. }),
            "{numel}: {e:?}"
        );
    }
    // A missing storage entry, a path-like key.
    let mut p = P::new();
    p.op(b"}(")
        .str("w")
        .tensor("FloatStorage", "9", 1, 0, &[1], &[1])
        .op(b"u");
    let e = read(&archive(&p.done(), &data(), false, &[])).unwrap_err();
    assert!(matches!(e, CheckpointError::MissingEntry(_)), "{e:?}");
    let mut p = P::new();
    p.op(b"}(")
        .str("w")
        .tensor("FloatStorage", "../x", 1, 0, &[1], &[1])
        .op(b"u");
    let e = read(&archive(&p.done(), &data(), false, &[])).unwrap_err();
    assert!(matches!(e, CheckpointError::Invalid(_)), "{e:?}");
    // Too many dimensions.
    let e = read(&archive(
        &one_tensor(6, 0, &[1; 65], &[1; 65]),
        &data(),
        false,
        &[],
    ))
    .unwrap_err();
    assert_eq!(
        pickle_kind(e),
        PickleErrorKind::LimitExceeded("tensor dimensions")
    );
}

#[test]
fn huge_declared_sizes_are_refused_before_allocating() {
    // A stride-0 expansion to 2^40 elements of a 1-element storage.
    let pkl = one_tensor(1, 0, &[1 << 40], &[0]);
    let e = quick(|| read(&archive(&pkl, &[("0", f32_bytes(&[1.0]))], false, &[]))).unwrap_err();
    assert!(matches!(e, CheckpointError::TooLarge { .. }), "{e:?}");
    // Entries over the entry limit (stored and deflated).
    let limits = Limits {
        max_entry_bytes: 1024,
        ..Default::default()
    };
    for deflate in [false, true] {
        let pkl = one_tensor(1024, 0, &[1024], &[1]);
        let z = archive(&pkl, &[("0", vec![0u8; 4096])], deflate, &[]);
        let e = TorchCheckpoint::from_bytes(&z, &limits).unwrap_err();
        assert!(matches!(e, CheckpointError::TooLarge { .. }), "{e:?}");
    }
    // A deflated entry whose declared size understates what it inflates to
    // (a zip bomb): patch the central directory's uncompressed size.
    let pkl = one_tensor(1 << 20, 0, &[1 << 20], &[1]);
    let mut z = archive(&pkl, &[("0", vec![0u8; 4 << 20])], true, &[]);
    let name = b"archive/data/0";
    let cd = z
        .windows(4)
        .enumerate()
        .filter(|(_, w)| *w == b"PK\x01\x02")
        .map(|(i, _)| i)
        .find(|&i| z[i + 46..].starts_with(name))
        .unwrap();
    z[cd + 24..cd + 28].copy_from_slice(&1000u32.to_le_bytes());
    let e = quick(|| read(&z)).unwrap_err();
    assert!(
        matches!(e, CheckpointError::Zip(_) | CheckpointError::Crc { .. }),
        "{e:?}"
    );
    // Pickles over the size limit.
    let limits = Limits {
        pickle: pickle::Limits {
            max_input: 10,
            ..Default::default()
        },
        ..Default::default()
    };
    let e = TorchCheckpoint::from_bytes(
        &archive(&one_tensor(1, 0, &[1], &[1]), &[], false, &[]),
        &limits,
    )
    .unwrap_err();
    assert!(matches!(e, CheckpointError::TooLarge { .. }), "{e:?}");
}

#[test]
fn many_names_for_one_storage_are_bounded() {
    // One 64 KiB tensor memoised and filed under 2000 names (128 MB of views
    // from a ~100 KB archive).
    let mut p = P::new();
    p.op(b"}(")
        .str("t0")
        .tensor("FloatStorage", "0", 16384, 0, &[16384], &[1])
        .op(b"q\x01");
    for i in 1..2000 {
        p.str(&format!("t{i}")).op(b"h\x01");
    }
    let pkl = p.op(b"u").done();
    let z = archive(&pkl, &[("0", vec![0u8; 65536])], false, &[]);
    let limits = Limits {
        max_gather_bytes: 1 << 20,
        ..Default::default()
    };
    let e = quick(|| TorchCheckpoint::from_bytes(&z, &limits)).unwrap_err();
    assert!(matches!(e, CheckpointError::TooLarge { .. }), "{e:?}");
    // The same few times over is fine, and the copies share one buffer.
    let mut p = P::new();
    p.op(b"}(")
        .str("a")
        .tensor("FloatStorage", "0", 16384, 0, &[16384], &[1])
        .op(b"q\x01");
    p.str("b").op(b"h\x01").str("a").op(b"h\x01");
    let z = archive(&p.op(b"u").done(), &[("0", vec![0u8; 65536])], false, &[]);
    let ck = TorchCheckpoint::from_bytes(&z, &limits).unwrap();
    let names: Vec<_> = ck.tensors().iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["a", "b"]);
}

#[test]
fn hostile_safetensors_headers() {
    let good = {
        let data = f32_bytes(&[1.0, 2.0]);
        let v =
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![2], &data).unwrap();
        safetensors::serialize([("a", v)], None).unwrap()
    };
    assert!(mvtap::weights::load_safetensors_bytes(&good).is_ok());
    let with_header = |h: &str, data_len: usize| {
        let mut b = (h.len() as u64).to_le_bytes().to_vec();
        b.extend_from_slice(h.as_bytes());
        b.extend(std::iter::repeat_n(0u8, data_len));
        b
    };
    let cases: Vec<Vec<u8>> = vec![
        vec![],
        vec![1, 2, 3],
        u64::MAX.to_le_bytes().to_vec(),
        200_000_000u64.to_le_bytes().to_vec(),
        with_header("{", 0),
        with_header("[1,2]", 0),
        with_header(
            r#"{"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}}"#,
            4,
        ),
        with_header(
            r#"{"a":{"dtype":"F32","shape":[2],"data_offsets":[0,800000000000]}}"#,
            8,
        ),
        with_header(
            r#"{"a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}}"#,
            8,
        ),
        with_header(
            r#"{"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}}"#,
            12,
        ),
        with_header(
            r#"{"a":{"dtype":"F32","shape":[4611686018427387904,4],"data_offsets":[0,8]}}"#,
            8,
        ),
        with_header(
            r#"{"a":{"dtype":"I64","shape":[1],"data_offsets":[0,8]}}"#,
            8,
        ),
        with_header(
            r#"{"__metadata__":{"config":"{not json"},"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}}"#,
            8,
        ),
    ];
    for (i, b) in cases.iter().enumerate() {
        let r = quick(|| mvtap::weights::load_safetensors_bytes(b));
        assert!(
            matches!(
                r,
                Err(mvtap::Error::WeightFormat(_) | mvtap::Error::TensorDtype { .. })
            ),
            "case {i}: {:?}",
            r.map(|s| s.len())
        );
    }
}

#[test]
fn errors_convert_into_the_library_error() {
    let path = tmp("garbage.pth");
    std::fs::write(&path, b"PK\x03\x04 not really a zip").unwrap();
    let e = mvtap::checkpoint::load_any(&path).err().expect("an error");
    assert!(
        matches!(e, mvtap::Error::Checkpoint(CheckpointError::Zip(_))),
        "{e:?}"
    );
    assert!(e.to_string().starts_with("checkpoint: zip:"), "{e}");
}

#[test]
fn fuzz_seed_corpora_are_valid_inputs() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    let files = |sub: &str| {
        let mut v: Vec<PathBuf> = std::fs::read_dir(dir.join(sub))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        v.sort();
        assert!(!v.is_empty(), "{sub}: no seeds");
        v
    };
    for p in files("pickle") {
        pickle::unpickle(&std::fs::read(&p).unwrap(), &pickle::Limits::default()).unwrap();
    }
    for p in files("torch_zip") {
        let ck =
            read(&std::fs::read(&p).unwrap()).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(!ck.tensors().is_empty());
    }
    let bare = read(&std::fs::read(dir.join("torch_zip/bare.pth")).unwrap()).unwrap();
    assert_eq!(values(&bare, "a.t"), vec![0., 3., 1., 4., 2., 5.]);
    assert_eq!(values(&bare, "h"), vec![-2.0, 0.5, 3.0]);
    let lightning = read(&std::fs::read(dir.join("torch_zip/lightning.pth")).unwrap()).unwrap();
    assert_eq!(lightning.layout(), Layout::LightningStateDict);
    assert_eq!(lightning.tensors()[1].elem.name(), "int64");
    for p in files("safetensors") {
        mvtap::weights::load_safetensors_bytes(&std::fs::read(&p).unwrap()).unwrap();
    }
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
