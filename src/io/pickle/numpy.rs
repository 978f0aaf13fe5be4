//! A restricted reader for `.npy` files that hold a pickled dict of NumPy
//! arrays, as `np.save(path, {...})` writes them (Harmony4D's
//! `annotations.npy`, Kubric's `tracks.npy`).
//!
//! Nothing is executed. The pickle stream is parsed by the project's one
//! restricted unpickler, [`super`] (`io::pickle`), which turns every
//! call into plain data (an opaque object with its class name, arguments
//! and `BUILD` state). This module then refuses any pickle that names a
//! global other than the few NumPy data ones, and rebuilds those as data:
//! `numpy.core.multiarray._reconstruct` (and its `numpy._core` spelling)
//! with `numpy.ndarray`, `numpy.dtype`, `numpy.core.multiarray.scalar`,
//! `_codecs.encode` and `builtins.bytearray`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::{self as raw, Global, Object, Opaque, Unpickled};

/// Errors reading a pickled `.npy` file.
#[derive(Debug, thiserror::Error)]
pub enum PickleError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// The stream is malformed or uses something this reader refuses.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is malformed or refused.
        reason: String,
    },
}

/// Element type of a rebuilt array.
#[derive(Debug, Clone, PartialEq)]
pub struct Dtype {
    /// NumPy kind and size, e.g. `f4`, `f8`, `b1`, `u1`, `i8`, `O`.
    pub code: String,
    /// Big-endian byte order.
    pub big_endian: bool,
}

/// Storage of a rebuilt array.
#[derive(Debug, Clone, PartialEq)]
pub enum ArrayData {
    /// Raw element bytes, row-major unless `fortran`.
    Raw(Vec<u8>),
    /// Elements of an object array.
    Objects(Vec<Value>),
}

/// A NumPy array rebuilt from a pickle.
#[derive(Debug, Clone, PartialEq)]
pub struct NdArray {
    /// Extent of each axis.
    pub shape: Vec<usize>,
    /// Element type.
    pub dtype: Dtype,
    /// Column-major storage.
    pub fortran: bool,
    /// The elements.
    pub data: ArrayData,
}

/// A value of the restricted pickle language.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `None`.
    None,
    /// A bool.
    Bool(bool),
    /// An integer that fits 64 bits.
    Int(i64),
    /// A float.
    Float(f64),
    /// A string.
    Str(String),
    /// Bytes.
    Bytes(Vec<u8>),
    /// A tuple.
    Tuple(Vec<Value>),
    /// A list.
    List(Vec<Value>),
    /// A dict, in insertion order.
    Dict(Vec<(Value, Value)>),
    /// One of the allowed callables, by `module.name`.
    Global(String),
    /// A dtype.
    Dtype(Dtype),
    /// An array.
    Array(NdArray),
}

impl NdArray {
    /// Number of elements; `None` if the shape overflows.
    fn elements(&self) -> Option<usize> {
        self.shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d))
    }

    /// The elements as f64 in row-major order; `None` for unsupported
    /// element types (object, complex, strings) or short data.
    pub fn to_f64(&self) -> Option<Vec<f64>> {
        let ArrayData::Raw(bytes) = &self.data else {
            return None;
        };
        let n = self.elements()?;
        let size: usize = self.dtype.code.get(1..)?.parse().ok()?;
        if !(1..=8).contains(&size) || bytes.len() < n.checked_mul(size)? {
            return None;
        }
        let kind = self.dtype.code.chars().next()?;
        let be = self.dtype.big_endian;
        let mut out = Vec::with_capacity(n);
        for chunk in bytes.chunks_exact(size).take(n) {
            let mut b = [0u8; 8];
            b[..size].copy_from_slice(chunk);
            if be {
                b[..size].reverse();
            }
            let v = match (kind, size) {
                ('f', 4) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                ('f', 8) => f64::from_le_bytes(b),
                ('f', 2) => half::f16::from_le_bytes([b[0], b[1]]).to_f64(),
                ('b', 1) | ('u', 1) => b[0] as f64,
                ('i', 1) => b[0] as i8 as f64,
                ('u', 2) => u16::from_le_bytes([b[0], b[1]]) as f64,
                ('i', 2) => i16::from_le_bytes([b[0], b[1]]) as f64,
                ('u', 4) => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                ('i', 4) => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                ('u', 8) => u64::from_le_bytes(b) as f64,
                ('i', 8) => i64::from_le_bytes(b) as f64,
                _ => return None,
            };
            out.push(v);
        }
        if self.fortran && self.shape.len() > 1 {
            out = fortran_to_c(&out, &self.shape);
        }
        Some(out)
    }
}

