//! A restricted reader for `.npy` files that hold a pickled dict of NumPy
//! arrays, as `np.save(path, {...})` writes them (Harmony4D's
//! `annotations.npy`, Kubric's `tracks.npy`).
//!
//! Nothing is executed: the pickle stream is interpreted by a small stack
//! machine that knows the opcodes of protocols 2 to 5 needed for plain data
//! (dicts, lists, tuples, strings, numbers, bytes) and exactly four callables,
//! each rebuilt as data: `numpy.core.multiarray._reconstruct` (and its
//! `numpy._core` spelling), `numpy.dtype`, `numpy.core.multiarray.scalar`
//! and `_codecs.encode`. Any other global is refused with an error.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Errors reading a pickled `.npy` file.
#[derive(Debug, thiserror::Error)]
pub enum PickleError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The stream is malformed or uses something this reader refuses.
    #[error("{path}: {reason}")]
    Format { path: PathBuf, reason: String },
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
    fn elements(&self) -> usize {
        self.shape.iter().product()
    }

    /// The elements as f64 in row-major order; `None` for unsupported
    /// element types (object, complex, strings) or short data.
    pub fn to_f64(&self) -> Option<Vec<f64>> {
        let ArrayData::Raw(bytes) = &self.data else {
            return None;
        };
        let n = self.elements();
        let size: usize = self.dtype.code.get(1..)?.parse().ok()?;
        if bytes.len() < n * size {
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

enum Item {
    Mark,
    V(Value),
}

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    stack: Vec<Item>,
    memo: HashMap<u32, Value>,
}

impl<'a> Machine<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.pos.checked_add(n).ok_or("length overflow")?;
        let s = self.data.get(self.pos..end).ok_or("truncated pickle")?;
        self.pos = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, String> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Result<usize, String> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        usize::try_from(u64::from_le_bytes(a)).map_err(|_| "length overflow".to_string())
    }
    fn line(&mut self) -> Result<String, String> {
        let rest = &self.data[self.pos..];
        let end = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or("unterminated line")?;
        self.pos += end + 1;
        Ok(String::from_utf8_lossy(&rest[..end]).into_owned())
    }
    fn push(&mut self, v: Value) {
        self.stack.push(Item::V(v));
    }
    fn pop(&mut self) -> Result<Value, String> {
        match self.stack.pop() {
            Some(Item::V(v)) => Ok(v),
            Some(Item::Mark) => Err("unexpected mark".into()),
            None => Err("stack underflow".into()),
        }
    }
    fn pop_mark(&mut self) -> Result<Vec<Value>, String> {
        let mut items = Vec::new();
        loop {
            match self.stack.pop() {
                Some(Item::V(v)) => items.push(v),
                Some(Item::Mark) => break,
                None => return Err("no mark on the stack".into()),
            }
        }
        items.reverse();
        Ok(items)
    }
    fn str_of(&mut self, n: usize) -> Result<Value, String> {
        let b = self.take(n)?;
        Ok(Value::Str(
            std::str::from_utf8(b)
                .map_err(|_| "invalid utf-8 string")?
                .to_string(),
        ))
    }
    fn top_mut(&mut self) -> Result<&mut Value, String> {
        match self.stack.last_mut() {
            Some(Item::V(v)) => Ok(v),
            _ => Err("no container on the stack".into()),
        }
    }
    fn global(&mut self, module: String, name: String) -> Result<(), String> {
        let full = format!("{module}.{name}");
        if !ALLOWED.contains(&full.as_str()) {
            return Err(format!(
                "refusing to load `{full}` (only plain NumPy data is read)"
            ));
        }
        self.push(Value::Global(full));
        Ok(())
    }

    fn run(mut self) -> Result<Value, String> {
        loop {
            let op = self.u8()?;
            match op {
                0x80 => {
                    self.u8()?;
                }
                0x95 => {
                    self.take(8)?;
                }
                b'.' => return self.pop(),
                b'(' => self.stack.push(Item::Mark),
                b'}' => self.push(Value::Dict(Vec::new())),
                b']' => self.push(Value::List(Vec::new())),
                b')' => self.push(Value::Tuple(Vec::new())),
                b't' => {
                    let items = self.pop_mark()?;
                    self.push(Value::Tuple(items));
                }
                b'l' => {
                    let items = self.pop_mark()?;
                    self.push(Value::List(items));
                }
                b'd' => {
                    let items = self.pop_mark()?;
                    self.push(Value::Dict(pairs(items)?));
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    let mut items = Vec::with_capacity(n);
                    for _ in 0..n {
                        items.push(self.pop()?);
                    }
                    items.reverse();
                    self.push(Value::Tuple(items));
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    match self.top_mut()? {
                        Value::Dict(d) => d.push((k, v)),
                        _ => return Err("SETITEM on a non-dict".into()),
                    }
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    let new = pairs(items)?;
                    match self.top_mut()? {
                        Value::Dict(d) => d.extend(new),
                        _ => return Err("SETITEMS on a non-dict".into()),
                    }
                }
                b'a' => {
                    let v = self.pop()?;
                    match self.top_mut()? {
                        Value::List(l) => l.push(v),
                        _ => return Err("APPEND on a non-list".into()),
                    }
                }
                b'e' => {
                    let items = self.pop_mark()?;
                    match self.top_mut()? {
                        Value::List(l) => l.extend(items),
                        _ => return Err("APPENDS on a non-list".into()),
                    }
                }
                b'q' | b'r' | 0x94 => {
                    let idx = match op {
                        b'q' => self.u8()? as u32,
                        b'r' => self.u32()?,
                        _ => self.memo.len() as u32,
                    };
                    let top = match self.stack.last() {
                        Some(Item::V(v)) => v.clone(),
                        _ => return Err("memoizing a mark".into()),
                    };
                    self.memo.insert(idx, top);
                }
                b'h' | b'j' => {
                    let idx = if op == b'h' {
                        self.u8()? as u32
                    } else {
                        self.u32()?
                    };
                    let v = self.memo.get(&idx).cloned().ok_or("unknown memo entry")?;
                    self.push(v);
                }
                b'c' => {
                    let module = self.line()?;
                    let name = self.line()?;
                    self.global(module, name)?;
                }
                0x93 => {
                    let name = self.pop()?;
                    let module = self.pop()?;
                    match (module, name) {
                        (Value::Str(m), Value::Str(n)) => self.global(m, n)?,
                        _ => return Err("STACK_GLOBAL needs two strings".into()),
                    }
                }
                0x8c => {
                    let n = self.u8()? as usize;
                    let v = self.str_of(n)?;
                    self.push(v);
                }
                b'X' => {
                    let n = self.u32()? as usize;
                    let v = self.str_of(n)?;
                    self.push(v);
                }
                0x8d => {
                    let n = self.u64()?;
                    let v = self.str_of(n)?;
                    self.push(v);
                }
                b'C' | b'B' | 0x8e | 0x96 => {
                    let n = match op {
                        b'C' => self.u8()? as usize,
                        b'B' => self.u32()? as usize,
                        _ => self.u64()?,
                    };
                    let b = self.take(n)?.to_vec();
                    self.push(Value::Bytes(b));
                }
                b'J' => {
                    let b = self.take(4)?;
                    self.push(Value::Int(
                        i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i64
                    ));
                }
                b'K' => {
                    let v = self.u8()?;
                    self.push(Value::Int(v as i64));
                }
                b'M' => {
                    let b = self.take(2)?;
                    self.push(Value::Int(u16::from_le_bytes([b[0], b[1]]) as i64));
                }
                0x8a => {
                    let n = self.u8()? as usize;
                    let b = self.take(n)?;
                    if n > 8 {
                        return Err("integer too large".into());
                    }
                    let mut a = if b.last().is_some_and(|&x| x & 0x80 != 0) {
                        [0xffu8; 8]
                    } else {
                        [0u8; 8]
                    };
                    a[..n].copy_from_slice(b);
                    self.push(Value::Int(i64::from_le_bytes(a)));
                }
                b'G' => {
                    let b = self.take(8)?;
                    let mut a = [0u8; 8];
                    a.copy_from_slice(b);
                    self.push(Value::Float(f64::from_be_bytes(a)));
                }
                0x88 => self.push(Value::Bool(true)),
                0x89 => self.push(Value::Bool(false)),
                b'N' => self.push(Value::None),
                b'R' => {
                    let args = self.pop()?;
                    let func = self.pop()?;
                    let v = reduce(func, args)?;
                    self.push(v);
                }
                b'b' => {
                    let state = self.pop()?;
                    let obj = self.pop()?;
                    let v = build(obj, state)?;
                    self.push(v);
                }
                other => return Err(format!("unsupported pickle opcode 0x{other:02x}")),
            }
        }
    }
}

