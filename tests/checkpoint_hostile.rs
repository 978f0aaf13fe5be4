//! Hostile PyTorch checkpoints and safetensors files (written here) fail
//! with typed errors, quickly, without panicking.

mod checkpoint_common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use checkpoint_common::*;
use mvtap::checkpoint::{CheckpointError, Layout, Limits, TorchCheckpoint};
use mvtap::io::pickle::{self, PickleErrorKind};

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