fn fortran_to_c(data: &[f64], shape: &[usize]) -> Vec<f64> {
    let n = data.len();
    let mut out = vec![0.0; n];
    let mut idx = vec![0usize; shape.len()];
    for slot in out.iter_mut() {
        // idx is the C-order multi-index of `slot`; find its Fortran offset.
        let mut off = 0;
        let mut stride = 1;
        for (d, &i) in idx.iter().enumerate() {
            off += i * stride;
            stride *= shape[d];
        }
        *slot = data[off];
        for d in (0..shape.len()).rev() {
            idx[d] += 1;
            if idx[d] < shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    out
}

/// The globals a NumPy pickle of plain data names; any other is refused.
const ALLOWED: [&str; 8] = [
    "numpy.core.multiarray._reconstruct",
    "numpy._core.multiarray._reconstruct",
    "numpy.ndarray",
    "numpy.dtype",
    "numpy.core.multiarray.scalar",
    "numpy._core.multiarray.scalar",
    "_codecs.encode",
    "builtins.bytearray",
];

/// Deepest nesting of values unfolded (a self-referring container, which
/// the memo allows, is caught here).
const MAX_DEPTH: usize = 128;

/// Resource bounds of the underlying unpickler. The whole file is already in
/// memory, so its size is not limited again here; the arena the unpickler
/// builds is linear in it.
fn limits() -> raw::Limits {
    raw::Limits {
        max_input: usize::MAX,
        ..raw::Limits::default()
    }
}

/// Refuses every global (and every object built from one) that is not a
/// NumPy data global. The arena holds each global the stream named, in
/// stream order, so nothing named anywhere in the pickle escapes this.
fn check_globals(u: &Unpickled) -> Result<(), String> {
    for o in u.objects() {
        let name = match o {
            Object::Global(Global::Other(n)) | Object::Opaque(Opaque { class: n, .. }) => {
                if ALLOWED.contains(&n.as_str()) {
                    continue;
                }
                n.clone()
            }
            Object::Global(Global::RebuildTensorV2) => "torch._utils._rebuild_tensor_v2".into(),
            Object::Global(Global::RebuildTensor) => "torch._utils._rebuild_tensor".into(),
            Object::Global(Global::RebuildParameter) => "torch._utils._rebuild_parameter".into(),
            Object::Global(Global::OrderedDict) => {
                "collections.OrderedDict (or builtins.dict)".into()
            }
            Object::Global(Global::StorageClass(t)) => format!("torch storage ({})", t.name()),
            Object::Storage(_) | Object::Tensor(_) => "a torch storage".into(),
            Object::Str(_)
            | Object::Bytes(_)
            | Object::BigInt(_)
            | Object::Tuple(_)
            | Object::List(_)
            | Object::Dict(_)
            | Object::Set(_) => continue,
        };
        return Err(format!(
            "refusing to load `{name}` (only plain NumPy data is read)"
        ));
    }
    Ok(())
}

/// What an allowed global does when the pickle calls it.
#[derive(Clone, Copy)]
enum Callable {
    Reconstruct,
    Dtype,
    Scalar,
    Encode,
    ByteArray,
}

fn callable(class: &str) -> Option<Callable> {
    Some(match class {
        "numpy.core.multiarray._reconstruct" | "numpy._core.multiarray._reconstruct" => {
            Callable::Reconstruct
        }
        "numpy.dtype" => Callable::Dtype,
        "numpy.core.multiarray.scalar" | "numpy._core.multiarray.scalar" => Callable::Scalar,
        "_codecs.encode" => Callable::Encode,
        "builtins.bytearray" => Callable::ByteArray,
        _ => return None,
    })
}

/// Latin-1 text back to its bytes (how protocol 0-2 pickles carry bytes).
fn latin1(s: &str) -> Vec<u8> {
    s.chars().map(|c| c as u32 as u8).collect()
}

/// Unfolds the unpickler's arena into owned [`Value`]s, rebuilding the NumPy
/// objects from their call arguments and `BUILD` states.
///
/// The memo lets a pickle refer to one object many times; unfolding copies
/// it each time, so the work is bounded by a budget of values and of bytes
/// proportional to the input (a legitimate pickle shares little).
struct Unfold<'a> {
    u: &'a Unpickled,
    nodes_left: usize,
    bytes_left: usize,
}

impl Unfold<'_> {
    fn spend_bytes(&mut self, n: usize) -> Result<(), String> {
        self.bytes_left = self
            .bytes_left
            .checked_sub(n)
            .ok_or("the pickle refers to its data too many times to unfold")?;
        Ok(())
    }

    fn value(&mut self, v: raw::Value, depth: usize) -> Result<Value, String> {
        self.nodes_left = self
            .nodes_left
            .checked_sub(1)
            .ok_or("the pickle refers to its values too many times to unfold")?;
        Ok(match v {
            raw::Value::None => Value::None,
            raw::Value::Bool(b) => Value::Bool(b),
            raw::Value::Int(i) => Value::Int(i),
            raw::Value::Float(f) => Value::Float(f),
            raw::Value::Obj(id) => {
                if depth >= MAX_DEPTH {
                    return Err("values nest too deeply (or contain themselves)".into());
                }
                let o = self.u.get(id).ok_or("dangling object reference")?;
                self.object(o, depth + 1)?
            }
        })
    }

    fn values(&mut self, items: &[raw::Value], depth: usize) -> Result<Vec<Value>, String> {
        items.iter().map(|&v| self.value(v, depth)).collect()
    }

    fn object(&mut self, o: &Object, depth: usize) -> Result<Value, String> {
        Ok(match o {
            Object::Str(s) => {
                self.spend_bytes(s.len())?;
                Value::Str(s.clone())
            }
            Object::Bytes(b) => {
                self.spend_bytes(b.len())?;
                Value::Bytes(b.clone())
            }
            Object::BigInt(_) => return Err("integer too large".into()),
            Object::Tuple(t) => Value::Tuple(self.values(t, depth)?),
            Object::List(l) => Value::List(self.values(l, depth)?),
            Object::Dict(d) => {
                let mut out = Vec::with_capacity(d.len());
                for &(k, v) in d {
                    out.push((self.value(k, depth)?, self.value(v, depth)?));
                }
                Value::Dict(out)
            }
            Object::Set(_) => return Err("sets are not supported".into()),
            Object::Global(Global::Other(name)) if ALLOWED.contains(&name.as_str()) => {
                Value::Global(name.clone())
            }
            Object::Opaque(op) => self.opaque(op, depth)?,
            // `check_globals` refused these already.
            Object::Global(_) | Object::Storage(_) | Object::Tensor(_) => {
                return Err("refusing a non-NumPy object".into())
            }
        })
    }

    fn opaque(&mut self, op: &Opaque, depth: usize) -> Result<Value, String> {
        let name = op.class.as_str();
        let Some(kind) = callable(name) else {
            return Err(format!("`{name}` cannot be called"));
        };
        if let Callable::Reconstruct = kind {
            // `_reconstruct(ndarray, (0,), b'b')` makes an empty array; the
            // `BUILD` state holds everything.
            let empty = NdArray {
                shape: Vec::new(),
                dtype: Dtype {
                    code: "O".into(),
                    big_endian: false,
                },
                fortran: false,
                data: ArrayData::Raw(Vec::new()),
            };
            return match op.state {
                None => Ok(Value::Array(empty)),
                Some(s) => match self.value(s, depth)? {
                    Value::Tuple(s) => array_state(empty, s).map(Value::Array),
                    _ => Err("BUILD on an unsupported object".into()),
                },
            };
        }
        let args = match op.args {
            Some(a) => match self.value(a, depth)? {
                Value::Tuple(t) => t,
                _ => return Err("REDUCE arguments are not a tuple".into()),
            },
            None => Vec::new(),
        };
        let state = match op.state {
            Some(s) => Some(self.value(s, depth)?),
            None => None,
        };
        match kind {
            Callable::Dtype => {
                let Some(Value::Str(code)) = args.first() else {
                    return Err("numpy.dtype needs a type string".into());
                };
                let mut d = Dtype {
                    code: code.clone(),
                    big_endian: false,
                };
                match state {
                    None => {}
                    Some(Value::Tuple(s)) => {
                        if let Some(Value::Str(order)) = s.get(1) {
                            d.big_endian = order == ">";
                        }
                    }
                    Some(_) => return Err("BUILD on an unsupported object".into()),
                }
                Ok(Value::Dtype(d))
            }
            _ if state.is_some() => Err("BUILD on an unsupported object".into()),
            Callable::Scalar => match (args.first(), args.get(1)) {
                (Some(Value::Dtype(d)), Some(Value::Bytes(b))) => {
                    let a = NdArray {
                        shape: Vec::new(),
                        dtype: d.clone(),
                        fortran: false,
                        data: ArrayData::Raw(b.clone()),
                    };
                    let v = a.to_f64().and_then(|v| v.first().copied());
                    match (d.code.as_str(), v) {
                        ("b1", Some(x)) => Ok(Value::Bool(x != 0.0)),
                        (c, Some(x)) if c.starts_with('f') => Ok(Value::Float(x)),
                        (_, Some(x)) => Ok(Value::Int(x as i64)),
                        _ => Err(format!("unsupported scalar dtype {}", d.code)),
                    }
                }
                _ => Err("numpy scalar needs (dtype, bytes)".into()),
            },
            // _codecs.encode(str, 'latin1'): each char is one byte.
            Callable::Encode => match args.first() {
                Some(Value::Str(s)) => Ok(Value::Bytes(latin1(s))),
                _ => Err("_codecs.encode needs a string".into()),
            },
            Callable::ByteArray => match args.into_iter().next() {
                Some(Value::Bytes(b)) => Ok(Value::Bytes(b)),
                None => Ok(Value::Bytes(Vec::new())),
                _ => Err("bytearray needs bytes".into()),
            },
            Callable::Reconstruct => Err("BUILD on an unsupported object".into()),
        }
    }
}

