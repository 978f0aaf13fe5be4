//! The drift check: `include/mvtap.h` against the Rust side.
//!
//! The C type of every exported function, struct field and callback is
//! derived from the Rust types themselves (the [`CType`] trait spells a
//! Rust FFI type in C), along with `size_of` / `align_of` / `offset_of`
//! and the enum values. They become `_Static_assert`s in a generated C11
//! file that includes the header; the C compiler then fails on any
//! disagreement (`_Generic` compares types exactly, up to C's type
//! compatibility). The lists the test walks are checked for completeness
//! in both directions: against the header's declarations (scanned from its
//! text) and against the Rust side (exhaustive destructuring and matches,
//! and the `extern "C" fn`s of `lib.rs`).

use std::collections::BTreeSet;
use std::ffi::c_void;
use std::fmt::Write as _;
use std::mem::{align_of, offset_of, size_of};
use std::path::{Path, PathBuf};
use std::process::Command;

use super::*;

/// A Rust FFI type as C spells it.
trait CType {
    fn c() -> String;
}

macro_rules! named {
    ($($t:ty => $s:literal),* $(,)?) => {
        $(impl CType for $t {
            fn c() -> String {
                $s.into()
            }
        })*
    };
}

// `c_char` is `i8` on the platforms CI runs on; `i8` appears nowhere else.
named!(
    () => "void",
    c_void => "void",
    i8 => "char",
    u8 => "uint8_t",
    u32 => "uint32_t",
    i32 => "int32_t",
    usize => "size_t",
    f32 => "float",
    MvtapStatus => "MvtapStatus",
    MvtapTracker => "MvtapTracker",
    MvtapScene => "MvtapScene",
    MvtapOptions => "MvtapOptions",
    MvtapOnline => "MvtapOnline",
    MvtapOnlineSetup => "MvtapOnlineSetup",
    MvtapOnlineFrame => "MvtapOnlineFrame",
);

impl<T: CType> CType for *const T {
    fn c() -> String {
        format!("{} const *", T::c())
    }
}

impl<T: CType> CType for *mut T {
    fn c() -> String {
        format!("{} *", T::c())
    }
}

/// A nullable function pointer is the function pointer in C.
impl<F: CType> CType for Option<F> {
    fn c() -> String {
        F::c()
    }
}

fn signature(ret: String, args: &[String]) -> String {
    let args = if args.is_empty() {
        "void".to_string()
    } else {
        args.join(", ")
    };
    format!("{ret} (*)({args})")
}

macro_rules! fn_pointers {
    ($($a:ident),*) => {
        impl<R: CType, $($a: CType),*> CType for unsafe extern "C" fn($($a),*) -> R {
            fn c() -> String {
                signature(R::c(), &[$($a::c()),*])
            }
        }
        impl<R: CType, $($a: CType),*> CType for extern "C" fn($($a),*) -> R {
            fn c() -> String {
                signature(R::c(), &[$($a::c()),*])
            }
        }
    };
}
fn_pointers!();
fn_pointers!(A);
fn_pointers!(A, B);
fn_pointers!(A, B, C);
fn_pointers!(A, B, C, D);
fn_pointers!(A, B, C, D, E);
fn_pointers!(A, B, C, D, E, F);

fn c_of<F: CType>(_: F) -> String {
    F::c()
}

fn field_type<S, T: CType>(_: fn(&S) -> &T) -> String {
    T::c()
}

