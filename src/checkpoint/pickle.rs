//! A restricted, non-executing unpickler for what `torch.save` writes.
//!
//! The pickle virtual machine is interpreted over an explicit opcode table
//! (protocols 0 to 5, less the extension registry and out-of-band buffers).
//! Nothing is ever imported or called: `GLOBAL` / `STACK_GLOBAL` resolve to
//! a [`Global`], of which only a handful are understood (the tensor rebuild
//! functions, the storage classes, `collections.OrderedDict`). Calling any
//! other global (`REDUCE`, `NEWOBJ`, `INST`, `OBJ`) yields an
//! [`Object::Opaque`] that records the class name, its arguments and any
//! `BUILD` state as plain data; `os.system` and friends are just names.
//!
//! Objects live in an arena ([`Unpickled::get`]) and values refer to them by
//! index, so the memo shares objects the way Python's does (a dict filled
//! after it was memoised is seen filled through the memo), `BINGET` of a
//! large object copies nothing, and no structure is ever walked recursively
//! while parsing. Every resource is bounded by [`Limits`]: the work done is
//! linear in the input and so is the memory.

use std::collections::HashMap;

/// Resource bounds for one unpickling.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Largest pickle accepted, in bytes.
    pub max_input: usize,
    /// Most values on the stack at once.
    pub max_stack: usize,
    /// Most open `MARK`s at once (the nesting depth of a pickle).
    pub max_marks: usize,
    /// Most memo entries.
    pub max_memo: usize,
    /// Most objects created (strings, tuples, dicts, ...).
    pub max_objects: usize,
    /// Most values held inside containers, all containers together.
    pub max_items: usize,
    /// Most dimensions of a tensor.
    pub max_dims: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_input: 256 << 20,
            max_stack: 1 << 20,
            max_marks: 1 << 16,
            max_memo: 1 << 22,
            max_objects: 1 << 24,
            max_items: 1 << 25,
            max_dims: 64,
        }
    }
}

/// Index of an object in the arena of an [`Unpickled`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ObjId(u32);

/// A pickle value: a scalar, or a reference to an arena object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// `None`.
    None,
    /// `True` / `False`.
    Bool(bool),
    /// An integer that fits in 64 bits.
    Int(i64),
    /// A float.
    Float(f64),
    /// Anything else, held in the arena.
    Obj(ObjId),
}

/// Element types of the torch storage classes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ElemType {
    /// `FloatStorage`.
    F32,
    /// `HalfStorage`.
    F16,
    /// `BFloat16Storage`.
    BF16,
    /// `DoubleStorage`.
    F64,
    /// `LongStorage`.
    I64,
    /// `IntStorage`.
    I32,
    /// `ShortStorage`.
    I16,
    /// `CharStorage`.
    I8,
    /// `ByteStorage` and `UntypedStorage`.
    U8,
    /// `BoolStorage`.
    Bool,
}

impl ElemType {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            ElemType::F64 | ElemType::I64 => 8,
            ElemType::F32 | ElemType::I32 => 4,
            ElemType::F16 | ElemType::BF16 | ElemType::I16 => 2,
            ElemType::I8 | ElemType::U8 | ElemType::Bool => 1,
        }
    }

    /// Whether the engine can use tensors of this type as weights.
    pub fn is_float(self) -> bool {
        matches!(
            self,
            ElemType::F32 | ElemType::F16 | ElemType::BF16 | ElemType::F64
        )
    }

    /// The lower-case name used in listings (`f32`, `int64`, `bool`, ...).
    pub fn name(self) -> &'static str {
        match self {
            ElemType::F32 => "f32",
            ElemType::F16 => "f16",
            ElemType::BF16 => "bf16",
            ElemType::F64 => "f64",
            ElemType::I64 => "int64",
            ElemType::I32 => "int32",
            ElemType::I16 => "int16",
            ElemType::I8 => "int8",
            ElemType::U8 => "uint8",
            ElemType::Bool => "bool",
        }
    }

    fn from_storage_class(name: &str) -> Option<Self> {
        Some(match name {
            "FloatStorage" => ElemType::F32,
            "HalfStorage" => ElemType::F16,
            "BFloat16Storage" => ElemType::BF16,
            "DoubleStorage" => ElemType::F64,
            "LongStorage" => ElemType::I64,
            "IntStorage" => ElemType::I32,
            "ShortStorage" => ElemType::I16,
            "CharStorage" => ElemType::I8,
            "ByteStorage" | "UntypedStorage" => ElemType::U8,
            "BoolStorage" => ElemType::Bool,
            _ => return None,
        })
    }
}