/// Applies `ndarray.__setstate__((version, shape, dtype, fortran, data))`.
fn array_state(mut a: NdArray, mut s: Vec<Value>) -> Result<NdArray, String> {
    if s.len() < 5 {
        return Err("array state is too short".into());
    }
    let Value::Tuple(shape) = &s[1] else {
        return Err("array shape is not a tuple".into());
    };
    a.shape = shape
        .iter()
        .map(|d| match d {
            Value::Int(x) => usize::try_from(*x).map_err(|_| "bad array dimension".to_string()),
            _ => Err("bad array dimension".to_string()),
        })
        .collect::<Result<_, _>>()?;
    let Value::Dtype(d) = &s[2] else {
        return Err("array dtype is not a dtype".into());
    };
    a.dtype = d.clone();
    a.fortran = matches!(s[3], Value::Bool(true));
    a.data = match std::mem::replace(&mut s[4], Value::None) {
        Value::Bytes(b) => ArrayData::Raw(b),
        Value::Str(t) => ArrayData::Raw(latin1(&t)),
        Value::List(items) => ArrayData::Objects(items),
        _ => return Err("unsupported array data".into()),
    };
    Ok(a)
}

/// Interprets a pickle stream (no `.npy` header) with
/// [`super::unpickle`], refusing every global but the
/// NumPy data ones, and rebuilds the NumPy objects it describes.
pub fn unpickle(bytes: &[u8]) -> Result<Value, String> {
    let u = raw::unpickle(bytes, &limits()).map_err(|e| e.to_string())?;
    check_globals(&u)?;
    let budget = bytes.len().saturating_add(1024);
    Unfold {
        u: &u,
        nodes_left: budget.saturating_mul(8),
        bytes_left: budget.saturating_mul(2),
    }
    .value(u.root(), 0)
}

