//! Shared support of the checkpoint tests: fixture paths, safetensors
//! comparisons, a protocol-2 pickle writer and `torch.save`-style archives
//! written by hand.
#![allow(dead_code)]

use std::io::Write;
use std::path::{Path, PathBuf};

use mvtap::checkpoint::{CheckpointError, ConfigOverrides, Limits, TorchCheckpoint};
use mvtap::config::ModelConfig;
use safetensors::SafeTensors;

pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/mvtap_tiny")
        .join(name)
}

pub fn case_config() -> ModelConfig {
    let text = std::fs::read_to_string(fixture("case.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    serde_json::from_value(v["config"].clone()).unwrap()
}

pub fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mvtap-ckpt-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Every tensor of two safetensors buffers: same names, dtypes, shapes, bytes.
pub fn assert_same_tensors(a: &[u8], b: &[u8]) {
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

pub fn stored_config(st_bytes: &[u8]) -> ModelConfig {
    let (_, meta) = SafeTensors::read_metadata(st_bytes).unwrap();
    let text = meta.metadata().as_ref().unwrap()["config"].clone();
    serde_json::from_str(&text).unwrap()
}

/// A protocol-2 pickle writer for the tests.
pub struct P(pub Vec<u8>);

impl P {
    pub fn new() -> Self {
        P(vec![0x80, 2])
    }
    pub fn op(&mut self, b: &[u8]) -> &mut Self {
        self.0.extend_from_slice(b);
        self
    }
    pub fn str(&mut self, s: &str) -> &mut Self {
        self.0.push(b'X');
        self.0.extend_from_slice(&(s.len() as u32).to_le_bytes());
        self.op(s.as_bytes())
    }
    pub fn int(&mut self, i: u64) -> &mut Self {
        self.0.extend_from_slice(&[0x8a, 8]);
        self.op(&i.to_le_bytes())
    }
    pub fn global(&mut self, m: &str, n: &str) -> &mut Self {
        self.op(format!("c{m}\n{n}\n").as_bytes())
    }
    pub fn ints(&mut self, v: &[u64]) -> &mut Self {
        self.op(b"(");
        for &x in v {
            self.int(x);
        }
        self.op(b"t")
    }
    /// `_rebuild_tensor_v2(storage, offset, shape, stride, False, OrderedDict())`.
    pub fn tensor(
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
    pub fn done(&mut self) -> Vec<u8> {
        self.op(b".");
        std::mem::take(&mut self.0)
    }
}

/// A `torch.save`-style archive: `archive/data.pkl`, `archive/data/<key>`.
pub fn archive(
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

pub fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

pub fn read(bytes: &[u8]) -> Result<TorchCheckpoint, CheckpointError> {
    TorchCheckpoint::from_bytes(bytes, &Limits::default())
}

pub fn values(ckpt: &TorchCheckpoint, name: &str) -> Vec<f32> {
    let store = ckpt.to_weight_store(&ConfigOverrides::default()).unwrap();
    store.get(name).unwrap().data().to_vec()
}

/// A one-tensor state dict `{"w": f32 tensor}` over storage "0".
pub fn one_tensor(numel: u64, offset: u64, shape: &[u64], stride: &[u64]) -> Vec<u8> {
    let mut p = P::new();
    p.op(b"}(")
        .str("w")
        .tensor("FloatStorage", "0", numel, offset, shape, stride);
    p.op(b"u").done()
}