/// A global the unpickler knows what to do with; every other is `Other`.
#[derive(Debug, Clone, PartialEq)]
pub enum Global {
    /// `torch._utils._rebuild_tensor_v2`.
    RebuildTensorV2,
    /// `torch._utils._rebuild_tensor` (older archives).
    RebuildTensor,
    /// `torch._utils._rebuild_parameter` / `_rebuild_parameter_with_state`.
    RebuildParameter,
    /// `collections.OrderedDict` (and `builtins.dict`).
    OrderedDict,
    /// A `torch.*Storage` class.
    StorageClass(ElemType),
    /// Anything else: a name, never imported.
    Other(String),
}

/// Longest module or attribute name kept in an opaque class name.
const MAX_GLOBAL_NAME: usize = 256;

fn clip(s: &str) -> &str {
    match s.char_indices().nth(MAX_GLOBAL_NAME) {
        Some((i, _)) => &s[..i],
        None => s,
    }
}

impl Global {
    fn resolve(module: &str, name: &str) -> Self {
        let (module, name) = (clip(module), clip(name));
        match (module, name) {
            ("torch._utils", "_rebuild_tensor_v2") => Global::RebuildTensorV2,
            ("torch._utils", "_rebuild_tensor") => Global::RebuildTensor,
            ("torch._utils", "_rebuild_parameter" | "_rebuild_parameter_with_state") => {
                Global::RebuildParameter
            }
            ("collections", "OrderedDict") | ("builtins" | "__builtin__", "dict") => {
                Global::OrderedDict
            }
            ("torch", class) | ("torch.storage", class) => {
                match ElemType::from_storage_class(class) {
                    Some(t) => Global::StorageClass(t),
                    None => Global::Other(format!("{module}.{name}")),
                }
            }
            _ => Global::Other(format!("{module}.{name}")),
        }
    }
}

/// A storage named by a persistent id `('storage', class, key, location, numel)`.
#[derive(Debug, Clone, PartialEq)]
pub struct StorageRef {
    /// Element type, from the storage class.
    pub elem: ElemType,
    /// The archive entry `data/<key>` holding the bytes.
    pub key: String,
    /// Number of elements the storage declares.
    pub numel: u64,
}

/// A tensor as `_rebuild_tensor_v2` describes it (no data yet).
#[derive(Debug, Clone, PartialEq)]
pub struct TensorMeta {
    /// The storage the tensor views.
    pub storage: StorageRef,
    /// Offset of element 0, in elements of the storage.
    pub offset: u64,
    /// Extent of each axis.
    pub shape: Vec<u64>,
    /// Step of each axis, in elements.
    pub stride: Vec<u64>,
}

/// An object built by calling something the unpickler does not run.
#[derive(Debug, Clone, PartialEq)]
pub struct Opaque {
    /// `module.name` of the class or function, or `<call>` when the callee
    /// was itself opaque.
    pub class: String,
    /// The arguments it would have been called with.
    pub args: Option<Value>,
    /// The last `BUILD` state applied to it (plain data).
    pub state: Option<Value>,
}

/// An arena object.
#[derive(Debug, Clone, PartialEq)]
pub enum Object {
    /// A `str` (or a protocol-0/2 byte string decoded as Latin-1).
    Str(String),
    /// `bytes` / `bytearray`.
    Bytes(Vec<u8>),
    /// An integer wider than 64 bits, little-endian two's complement.
    BigInt(Vec<u8>),
    /// A tuple.
    Tuple(Vec<Value>),
    /// A list.
    List(Vec<Value>),
    /// A dict or `OrderedDict`, in insertion order; a repeated key appears
    /// twice (readers take the last).
    Dict(Vec<(Value, Value)>),
    /// A set or frozenset.
    Set(Vec<Value>),
    /// A global name.
    Global(Global),
    /// A storage (from a persistent id).
    Storage(StorageRef),
    /// A tensor.
    Tensor(TensorMeta),
    /// Any other object.
    Opaque(Opaque),
}