/// Reads an `.npy` file holding a pickled dict (`np.save(path, dict)`,
/// loaded upstream with `np.load(path, allow_pickle=True).item()`) and
/// returns its entries by key. Plain (non-object) `.npy` files are refused.
pub fn read_npy_dict(path: &Path) -> Result<HashMap<String, Value>, PickleError> {
    let fail = |reason: String| PickleError::Format {
        path: path.to_path_buf(),
        reason,
    };
    let bytes = std::fs::read(path).map_err(|source| PickleError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let header = crate::io::npy::parse_header(&bytes).map_err(|e| fail(e.to_string()))?;
    if header.descr != "|O" {
        return Err(fail(format!(
            "expected a pickled object array, found dtype {}",
            header.descr
        )));
    }
    let end = header.data_offset;
    let value = unpickle(&bytes[end..]).map_err(fail)?;
    let dict = match value {
        Value::Array(NdArray {
            data: ArrayData::Objects(mut items),
            shape,
            ..
        }) if shape.is_empty() && items.len() == 1 => items.remove(0),
        v @ Value::Dict(_) => v,
        _ => return Err(fail("the file does not hold a single dict".into())),
    };
    let Value::Dict(entries) = dict else {
        return Err(fail("the file does not hold a dict".into()));
    };
    let mut out = HashMap::new();
    for (k, v) in entries {
        if let Value::Str(k) = k {
            out.insert(k, v);
        }
    }
    Ok(out)
}

#[cfg(test)]
#[path = "numpy_tests.rs"]
mod tests;