/// The exported functions with their C types, derived from the Rust items.
fn functions() -> Vec<(&'static str, String)> {
    vec![
        (
            "mvtap_options_default",
            c_of(mvtap_options_default as unsafe extern "C" fn(_)),
        ),
        (
            "mvtap_tracker_open",
            c_of(mvtap_tracker_open as unsafe extern "C" fn(_, _) -> _),
        ),
        (
            "mvtap_tracker_from_bytes",
            c_of(mvtap_tracker_from_bytes as unsafe extern "C" fn(_, _, _) -> _),
        ),
        (
            "mvtap_tracker_klt",
            c_of(mvtap_tracker_klt as unsafe extern "C" fn(_) -> _),
        ),
        (
            "mvtap_tracker_free",
            c_of(mvtap_tracker_free as unsafe extern "C" fn(_)),
        ),
        (
            "mvtap_track",
            c_of(mvtap_track as unsafe extern "C" fn(_, _, _, _, _, _) -> _),
        ),
        (
            "mvtap_last_error",
            c_of(mvtap_last_error as extern "C" fn() -> _),
        ),
        ("mvtap_version", c_of(mvtap_version as extern "C" fn() -> _)),
        (
            "mvtap_online_open",
            c_of(mvtap_online_open as unsafe extern "C" fn(_, _, _, _) -> _),
        ),
        (
            "mvtap_online_push",
            c_of(mvtap_online_push as unsafe extern "C" fn(_, _, _, _, _, _) -> _),
        ),
        (
            "mvtap_online_add_queries",
            c_of(mvtap_online_add_queries as unsafe extern "C" fn(_, _, _) -> _),
        ),
        (
            "mvtap_online_finish",
            c_of(mvtap_online_finish as unsafe extern "C" fn(_, _) -> _),
        ),
        (
            "mvtap_online_frame",
            c_of(mvtap_online_frame as unsafe extern "C" fn(_, _, _) -> _),
        ),
        (
            "mvtap_online_free",
            c_of(mvtap_online_free as unsafe extern "C" fn(_)),
        ),
    ]
}

/// The C name of each status (exhaustive: a new variant must be named).
fn status_name(s: MvtapStatus) -> &'static str {
    match s {
        MvtapStatus::Ok => "MVTAP_OK",
        MvtapStatus::ErrArgument => "MVTAP_ERR_ARGUMENT",
        MvtapStatus::ErrIo => "MVTAP_ERR_IO",
        MvtapStatus::ErrFormat => "MVTAP_ERR_FORMAT",
        MvtapStatus::ErrInput => "MVTAP_ERR_INPUT",
        MvtapStatus::ErrCancelled => "MVTAP_ERR_CANCELLED",
        MvtapStatus::ErrInternal => "MVTAP_ERR_INTERNAL",
    }
}

/// Every enumerator of the header with its Rust value.
fn enumerators() -> Vec<(&'static str, i64)> {
    let statuses = [
        MvtapStatus::Ok,
        MvtapStatus::ErrArgument,
        MvtapStatus::ErrIo,
        MvtapStatus::ErrFormat,
        MvtapStatus::ErrInput,
        MvtapStatus::ErrCancelled,
        MvtapStatus::ErrInternal,
    ];
    let mut all: Vec<(&str, i64)> = statuses
        .iter()
        .map(|&s| (status_name(s), s as i64))
        .collect();
    all.extend([
        ("MVTAP_RESOLUTION_MODEL", MVTAP_RESOLUTION_MODEL as i64),
        ("MVTAP_RESOLUTION_NATIVE", MVTAP_RESOLUTION_NATIVE as i64),
        ("MVTAP_RESOLUTION_FIXED", MVTAP_RESOLUTION_FIXED as i64),
        ("MVTAP_PRECISION_EXACT", MVTAP_PRECISION_EXACT as i64),
        ("MVTAP_PRECISION_FAST", MVTAP_PRECISION_FAST as i64),
    ]);
    all
}

