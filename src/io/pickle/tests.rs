//! Unit tests of the pickle machine.

use super::*;

fn run(b: &[u8]) -> Result<Unpickled, PickleError> {
    unpickle(b, &Limits::default())
}

#[test]
fn dict_filled_after_memo_is_shared() {
    // {}, PUT 0, MARK 'a' 1 SETITEMS, POP, GET 0, STOP
    let p = b"\x80\x02}q\x00(X\x01\x00\x00\x00aK\x01u0h\x00.";
    let u = run(p).unwrap();
    assert_eq!(u.dict_get(u.root(), "a"), Some(Value::Int(1)));
}

#[test]
fn reduce_of_unknown_global_is_opaque() {
    let p = b"\x80\x02cos\nsystem\nX\x02\x00\x00\x00lsq\x00\x85R.";
    let u = run(p).unwrap();
    match u.object(u.root()) {
        Some(Object::Opaque(o)) => assert_eq!(o.class, "os.system"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn big_and_negative_ints() {
    let u = run(b"\x8a\x02\xff\xff.").unwrap();
    assert_eq!(u.root(), Value::Int(-1));
    let u = run(b"J\xfe\xff\xff\xff.").unwrap();
    assert_eq!(u.root(), Value::Int(-2));
    let u = run(b"\x8a\x09\x00\x00\x00\x00\x00\x00\x00\x00\x01.").unwrap();
    assert!(matches!(u.object(u.root()), Some(Object::BigInt(_))));
}

#[test]
fn errors_are_typed() {
    assert_eq!(
        run(b"\x80\x02").unwrap_err().kind,
        PickleErrorKind::UnexpectedEof
    );
    assert_eq!(
        run(b"\xff").unwrap_err().kind,
        PickleErrorKind::UnknownOpcode(0xff)
    );
    assert_eq!(
        run(b"h\x05.").unwrap_err().kind,
        PickleErrorKind::MemoMissing(5)
    );
    assert_eq!(run(b"t.").unwrap_err().kind, PickleErrorKind::NoMark);
    assert_eq!(
        run(b"(0.").unwrap_err().kind,
        PickleErrorKind::StackUnderflow
    );
    assert_eq!(
        run(b"X\xff\xff\xff\xffab").unwrap_err().kind,
        PickleErrorKind::UnexpectedEof
    );
}