/// What a pickle error is about.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PickleErrorKind {
    /// The input ended inside an opcode, or before `STOP`.
    #[error("unexpected end of pickle")]
    UnexpectedEof,
    /// A byte that is no pickle opcode.
    #[error("unknown opcode 0x{0:02x}")]
    UnknownOpcode(u8),
    /// A real opcode this reader refuses (extension registry, buffers).
    #[error("unsupported opcode {0}")]
    UnsupportedOpcode(&'static str),
    /// `PROTO` above 5.
    #[error("unsupported pickle protocol {0}")]
    UnsupportedProtocol(u8),
    /// An opcode needed more values than the stack holds.
    #[error("stack underflow")]
    StackUnderflow,
    /// An opcode needed a `MARK` and there is none.
    #[error("no mark on the stack")]
    NoMark,
    /// `GET` of a memo key never `PUT`.
    #[error("memo key {0} is not defined")]
    MemoMissing(u64),
    /// A resource bound of [`Limits`] was reached.
    #[error("limit exceeded: {0}")]
    LimitExceeded(&'static str),
    /// Operands of the wrong type or value.
    #[error("invalid value: {0}")]
    Invalid(String),
}

/// A pickle error at a byte offset of the pickle.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("pickle byte {offset}: {kind}")]
pub struct PickleError {
    /// Offset of the opcode that failed.
    pub offset: usize,
    /// What went wrong.
    pub kind: PickleErrorKind,
}

/// The result of unpickling: the root value and the arena it refers into.
#[derive(Debug, Clone)]
pub struct Unpickled {
    objects: Vec<Object>,
    root: Value,
}

impl Unpickled {
    /// The value `STOP` returned.
    pub fn root(&self) -> Value {
        self.root
    }

    /// The object `id` refers to (`None` for an id of another arena).
    pub fn get(&self, id: ObjId) -> Option<&Object> {
        self.objects.get(id.0 as usize)
    }

    /// The object behind `v`, if it is one.
    pub fn object(&self, v: Value) -> Option<&Object> {
        match v {
            Value::Obj(id) => self.get(id),
            _ => None,
        }
    }

    /// The string `v` holds, if it is a string.
    pub fn as_str(&self, v: Value) -> Option<&str> {
        match self.object(v)? {
            Object::Str(s) => Some(s),
            _ => None,
        }
    }

    /// The entries of `v` if it is a dict.
    pub fn as_dict(&self, v: Value) -> Option<&[(Value, Value)]> {
        match self.object(v)? {
            Object::Dict(d) => Some(d),
            _ => None,
        }
    }

    /// The value under the string key `key` of the dict `v` (the last one if
    /// the key repeats).
    pub fn dict_get(&self, v: Value, key: &str) -> Option<Value> {
        self.as_dict(v)?
            .iter()
            .rev()
            .find(|(k, _)| self.as_str(*k) == Some(key))
            .map(|(_, v)| *v)
    }

    /// Number of arena objects.
    pub fn object_count(&self) -> usize {
        self.objects.len()
    }

    /// Every arena object, in the order the pickle created them (so every
    /// global the pickle named, and every opaque object it built, is here
    /// whether or not the root still refers to it).
    pub fn objects(&self) -> &[Object] {
        &self.objects
    }
}

type PResult<T> = std::result::Result<T, PickleErrorKind>;

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    limits: Limits,
    stack: Vec<Value>,
    marks: Vec<usize>,
    memo: HashMap<u64, Value>,
    objects: Vec<Object>,
    items: usize,
}

/// Unpickles `data` under `limits`. Nothing in the pickle is executed.
pub fn unpickle(data: &[u8], limits: &Limits) -> Result<Unpickled, PickleError> {
    if data.len() > limits.max_input {
        return Err(PickleError {
            offset: 0,
            kind: PickleErrorKind::LimitExceeded("pickle size"),
        });
    }
    let mut m = Machine {
        data,
        pos: 0,
        limits: *limits,
        stack: Vec::new(),
        marks: Vec::new(),
        memo: HashMap::new(),
        objects: Vec::new(),
        items: 0,
    };
    loop {
        let at = m.pos;
        match m.step() {
            Ok(Some(root)) => {
                return Ok(Unpickled {
                    objects: m.objects,
                    root,
                })
            }
            Ok(None) => {}
            Err(kind) => return Err(PickleError { offset: at, kind }),
        }
    }
}

fn invalid<T>(msg: impl Into<String>) -> PResult<T> {
    Err(PickleErrorKind::Invalid(msg.into()))
}