/// A struct's layout: name, size, alignment, fields in order (name, offset,
/// C type).
struct Layout {
    name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<(&'static str, usize, String)>,
}

/// `layout!(S { a, b })`: the layout of `S`; the pattern fails to compile
/// when `S` has a field not listed.
macro_rules! layout {
    ($s:ident { $($f:ident),* $(,)? }) => {{
        #[allow(dead_code)]
        fn exhaustive(s: &$s) {
            let $s { $($f: _),* } = s;
        }
        Layout {
            name: stringify!($s),
            size: size_of::<$s>(),
            align: align_of::<$s>(),
            fields: vec![$((
                stringify!($f),
                offset_of!($s, $f),
                field_type::<$s, _>(|s| &s.$f),
            )),*],
        }
    }};
}

fn layouts() -> Vec<Layout> {
    vec![
        layout!(MvtapScene {
            views,
            frames,
            height,
            width,
            points,
            video,
            queries,
            intrinsics,
            extrinsics
        }),
        layout!(MvtapOptions {
            iters,
            resolution,
            height,
            width,
            precision,
            progress,
            user
        }),
        layout!(MvtapOnlineSetup {
            views,
            height,
            width,
            points,
            queries,
            intrinsics,
            extrinsics,
            distortion,
            per_frame_cameras
        }),
        layout!(MvtapOnlineFrame {
            frame,
            views,
            points,
            tracks,
            visibility,
            confidence
        }),
    ]
}

/// The header without comments.
fn header_code() -> String {
    let text = std::fs::read_to_string(include_dir().join("mvtap.h")).expect("read mvtap.h");
    let mut out = String::new();
    let mut rest = text.as_str();
    while !rest.is_empty() {
        if let Some(r) = rest.strip_prefix("/*") {
            rest = &r[r.find("*/").expect("unterminated comment") + 2..];
            out.push(' ');
        } else if let Some(r) = rest.strip_prefix("//") {
            rest = &r[r.find('\n').unwrap_or(r.len())..];
        } else {
            let c = rest.chars().next().unwrap();
            out.push(c);
            rest = &rest[c.len_utf8()..];
        }
    }
    out
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// Identifiers starting with `prefix` followed (after spaces) by `next`.
fn idents_before(code: &str, prefix: &str, next: char) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    for (i, _) in code.match_indices(prefix) {
        if code[..i].chars().next_back().is_some_and(is_ident) {
            continue;
        }
        let end = code[i..]
            .find(|c| !is_ident(c))
            .map_or(code.len(), |e| i + e);
        if code[end..].trim_start().starts_with(next) {
            found.insert(code[i..end].to_string());
        }
    }
    found
}

/// The field names of `typedef struct NAME { ... }` in the header, in order.
fn header_fields(code: &str, name: &str) -> Vec<String> {
    let open = format!("typedef struct {name} {{");
    let start = code
        .find(&open)
        .unwrap_or_else(|| panic!("{open} not in header"))
        + open.len();
    let body = &code[start..start + code[start..].find('}').expect("struct end")];
    let mut names = Vec::new();
    for decl in body.split(';').map(str::trim).filter(|d| !d.is_empty()) {
        for part in decl.split(',') {
            let part = part.trim_end();
            let from = part.rfind(|c| !is_ident(c)).map_or(0, |p| p + 1);
            names.push(part[from..].to_string());
        }
    }
    names
}

fn include_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("include")
}

/// The generated C11 file of static assertions.
fn generated_checks(functions: &[(&str, String)]) -> String {
    let mut c = String::new();
    c.push_str("#include <stddef.h>\n#include \"mvtap.h\"\n");
    c.push_str("#define SAME(expr, type) _Generic((expr), type: 1, default: 0)\n");
    for (name, ty) in functions {
        writeln!(
            c,
            "_Static_assert(SAME(&{name}, {ty}), \"{name}: the Rust side is {ty}\");"
        )
        .unwrap();
    }
    writeln!(
        c,
        "_Static_assert(SAME((MvtapProgress)0, {ty}), \"MvtapProgress: the Rust side is {ty}\");",
        ty = <MvtapProgress as CType>::c()
    )
    .unwrap();
    for (name, value) in enumerators() {
        writeln!(
            c,
            "_Static_assert({name} == {value}, \"{name}: the Rust side is {value}\");"
        )
        .unwrap();
    }
    writeln!(
        c,
        "_Static_assert(sizeof(MvtapStatus) == {}, \"sizeof(MvtapStatus)\");",
        size_of::<MvtapStatus>()
    )
    .unwrap();
    for l in layouts() {
        let s = l.name;
        writeln!(
            c,
            "_Static_assert(sizeof({s}) == {}, \"sizeof({s})\");",
            l.size
        )
        .unwrap();
        writeln!(
            c,
            "_Static_assert(_Alignof({s}) == {}, \"_Alignof({s})\");",
            l.align
        )
        .unwrap();
        for (f, offset, ty) in &l.fields {
            writeln!(
                c,
                "_Static_assert(offsetof({s}, {f}) == {offset}, \"offsetof({s}, {f})\");"
            )
            .unwrap();
            writeln!(
                c,
                "_Static_assert(SAME((({s} *)0)->{f}, {ty}), \"{s}.{f}: the Rust side is {ty}\");"
            )
            .unwrap();
        }
    }
    c.push_str("int main(void) { return 0; }\n");
    c
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mvtap-abi-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// Compiles `source` (syntax only) with `compiler` and `flags`; the
/// compiler's messages on failure.
fn compile(compiler: &str, flags: &[&str], source: &str, name: &str) -> Result<(), String> {
    let dir = scratch(name);
    let file = dir.join(name);
    std::fs::write(&file, source).expect("write source");
    let out = Command::new(compiler)
        .args(flags)
        .arg("-fsyntax-only")
        .arg("-I")
        .arg(include_dir())
        .arg(&file)
        .output()
        .unwrap_or_else(|e| panic!("running {compiler}: {e} (set CC / CXX)"));
    let _ = std::fs::remove_dir_all(&dir);
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).into_owned())
    }
}

