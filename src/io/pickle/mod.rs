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

mod calls;
mod machine;
pub mod numpy;
#[cfg(test)]
mod tests;

pub use machine::unpickle;
