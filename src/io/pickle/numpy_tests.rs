//! Unit tests of the pickled-NumPy reader.

use super::*;

fn text(out: &mut Vec<u8>, s: &str) {
    out.push(b'X');
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

fn refused(p: &[u8], name: &str) {
    let e = unpickle(p).unwrap_err();
    assert!(e.contains("refusing") && e.contains(name), "{e}");
}

#[test]
fn refuses_non_numpy_globals_however_named() {
    refused(
        b"\x80\x02cos\nsystem\nX\x01\x00\x00\x00a\x85R.",
        "os.system",
    );
    // Named but never called.
    refused(b"\x80\x02cos\nsystem\n0N.", "os.system");
    // INST names its class inline.
    refused(b"(X\x02\x00\x00\x00lsios\nsystem\n.", "os.system");
    // Globals the checkpoint reader understands are not NumPy data.
    refused(b"ccollections\nOrderedDict\n)R.", "OrderedDict");
    refused(b"cbuiltins\ndict\n)R.", "builtins.dict");
    refused(
        b"ctorch._utils\n_rebuild_tensor_v2\n.",
        "_rebuild_tensor_v2",
    );
    // Persistent ids are a torch mechanism.
    refused(b"X\x01\x00\x00\x00aQ.", "persistent id");
}

#[test]
fn self_reference_and_blowup_are_errors() {
    // A list that contains itself.
    let e = unpickle(b"]q\x00h\x00a.").unwrap_err();
    assert!(e.contains("nest"), "{e}");
    // 40 doublings through the memo: 2^40 values if unfolded.
    let mut p = b"N\x85q\x00".to_vec();
    for _ in 0..40 {
        p.extend_from_slice(b"h\x00h\x00\x86q\x000");
    }
    p.extend_from_slice(b"h\x00.");
    let e = unpickle(&p).unwrap_err();
    assert!(e.contains("too many times"), "{e}");
}

#[test]
fn protocol_2_big_endian_array_through_codecs_encode() {
    let mut p = b"\x80\x02cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\n".to_vec();
    p.extend_from_slice(b"K\x00\x85C\x01b\x87R(K\x01K\x02\x85cnumpy\ndtype\n");
    text(&mut p, "f4");
    p.extend_from_slice(b"\x89\x88\x87R(K\x03");
    text(&mut p, ">");
    p.extend_from_slice(b"NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tb\x89c_codecs\nencode\n");
    // 1.0 and -2.0 as big-endian f32, carried as Latin-1 text.
    let raw = [0x3f, 0x80, 0, 0, 0xc0, 0, 0, 0];
    let s: String = raw.iter().map(|&b| b as char).collect();
    text(&mut p, &s);
    text(&mut p, "latin1");
    p.extend_from_slice(b"\x86Rtb.");
    let Value::Array(a) = unpickle(&p).unwrap() else {
        panic!("not an array")
    };
    assert_eq!(a.shape, vec![2]);
    assert!(a.dtype.big_endian);
    assert_eq!(a.data, ArrayData::Raw(raw.to_vec()));
    assert_eq!(a.to_f64(), Some(vec![1.0, -2.0]));
}

#[test]
fn numpy_scalar() {
    let mut p = b"\x80\x02cnumpy.core.multiarray\nscalar\ncnumpy\ndtype\n".to_vec();
    text(&mut p, "i8");
    p.extend_from_slice(b"\x89\x88\x87R(K\x03");
    text(&mut p, "<");
    p.extend_from_slice(b"NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tbC\x08");
    p.extend_from_slice(&(-7i64).to_le_bytes());
    p.extend_from_slice(b"\x86R.");
    assert_eq!(unpickle(&p), Ok(Value::Int(-7)));
}

#[test]
fn odd_arrays_do_not_panic() {
    let arr = |code: &str, shape: Vec<usize>, bytes: usize| NdArray {
        shape,
        dtype: Dtype {
            code: code.into(),
            big_endian: false,
        },
        fortran: true,
        data: ArrayData::Raw(vec![0; bytes]),
    };
    assert_eq!(arr("f16", vec![2], 32).to_f64(), None);
    assert_eq!(arr("f0", vec![2], 0).to_f64(), None);
    assert_eq!(arr("f8", vec![usize::MAX, 3], 8).to_f64(), None);
    assert_eq!(arr("f8", vec![2, 0], 0).to_f64(), Some(Vec::new()));
    assert_eq!(arr("u1", vec![2, 2], 4).to_f64(), Some(vec![0.0; 4]));
}