impl<'a> Machine<'a> {
    fn take(&mut self, n: usize) -> PResult<&'a [u8]> {
        let end = self
            .pos
            .checked_add(n)
            .ok_or(PickleErrorKind::UnexpectedEof)?;
        let s = self
            .data
            .get(self.pos..end)
            .ok_or(PickleErrorKind::UnexpectedEof)?;
        self.pos = end;
        Ok(s)
    }

    fn u8(&mut self) -> PResult<u8> {
        Ok(self.take(1)?[0])
    }

    fn u16(&mut self) -> PResult<u16> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    fn u32(&mut self) -> PResult<u32> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self) -> PResult<u64> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }

    /// Length of a sized argument, which must fit in what is left.
    fn len_u64(&mut self, n: u64) -> PResult<usize> {
        let left = (self.data.len() - self.pos) as u64;
        if n > left {
            return Err(PickleErrorKind::UnexpectedEof);
        }
        Ok(n as usize)
    }

    fn line(&mut self) -> PResult<&'a [u8]> {
        let rest = &self.data[self.pos..];
        let nl = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or(PickleErrorKind::UnexpectedEof)?;
        self.pos += nl + 1;
        Ok(&rest[..nl])
    }

    fn line_str(&mut self) -> PResult<&'a str> {
        let l = self.line()?;
        std::str::from_utf8(l).or_else(|_| invalid("text argument is not UTF-8"))
    }

    fn push(&mut self, v: Value) -> PResult<()> {
        if self.stack.len() >= self.limits.max_stack {
            return Err(PickleErrorKind::LimitExceeded("stack depth"));
        }
        self.stack.push(v);
        Ok(())
    }

    fn pop(&mut self) -> PResult<Value> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return Err(PickleErrorKind::StackUnderflow);
        }
        self.stack.pop().ok_or(PickleErrorKind::StackUnderflow)
    }

    fn top(&mut self) -> PResult<Value> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return Err(PickleErrorKind::StackUnderflow);
        }
        self.stack
            .last()
            .copied()
            .ok_or(PickleErrorKind::StackUnderflow)
    }

    fn pop_mark(&mut self) -> PResult<Vec<Value>> {
        let mark = self.marks.pop().ok_or(PickleErrorKind::NoMark)?;
        Ok(self.stack.split_off(mark))
    }

    fn count_items(&mut self, n: usize) -> PResult<()> {
        self.items = self.items.saturating_add(n);
        if self.items > self.limits.max_items {
            return Err(PickleErrorKind::LimitExceeded("container items"));
        }
        Ok(())
    }

    fn alloc(&mut self, o: Object) -> PResult<Value> {
        if self.objects.len() >= self.limits.max_objects || self.objects.len() >= u32::MAX as usize
        {
            return Err(PickleErrorKind::LimitExceeded("objects"));
        }
        let n = match &o {
            Object::Tuple(v) | Object::List(v) | Object::Set(v) => v.len(),
            Object::Dict(d) => d.len() * 2,
            _ => 0,
        };
        self.count_items(n)?;
        self.objects.push(o);
        Ok(Value::Obj(ObjId((self.objects.len() - 1) as u32)))
    }

    fn push_obj(&mut self, o: Object) -> PResult<()> {
        let v = self.alloc(o)?;
        self.push(v)
    }

    fn obj(&self, v: Value) -> Option<&Object> {
        match v {
            Value::Obj(id) => self.objects.get(id.0 as usize),
            _ => None,
        }
    }

    fn obj_mut(&mut self, v: Value) -> Option<&mut Object> {
        match v {
            Value::Obj(id) => self.objects.get_mut(id.0 as usize),
            _ => None,
        }
    }

    fn put(&mut self, key: u64) -> PResult<()> {
        let v = self.top()?;
        if !self.memo.contains_key(&key) && self.memo.len() >= self.limits.max_memo {
            return Err(PickleErrorKind::LimitExceeded("memo entries"));
        }
        self.memo.insert(key, v);
        Ok(())
    }

    fn get(&mut self, key: u64) -> PResult<()> {
        let v = *self
            .memo
            .get(&key)
            .ok_or(PickleErrorKind::MemoMissing(key))?;
        self.push(v)
    }

    fn str_obj(&mut self, bytes: &[u8]) -> PResult<()> {
        let s = std::str::from_utf8(bytes).or_else(|_| invalid("string is not UTF-8"))?;
        self.push_obj(Object::Str(s.to_owned()))
    }

    /// Appends `vals` to the list / set (or drops them for an opaque object).
    fn extend(&mut self, target: Value, vals: Vec<Value>) -> PResult<()> {
        self.count_items(vals.len())?;
        match self.obj_mut(target) {
            Some(Object::List(l)) | Some(Object::Set(l)) => {
                l.extend(vals);
                Ok(())
            }
            Some(Object::Opaque(_)) => Ok(()),
            _ => invalid("APPEND / ADDITEMS on a value that is not a list or set"),
        }
    }

    fn set_items(&mut self, target: Value, vals: Vec<Value>) -> PResult<()> {
        if !vals.len().is_multiple_of(2) {
            return invalid("SETITEMS with an odd number of values");
        }
        self.count_items(vals.len())?;
        match self.obj_mut(target) {
            Some(Object::Dict(d)) => {
                d.extend(vals.chunks_exact(2).map(|kv| (kv[0], kv[1])));
                Ok(())
            }
            Some(Object::Opaque(_)) => Ok(()),
            _ => invalid("SETITEM on a value that is not a dict"),
        }
    }

    fn global(&mut self, module: &str, name: &str) -> PResult<()> {
        self.push_obj(Object::Global(Global::resolve(module, name)))
    }

    fn int_of(&self, v: Value, what: &str) -> PResult<u64> {
        match v {
            Value::Int(i) if i >= 0 => Ok(i as u64),
            Value::Bool(b) => Ok(b as u64),
            _ => invalid(format!("{what} is not a non-negative integer")),
        }
    }

    fn int_tuple(&self, v: Value, what: &str) -> PResult<Vec<u64>> {
        match self.obj(v) {
            Some(Object::Tuple(t)) | Some(Object::List(t)) => {
                if t.len() > self.limits.max_dims {
                    return Err(PickleErrorKind::LimitExceeded("tensor dimensions"));
                }
                t.iter().map(|&x| self.int_of(x, what)).collect()
            }
            _ => invalid(format!("{what} is not a tuple")),
        }
    }

    fn tuple_args(&self, args: Value) -> PResult<Vec<Value>> {
        match self.obj(args) {
            Some(Object::Tuple(t)) => Ok(t.clone()),
            _ => invalid("call arguments are not a tuple"),
        }
    }

    fn rebuild_tensor(&mut self, args: Value) -> PResult<Value> {
        let a = self.tuple_args(args)?;
        if a.len() < 4 {
            return invalid("_rebuild_tensor needs (storage, offset, size, stride)");
        }
        let storage = match self.obj(a[0]) {
            Some(Object::Storage(s)) => s.clone(),
            _ => return invalid("_rebuild_tensor: first argument is not a storage"),
        };
        let offset = self.int_of(a[1], "storage offset")?;
        let shape = self.int_tuple(a[2], "tensor size")?;
        let stride = self.int_tuple(a[3], "tensor stride")?;
        if shape.len() != stride.len() {
            return invalid(format!(
                "tensor size has {} dimensions, stride {}",
                shape.len(),
                stride.len()
            ));
        }
        self.alloc(Object::Tensor(TensorMeta {
            storage,
            offset,
            shape,
            stride,
        }))
    }

    /// `callable(*args)` for the callables understood; opaque otherwise.
    fn call(&mut self, callable: Value, args: Value) -> PResult<Value> {
        let global = match self.obj(callable) {
            Some(Object::Global(g)) => g.clone(),
            Some(Object::Opaque(_)) => {
                return self.alloc(Object::Opaque(Opaque {
                    class: "<call>".into(),
                    args: Some(args),
                    state: None,
                }))
            }
            _ => return invalid("REDUCE on a value that is not a global"),
        };
        match global {
            Global::RebuildTensorV2 | Global::RebuildTensor => self.rebuild_tensor(args),
            Global::RebuildParameter => {
                let a = self.tuple_args(args)?;
                match a.first() {
                    Some(&t) if matches!(self.obj(t), Some(Object::Tensor(_))) => Ok(t),
                    _ => invalid("_rebuild_parameter: first argument is not a tensor"),
                }
            }
            Global::OrderedDict => {
                let a = self.tuple_args(args)?;
                let mut entries = Vec::new();
                if let Some(&init) = a.first() {
                    // OrderedDict([(k, v), ...]) or dict({...}).
                    match self.obj(init) {
                        Some(Object::List(l)) | Some(Object::Tuple(l)) => {
                            for &pair in l {
                                match self.obj(pair) {
                                    Some(Object::Tuple(kv)) if kv.len() == 2 => {
                                        entries.push((kv[0], kv[1]))
                                    }
                                    _ => return invalid("OrderedDict item is not a pair"),
                                }
                            }
                        }
                        Some(Object::Dict(d)) => entries.extend_from_slice(d),
                        _ => return invalid("OrderedDict argument is not a list of pairs"),
                    }
                }
                self.alloc(Object::Dict(entries))
            }
            Global::StorageClass(_) => invalid("storage classes are not called"),
            Global::Other(class) => self.alloc(Object::Opaque(Opaque {
                class,
                args: Some(args),
                state: None,
            })),
        }
    }

    fn new_object(&mut self, cls: Value, args: Option<Value>) -> PResult<Value> {
        let class = match self.obj(cls) {
            Some(Object::Global(Global::Other(c))) => c.clone(),
            Some(Object::Global(Global::OrderedDict)) => {
                return self.alloc(Object::Dict(Vec::new()))
            }
            Some(Object::Global(_)) | Some(Object::Opaque(_)) => "<new>".to_string(),
            _ => return invalid("NEWOBJ on a value that is not a class"),
        };
        self.alloc(Object::Opaque(Opaque {
            class,
            args,
            state: None,
        }))
    }

    fn persistent_load(&mut self, pid: Value) -> PResult<Value> {
        let fields = match self.obj(pid) {
            Some(Object::Tuple(t)) => t.clone(),
            _ => {
                return self.alloc(Object::Opaque(Opaque {
                    class: "<persistent id>".into(),
                    args: Some(pid),
                    state: None,
                }))
            }
        };
        let is_storage = fields
            .first()
            .and_then(|&v| match self.obj(v) {
                Some(Object::Str(s)) => Some(s == "storage"),
                _ => None,
            })
            .unwrap_or(false);
        if !is_storage {
            return self.alloc(Object::Opaque(Opaque {
                class: "<persistent id>".into(),
                args: Some(pid),
                state: None,
            }));
        }
        if fields.len() != 5 {
            return invalid(
                "storage persistent id is not (\"storage\", class, key, location, numel)",
            );
        }
        let elem = match self.obj(fields[1]) {
            Some(Object::Global(Global::StorageClass(t))) => *t,
            Some(Object::Global(Global::Other(c))) => {
                return invalid(format!("unsupported storage class {c}"))
            }
            _ => return invalid("storage persistent id: class is not a storage class"),
        };
        let key = match self.obj(fields[2]) {
            Some(Object::Str(s)) => s.clone(),
            _ => return invalid("storage persistent id: key is not a string"),
        };
        let numel = self.int_of(fields[4], "storage size")?;
        self.alloc(Object::Storage(StorageRef { elem, key, numel }))
    }

    fn int_from_le(&mut self, bytes: &[u8]) -> PResult<()> {
        if bytes.is_empty() {
            return self.push(Value::Int(0));
        }
        if bytes.len() <= 8 {
            let neg = bytes[bytes.len() - 1] & 0x80 != 0;
            let mut a = [if neg { 0xff } else { 0 }; 8];
            a[..bytes.len()].copy_from_slice(bytes);
            return self.push(Value::Int(i64::from_le_bytes(a)));
        }
        self.push_obj(Object::BigInt(bytes.to_vec()))
    }

    fn text_int(&mut self, line: &str) -> PResult<()> {
        let t = line.trim().trim_end_matches('L');
        match t {
            "01" => return self.push(Value::Bool(true)),
            "00" => return self.push(Value::Bool(false)),
            _ => {}
        }
        match t.parse::<i64>() {
            Ok(i) => self.push(Value::Int(i)),
            Err(_)
                if !t.is_empty()
                    && t.trim_start_matches('-')
                        .bytes()
                        .all(|b| b.is_ascii_digit()) =>
            {
                self.push_obj(Object::BigInt(Vec::new()))
            }
            Err(_) => invalid(format!("bad integer literal {t:?}")),
        }
    }

    /// One opcode; `Some(root)` at `STOP`.
    fn step(&mut self) -> PResult<Option<Value>> {
        let op = self.u8()?;
        match op {
            // --- framing and protocol
            0x80 => {
                let p = self.u8()?;
                if p > 5 {
                    return Err(PickleErrorKind::UnsupportedProtocol(p));
                }
            }
            0x95 => {
                // FRAME: a length hint only; must fit in the input.
                let n = self.u64()?;
                self.len_u64(n)?;
            }
            b'.' => {
                let v = self.pop()?;
                return Ok(Some(v));
            }
            // --- stack manipulation
            b'(' => {
                if self.marks.len() >= self.limits.max_marks {
                    return Err(PickleErrorKind::LimitExceeded("nesting depth (marks)"));
                }
                self.marks.push(self.stack.len());
            }
            b'0' => {
                self.pop()?;
            }
            b'1' => {
                self.pop_mark()?;
            }
            b'2' => {
                let v = self.top()?;
                self.push(v)?;
            }
            // --- constants
            b'N' => self.push(Value::None)?,
            0x88 => self.push(Value::Bool(true))?,
            0x89 => self.push(Value::Bool(false))?,
            // --- integers
            b'J' => {
                let v = self.u32()? as i32;
                self.push(Value::Int(v as i64))?;
            }
            b'K' => {
                let v = self.u8()?;
                self.push(Value::Int(v as i64))?;
            }
            b'M' => {
                let v = self.u16()?;
                self.push(Value::Int(v as i64))?;
            }
            b'I' | b'L' => {
                let l = self.line_str()?;
                self.text_int(l)?;
            }
            0x8a => {
                let n = self.u8()? as u64;
                let n = self.len_u64(n)?;
                let b = self.take(n)?;
                self.int_from_le(b)?;
            }
            0x8b => {
                let n = self.u32()? as i32;
                if n < 0 {
                    return invalid("LONG4 with a negative length");
                }
                let n = self.len_u64(n as u64)?;
                let b = self.take(n)?;
                self.int_from_le(b)?;
            }
            // --- floats
            b'F' => {
                let l = self.line_str()?;
                let f = l
                    .trim()
                    .parse::<f64>()
                    .or_else(|_| invalid(format!("bad float literal {l:?}")))?;
                self.push(Value::Float(f))?;
            }
            b'G' => {
                let b = self.take(8)?;
                let mut a = [0u8; 8];
                a.copy_from_slice(b);
                self.push(Value::Float(f64::from_be_bytes(a)))?;
            }
            // --- strings and bytes
            b'X' => {
                let n = self.u32()? as u64;
                let n = self.len_u64(n)?;
                let b = self.take(n)?;
                self.str_obj(b)?;
            }
            0x8c => {
                let n = self.u8()? as u64;
                let n = self.len_u64(n)?;
                let b = self.take(n)?;
                self.str_obj(b)?;
            }
            0x8d => {
                let n = self.u64()?;
                let n = self.len_u64(n)?;
                let b = self.take(n)?;
                self.str_obj(b)?;
            }
            b'V' => {
                // Raw-unicode-escape text; kept as written.
                let l = self.line()?;
                self.push_obj(Object::Str(String::from_utf8_lossy(l).into_owned()))?;
            }
            b'S' => {
                let l = self.line()?;
                let inner = match l {
                    [q, mid @ .., q2] if (*q == b'\'' || *q == b'"') && q == q2 => mid,
                    _ => return invalid("STRING argument is not quoted"),
                };
                self.push_obj(Object::Str(inner.iter().map(|&b| b as char).collect()))?;
            }
            b'T' | b'U' => {
                // BINSTRING / SHORT_BINSTRING: Python 2 str, read as Latin-1.
                let n = if op == b'T' {
                    let n = self.u32()? as i32;
                    if n < 0 {
                        return invalid("BINSTRING with a negative length");
                    }
                    n as u64
                } else {
                    self.u8()? as u64
                };
                let n = self.len_u64(n)?;
                let b = self.take(n)?;
                self.push_obj(Object::Str(b.iter().map(|&b| b as char).collect()))?;
            }
            b'B' | b'C' | 0x8e | 0x96 => {
                let n = match op {
                    b'B' => self.u32()? as u64,
                    b'C' => self.u8()? as u64,
                    _ => self.u64()?,
                };
                let n = self.len_u64(n)?;
                let b = self.take(n)?;
                self.push_obj(Object::Bytes(b.to_vec()))?;
            }
            // --- tuples, lists, dicts, sets
            b')' => self.push_obj(Object::Tuple(Vec::new()))?,
            b't' => {
                let items = self.pop_mark()?;
                self.push_obj(Object::Tuple(items))?;
            }
            0x85..=0x87 => {
                let n = (op - 0x84) as usize;
                let mut items = Vec::with_capacity(n);
                for _ in 0..n {
                    items.push(self.pop()?);
                }
                items.reverse();
                self.push_obj(Object::Tuple(items))?;
            }
            b']' => self.push_obj(Object::List(Vec::new()))?,
            b'l' => {
                let items = self.pop_mark()?;
                self.push_obj(Object::List(items))?;
            }
            b'a' => {
                let v = self.pop()?;
                let target = self.top()?;
                self.extend(target, vec![v])?;
            }
            b'e' => {
                let items = self.pop_mark()?;
                let target = self.top()?;
                self.extend(target, items)?;
            }
            b'}' => self.push_obj(Object::Dict(Vec::new()))?,
            b'd' => {
                let items = self.pop_mark()?;
                if items.len() % 2 != 0 {
                    return invalid("DICT with an odd number of values");
                }
                let d = items.chunks_exact(2).map(|kv| (kv[0], kv[1])).collect();
                self.push_obj(Object::Dict(d))?;
            }
            b's' => {
                let v = self.pop()?;
                let k = self.pop()?;
                let target = self.top()?;
                self.set_items(target, vec![k, v])?;
            }
            b'u' => {
                let items = self.pop_mark()?;
                let target = self.top()?;
                self.set_items(target, items)?;
            }
            0x8f => self.push_obj(Object::Set(Vec::new()))?,
            0x90 => {
                let items = self.pop_mark()?;
                let target = self.top()?;
                self.extend(target, items)?;
            }
            0x91 => {
                let items = self.pop_mark()?;
                self.push_obj(Object::Set(items))?;
            }
            // --- memo
            b'g' => {
                let l = self.line_str()?;
                let k = l
                    .trim()
                    .parse::<u64>()
                    .or_else(|_| invalid("bad GET key"))?;
                self.get(k)?;
            }
            b'h' => {
                let k = self.u8()? as u64;
                self.get(k)?;
            }
            b'j' => {
                let k = self.u32()? as u64;
                self.get(k)?;
            }
            b'p' => {
                let l = self.line_str()?;
                let k = l
                    .trim()
                    .parse::<u64>()
                    .or_else(|_| invalid("bad PUT key"))?;
                self.put(k)?;
            }
            b'q' => {
                let k = self.u8()? as u64;
                self.put(k)?;
            }
            b'r' => {
                let k = self.u32()? as u64;
                self.put(k)?;
            }
            0x94 => {
                let k = self.memo.len() as u64;
                self.put(k)?;
            }
            // --- globals and calls (never executed)
            b'c' => {
                let module = self.line_str()?;
                let name = self.line_str()?;
                self.global(module, name)?;
            }
            0x93 => {
                let name = self.pop()?;
                let module = self.pop()?;
                let (Some(Object::Str(m)), Some(Object::Str(n))) =
                    (self.obj(module), self.obj(name))
                else {
                    return invalid("STACK_GLOBAL operands are not strings");
                };
                let (m, n) = (m.clone(), n.clone());
                self.global(&m, &n)?;
            }
            b'R' => {
                let args = self.pop()?;
                let callable = self.pop()?;
                let v = self.call(callable, args)?;
                self.push(v)?;
            }
            0x81 => {
                let args = self.pop()?;
                let cls = self.pop()?;
                let v = self.new_object(cls, Some(args))?;
                self.push(v)?;
            }
            0x92 => {
                let _kwargs = self.pop()?;
                let args = self.pop()?;
                let cls = self.pop()?;
                let v = self.new_object(cls, Some(args))?;
                self.push(v)?;
            }
            b'i' => {
                let module = self.line_str()?;
                let name = self.line_str()?;
                let args = self.pop_mark()?;
                let args = self.alloc(Object::Tuple(args))?;
                let v = self.alloc(Object::Opaque(Opaque {
                    class: format!("{module}.{name}"),
                    args: Some(args),
                    state: None,
                }))?;
                self.push(v)?;
            }
            b'o' => {
                let mut items = self.pop_mark()?;
                if items.is_empty() {
                    return Err(PickleErrorKind::StackUnderflow);
                }
                let cls = items.remove(0);
                let args = self.alloc(Object::Tuple(items))?;
                let v = self.new_object(cls, Some(args))?;
                self.push(v)?;
            }
            b'b' => {
                let state = self.pop()?;
                let target = self.top()?;
                match self.obj_mut(target) {
                    Some(Object::Opaque(o)) => o.state = Some(state),
                    // OrderedDict `_metadata`, tensor hooks: not needed.
                    Some(Object::Dict(_)) | Some(Object::Tensor(_)) | Some(Object::List(_)) => {}
                    _ => return invalid("BUILD on a value that takes no state"),
                }
            }
            // --- persistent ids
            b'Q' => {
                let pid = self.pop()?;
                let v = self.persistent_load(pid)?;
                self.push(v)?;
            }
            b'P' => {
                let l = self.line()?;
                let pid = self.alloc(Object::Str(String::from_utf8_lossy(l).into_owned()))?;
                let v = self.persistent_load(pid)?;
                self.push(v)?;
            }
            // --- refused
            0x82..=0x84 => {
                return Err(PickleErrorKind::UnsupportedOpcode(
                    "EXT (extension registry)",
                ))
            }
            0x97 => return Err(PickleErrorKind::UnsupportedOpcode("NEXT_BUFFER")),
            0x98 => return Err(PickleErrorKind::UnsupportedOpcode("READONLY_BUFFER")),
            other => return Err(PickleErrorKind::UnknownOpcode(other)),
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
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
}