fn cc() -> String {
    std::env::var("CC").unwrap_or_else(|_| "cc".into())
}

const C11: &[&str] = &["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic"];

#[test]
fn header_declares_what_rust_exports() {
    let code = header_code();
    let functions = functions();
    let listed: BTreeSet<String> = functions.iter().map(|(n, _)| n.to_string()).collect();
    assert_eq!(
        idents_before(&code, "mvtap_", '('),
        listed,
        "functions declared in mvtap.h vs the list checked here"
    );
    let rust = include_str!("lib.rs");
    let exported: BTreeSet<String> = rust
        .match_indices("extern \"C\" fn ")
        .map(|(i, m)| {
            let name = &rust[i + m.len()..];
            name[..name.find(|c| !is_ident(c)).unwrap_or(0)].to_string()
        })
        .filter(|n| !n.is_empty())
        .collect();
    assert_eq!(
        exported, listed,
        "extern \"C\" functions of lib.rs vs the list checked here"
    );
    let enums: BTreeSet<String> = enumerators().iter().map(|(n, _)| n.to_string()).collect();
    assert_eq!(
        idents_before(&code, "MVTAP_", '='),
        enums,
        "enumerators of mvtap.h vs the Rust constants"
    );
    for l in layouts() {
        let rust: Vec<&str> = l.fields.iter().map(|f| f.0).collect();
        assert_eq!(
            header_fields(&code, l.name),
            rust,
            "fields of {} in mvtap.h vs Rust",
            l.name
        );
    }
    compile(&cc(), C11, &generated_checks(&functions), "abi_check.c")
        .unwrap_or_else(|e| panic!("mvtap.h disagrees with the Rust side:\n{e}"));
}

#[test]
fn drift_check_catches_a_wrong_type() {
    // The check itself must fail on a mismatch: claim that `mvtap_track`
    // takes a mutable tracker.
    let mut functions = functions();
    let track = functions.iter_mut().find(|f| f.0 == "mvtap_track").unwrap();
    track.1 = track
        .1
        .replacen("MvtapTracker const *", "MvtapTracker *", 1);
    assert!(compile(&cc(), C11, &generated_checks(&functions), "wrong.c").is_err());
    let mut enums = generated_checks(&self::functions());
    enums = enums.replace("MVTAP_ERR_IO == 2", "MVTAP_ERR_IO == 3");
    assert!(compile(&cc(), C11, &enums, "wrong_enum.c").is_err());
}

#[test]
fn header_compiles_as_c99_and_cpp() {
    let src = "#include \"mvtap.h\"\nint main(void) { return 0; }\n";
    compile(
        &cc(),
        &["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"],
        src,
        "c99.c",
    )
    .unwrap_or_else(|e| panic!("mvtap.h as C99:\n{e}"));
    let cxx = std::env::var("CXX").unwrap_or_else(|_| "c++".into());
    let src = "#include \"mvtap.h\"\nint main() { return 0; }\n";
    compile(
        &cxx,
        &[
            "-x",
            "c++",
            "-std=c++11",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
        ],
        src,
        "cpp.cc",
    )
    .unwrap_or_else(|e| panic!("mvtap.h as C++:\n{e}"));
}