fn pairs(items: Vec<Value>) -> Result<Vec<(Value, Value)>, String> {
    if items.len() % 2 != 0 {
        return Err("odd number of dict items".into());
    }
    let mut out = Vec::with_capacity(items.len() / 2);
    let mut it = items.into_iter();
    while let (Some(k), Some(v)) = (it.next(), it.next()) {
        out.push((k, v));
    }
    Ok(out)
}

fn reduce(func: Value, args: Value) -> Result<Value, String> {
    let Value::Global(name) = func else {
        return Err("REDUCE on something not callable".into());
    };
    let Value::Tuple(args) = args else {
        return Err("REDUCE arguments are not a tuple".into());
    };
    match name.rsplit('.').next().unwrap_or("") {
        "_reconstruct" => Ok(Value::Array(NdArray {
            shape: Vec::new(),
            dtype: Dtype {
                code: "O".into(),
                big_endian: false,
            },
            fortran: false,
            data: ArrayData::Raw(Vec::new()),
        })),
        "dtype" => match args.first() {
            Some(Value::Str(code)) => Ok(Value::Dtype(Dtype {
                code: code.clone(),
                big_endian: false,
            })),
            _ => Err("numpy.dtype needs a type string".into()),
        },
        "scalar" => match (args.first(), args.get(1)) {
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
        "encode" => match args.first() {
            // _codecs.encode(str, 'latin1'): each char is one byte.
            Some(Value::Str(s)) => Ok(Value::Bytes(s.chars().map(|c| c as u32 as u8).collect())),
            _ => Err("_codecs.encode needs a string".into()),
        },
        "bytearray" => match args.first() {
            Some(Value::Bytes(b)) => Ok(Value::Bytes(b.clone())),
            None => Ok(Value::Bytes(Vec::new())),
            _ => Err("bytearray needs bytes".into()),
        },
        _ => Err(format!("`{name}` cannot be called")),
    }
}

fn build(obj: Value, state: Value) -> Result<Value, String> {
    match (obj, state) {
        (Value::Dtype(mut d), Value::Tuple(s)) => {
            if let Some(Value::Str(order)) = s.get(1) {
                d.big_endian = order == ">";
            }
            Ok(Value::Dtype(d))
        }
        (Value::Array(mut a), Value::Tuple(s)) => {
            if s.len() < 5 {
                return Err("array state is too short".into());
            }
            let Value::Tuple(shape) = &s[1] else {
                return Err("array shape is not a tuple".into());
            };
            a.shape = shape
                .iter()
                .map(|d| match d {
                    Value::Int(x) if *x >= 0 => Ok(*x as usize),
                    _ => Err("bad array dimension".to_string()),
                })
                .collect::<Result<_, _>>()?;
            let Value::Dtype(d) = &s[2] else {
                return Err("array dtype is not a dtype".into());
            };
            a.dtype = d.clone();
            a.fortran = matches!(s[3], Value::Bool(true));
            a.data = match &s[4] {
                Value::Bytes(b) => ArrayData::Raw(b.clone()),
                Value::Str(t) => ArrayData::Raw(t.chars().map(|c| c as u32 as u8).collect()),
                Value::List(items) => ArrayData::Objects(items.clone()),
                _ => return Err("unsupported array data".into()),
            };
            Ok(Value::Array(a))
        }
        (Value::Dict(d), Value::Dict(s)) => {
            let mut d = d;
            d.extend(s);
            Ok(Value::Dict(d))
        }
        _ => Err("BUILD on an unsupported object".into()),
    }
}

/// Interprets a pickle stream (no `.npy` header).
pub fn unpickle(bytes: &[u8]) -> Result<Value, String> {
    Machine {
        data: bytes,
        pos: 0,
        stack: Vec::new(),
        memo: HashMap::new(),
    }
    .run()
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
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(fail("not an .npy file".into()));
    }
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        _ => return Err(fail("unknown .npy version".into())),
    };
    let header = bytes
        .get(start..start + len)
        .ok_or_else(|| fail("truncated .npy header".into()))?;
    let header = String::from_utf8_lossy(header);
    if !header.contains("'|O'") {
        return Err(fail(format!(
            "expected a pickled object array, found header {}",
            header.trim()
        )));
    }
    let value = unpickle(&bytes[start + len..]).map_err(fail)?;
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
