//! PyTorch checkpoints as files: `torch.save` zip archives (`.pth`, `.pt`,
//! `.ckpt`) read without Python.
//!
//! * `archive`: archive entries, storages, strides, byte order;
//! * the pickle is read by the restricted unpickler of [`super::pickle`].
//!
//! Three containers are recognised ([`Layout`]): a bare state dict, a
//! Lightning checkpoint (`state_dict`, names prefixed `model.`), and a dict
//! with `model` (CoTracker). What the tensors mean (configuration, weight
//! store) is [`crate::checkpoint`]'s business.

#[cfg(feature = "torch")]
mod archive;

use std::path::PathBuf;
#[cfg(feature = "torch")]
use std::sync::Arc;

use super::pickle::{self, ElemType, PickleError};
#[cfg(feature = "torch")]
use super::pickle::{Object, Unpickled, Value};
#[cfg(feature = "torch")]
use super::Mapped;

/// Everything that can be wrong with a checkpoint file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A raw pickle (pre-1.6 `torch.save` without `_use_new_zipfile_serialization`).
    #[error("legacy (non-zip) torch.save format; re-save it with torch >= 1.6")]
    LegacyFormat,
    /// Neither a zip archive nor a safetensors file.
    #[error("not a torch.save zip archive")]
    NotAnArchive,
    /// The zip structure is broken (truncated, bad headers, bad sizes).
    #[error("zip: {0}")]
    Zip(String),
    /// An entry's data does not match its CRC-32.
    #[error("zip: CRC-32 mismatch in `{entry}`")]
    Crc {
        /// The entry.
        entry: String,
    },
    /// A required archive entry is absent.
    #[error("archive entry `{0}` is missing")]
    MissingEntry(String),
    /// The pickle is malformed or exceeds a limit.
    #[error("data.pkl: {0}")]
    Pickle(#[from] PickleError),
    /// A declared size exceeds a limit.
    #[error("{what} of {size} bytes exceeds the limit of {limit}")]
    TooLarge {
        /// What was too large.
        what: &'static str,
        /// Its declared size.
        size: u64,
        /// The bound.
        limit: u64,
    },
    /// A storage's declared element count disagrees with its entry's size.
    #[error("storage `{key}` declares {declared} elements of {elem_size} bytes, its entry holds {actual} bytes")]
    StorageSize {
        /// The storage key.
        key: String,
        /// Elements declared by the persistent id.
        declared: u64,
        /// Bytes per element.
        elem_size: u64,
        /// Bytes in the entry.
        actual: u64,
    },
    /// A tensor's offset, shape and stride reach past its storage.
    #[error("tensor `{name}` needs {needed} storage elements, the storage has {available}")]
    OutOfStorage {
        /// The tensor.
        name: String,
        /// Elements the view reaches (u64::MAX when the arithmetic overflows).
        needed: u64,
        /// Elements in the storage.
        available: u64,
    },
    /// The checkpoint holds no state dict this reader recognises.
    #[error("layout: {0}")]
    Layout(String),
    /// Anything else that is inconsistent.
    #[error("{0}")]
    Invalid(String),
}

/// How many non-tensor state-dict entries are listed by name.
pub const MAX_SKIPPED_LISTED: usize = 10_000;

/// The key object's id, for [`TorchCheckpoint::parse`]'s index.
#[cfg(feature = "torch")]
fn k_id(v: Value) -> Option<pickle::ObjId> {
    match v {
        Value::Obj(id) => Some(id),
        _ => None,
    }
}

/// Resource bounds for reading one checkpoint.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Bounds of the unpickler (its `max_input` bounds `data.pkl`).
    pub pickle: pickle::Limits,
    /// Most entries in the archive.
    pub max_entries: usize,
    /// Largest storage entry, in bytes (also bounds what is inflated).
    pub max_entry_bytes: u64,
    /// Most bytes copied to make non-contiguous tensors contiguous, in all.
    pub max_gather_bytes: u64,
    /// Longest tensor name.
    pub max_name_len: usize,
    /// Bytes of all state-dict tensors together, at most this many times
    /// the archive's bytes (stored plus inflated) plus `max_gather_bytes`
    /// (views of one storage under many names).
    pub max_view_factor: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            pickle: pickle::Limits::default(),
            max_entries: 1 << 20,
            max_entry_bytes: 16 << 30,
            max_gather_bytes: 4 << 30,
            max_name_len: 4096,
            max_view_factor: 4,
        }
    }
}

/// Where the state dict was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// The pickle is the state dict (`torch.save(model.state_dict())`).
    Bare,
    /// A Lightning checkpoint: `state_dict`, with the leading `model.` stripped.
    LightningStateDict,
    /// A dict with the state dict under `model` (CoTracker releases).
    ModelKey,
}

impl Layout {
    /// A short description for listings.
    pub fn describe(self) -> &'static str {
        match self {
            Layout::Bare => "bare state dict",
            Layout::LightningStateDict => {
                "Lightning checkpoint (state_dict, `model.` prefix stripped)"
            }
            Layout::ModelKey => "dict with `model` (CoTracker)",
        }
    }
}

/// One tensor of the state dict.
#[derive(Debug, Clone)]
pub struct CheckpointTensor {
    /// State-dict name (prefix stripped).
    pub name: String,
    /// Element type.
    pub elem: ElemType,
    /// Extent of each axis.
    pub shape: Vec<usize>,
    #[cfg(feature = "torch")]
    data: archive::TensorBytes,
}

/// A parsed checkpoint: the state dict's tensors (not yet converted) and
/// what else was found.
pub struct TorchCheckpoint {
    /// The memory map the in-place tensors point into.
    #[cfg(feature = "torch")]
    map: Option<Arc<Mapped>>,
    archive: String,
    little_endian: bool,
    layout: Layout,
    tensors: Vec<CheckpointTensor>,
    skipped: Vec<(String, String)>,
    skipped_more: usize,
    hparams: Option<serde_json::Value>,
}

impl std::fmt::Debug for TorchCheckpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TorchCheckpoint")
            .field("layout", &self.layout)
            .field("tensors", &self.tensors.len())
            .field("skipped", &self.skipped.len())
            .finish()
    }
}

/// Describes a pickle value in a few words (for skipped entries).
#[cfg(feature = "torch")]
fn kind_of(u: &Unpickled, v: Value) -> String {
    match v {
        Value::None => "None".into(),
        Value::Bool(_) => "bool".into(),
        Value::Int(_) => "int".into(),
        Value::Float(_) => "float".into(),
        Value::Obj(id) => match u.get(id) {
            None => "?".into(),
            Some(Object::Str(_)) => "str".into(),
            Some(Object::Bytes(_)) => "bytes".into(),
            Some(Object::BigInt(_)) => "int".into(),
            Some(Object::Tuple(_)) => "tuple".into(),
            Some(Object::List(_)) => "list".into(),
            Some(Object::Dict(_)) => "dict".into(),
            Some(Object::Set(_)) => "set".into(),
            Some(Object::Global(_)) => "global".into(),
            Some(Object::Storage(_)) => "storage".into(),
            Some(Object::Tensor(_)) => "tensor".into(),
            Some(Object::Opaque(o)) => format!("opaque {}", o.class),
        },
    }
}

/// Plain data of a pickle value as JSON, reading OmegaConf containers and
/// nodes through their `BUILD` state. `budget` bounds the nodes visited
/// (shared references are expanded), `depth` the nesting.
#[cfg(feature = "torch")]
fn to_json(u: &Unpickled, v: Value, depth: usize, budget: &mut usize) -> serde_json::Value {
    use serde_json::Value as J;
    if depth == 0 || *budget == 0 {
        return J::Null;
    }
    *budget -= 1;
    match v {
        Value::None => J::Null,
        Value::Bool(b) => J::Bool(b),
        Value::Int(i) => J::from(i),
        Value::Float(f) => serde_json::Number::from_f64(f).map_or(J::Null, J::Number),
        Value::Obj(id) => match u.get(id) {
            None => J::Null,
            Some(Object::Str(s)) => {
                // Strings cost their length: shared references to a long
                // string must not multiply memory.
                if s.len() > *budget {
                    return J::Null;
                }
                *budget -= s.len();
                J::String(s.clone())
            }
            Some(Object::Tuple(items) | Object::List(items)) => J::Array(
                items
                    .iter()
                    .map(|&x| to_json(u, x, depth - 1, budget))
                    .collect(),
            ),
            Some(Object::Dict(entries)) => {
                let mut m = serde_json::Map::new();
                for &(k, x) in entries {
                    let key = match k {
                        Value::Int(i) => i.to_string(),
                        _ => match u.as_str(k) {
                            Some(s) => s.to_string(),
                            None => continue,
                        },
                    };
                    m.insert(key, to_json(u, x, depth - 1, budget));
                }
                J::Object(m)
            }
            Some(Object::Opaque(o)) if o.class.starts_with("omegaconf.") => {
                let Some(state) = o.state else { return J::Null };
                // Containers keep their items in `_content`, nodes in `_val`;
                // some pickles wrap the state dict in a (dict, slots) pair.
                let state = match u.object(state) {
                    Some(Object::Tuple(t)) if !t.is_empty() => t[0],
                    _ => state,
                };
                let inner = u
                    .dict_get(state, "_content")
                    .or_else(|| u.dict_get(state, "_val"));
                match inner {
                    Some(x) => to_json(u, x, depth - 1, budget),
                    None => J::Null,
                }
            }
            _ => J::Null,
        },
    }
}

#[cfg(feature = "torch")]
impl TorchCheckpoint {
    /// Parses the archive in `bytes`. With `map`, `bytes` is that map and
    /// stored tensors stay in place; otherwise every tensor is copied out.
    fn parse(
        bytes: &[u8],
        map: Option<Arc<Mapped>>,
        limits: &Limits,
    ) -> Result<Self, CheckpointError> {
        let mut zip = archive::TorchZip::open(bytes, *limits, map.is_some())?;
        let pkl = zip.pickle()?;
        let u = pickle::unpickle(&pkl, &limits.pickle)?;
        let root = u.root();
        if u.as_dict(root).is_none() {
            return Err(CheckpointError::Layout(format!(
                "the pickled object is a {}, not a dict",
                kind_of(&u, root)
            )));
        }
        let (layout, sd) = match (u.dict_get(root, "state_dict"), u.dict_get(root, "model")) {
            (Some(sd), _) if u.as_dict(sd).is_some() => (Layout::LightningStateDict, sd),
            (_, Some(sd)) if u.as_dict(sd).is_some() => (Layout::ModelKey, sd),
            _ => (Layout::Bare, root),
        };
        let hparams = u.dict_get(root, "hyper_parameters").map(|h| {
            let mut budget = 1 << 20;
            to_json(&u, h, 32, &mut budget)
        });
        let mut tensors: Vec<CheckpointTensor> = Vec::new();
        // Tensor index by name, and by key object (a memoised key repeated
        // is found without hashing its text again).
        let mut index = std::collections::HashMap::new();
        let mut by_key = std::collections::HashMap::new();
        let mut skipped = Vec::new();
        let mut skipped_more = 0usize;
        let mut total_bytes = 0u64;
        for &(k, v) in u.as_dict(sd).unwrap_or(&[]) {
            let mut skip = |name: &dyn Fn() -> String| {
                if skipped.len() < MAX_SKIPPED_LISTED {
                    skipped.push((name(), kind_of(&u, v)));
                } else {
                    skipped_more += 1;
                }
            };
            let Some(name) = u.as_str(k) else {
                skip(&|| format!("<{} key>", kind_of(&u, k)));
                continue;
            };
            if name.len() > limits.max_name_len {
                return Err(CheckpointError::TooLarge {
                    what: "tensor name",
                    size: name.len() as u64,
                    limit: limits.max_name_len as u64,
                });
            }
            let name = match layout {
                Layout::LightningStateDict => name.strip_prefix("model.").unwrap_or(name),
                _ => name,
            };
            let Some(Object::Tensor(meta)) = u.object(v) else {
                skip(&|| name.to_string());
                continue;
            };
            let data = zip.tensor(name, meta)?;
            // Views of one storage under many names would multiply what the
            // weight store converts: bound the total against the archive.
            total_bytes = total_bytes.saturating_add(data.len() as u64);
            let max_total = limits
                .max_view_factor
                .saturating_mul(bytes.len() as u64 + zip.inflated())
                .saturating_add(limits.max_gather_bytes);
            if total_bytes > max_total {
                return Err(CheckpointError::TooLarge {
                    what: "tensor data (views of shared storages)",
                    size: total_bytes,
                    limit: max_total,
                });
            }
            let elem = meta.storage.elem;
            // Each extent is at most the storage's element count or the
            // gather limit, both of which fit in memory.
            let shape: Vec<usize> = meta.shape.iter().map(|&d| d as usize).collect();
            let slot = match by_key.get(&k_id(k)) {
                Some(&i) => Some(i),
                None => index.get(name).copied(),
            };
            let i = match slot {
                Some(i) => {
                    let t: &mut CheckpointTensor = &mut tensors[i];
                    (t.elem, t.shape, t.data) = (elem, shape, data);
                    i
                }
                None => {
                    index.insert(name.to_string(), tensors.len());
                    tensors.push(CheckpointTensor {
                        name: name.to_string(),
                        elem,
                        shape,
                        data,
                    });
                    tensors.len() - 1
                }
            };
            by_key.insert(k_id(k), i);
        }
        if tensors.is_empty() {
            return Err(CheckpointError::Layout(format!(
                "no tensors in the {} ({} other entries)",
                layout.describe(),
                skipped.len()
            )));
        }
        Ok(Self {
            map,
            archive: zip.prefix().to_string(),
            little_endian: zip.little_endian(),
            layout,
            tensors,
            skipped,
            skipped_more,
            hparams,
        })
    }

    /// Reads a checkpoint held in memory (every tensor is copied).
    pub fn from_bytes(bytes: &[u8], limits: &Limits) -> Result<Self, CheckpointError> {
        Self::parse(bytes, None, limits)
    }

    /// Memory-maps and reads the checkpoint at `path`; f32 tensors of stored
    /// entries stay in the map.
    #[cfg(feature = "mmap")]
    pub fn open(path: &std::path::Path, limits: &Limits) -> Result<Self, CheckpointError> {
        let map = super::mmap::map_file(path).map_err(|source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let map = Arc::new(map);
        Self::parse(&map, Some(map.clone()), limits)
    }

    /// The raw little-endian bytes of `t`.
    pub fn bytes<'a>(&'a self, t: &'a CheckpointTensor) -> &'a [u8] {
        match &t.data {
            archive::TensorBytes::Owned(v) => v,
            archive::TensorBytes::Shared { buf, start, len } => &buf[*start..*start + *len],
            archive::TensorBytes::InPlace { start, len } => {
                // In-place data only exists with a map (see `parse`), whose
                // bounds were checked against these offsets.
                match self.map.as_deref() {
                    Some(m) => &m[*start..*start + *len],
                    None => &[],
                }
            }
        }
    }

    /// The memory map and the byte offset of `t` in it, when `t` is read in
    /// place from the map.
    pub fn in_place(&self, t: &CheckpointTensor) -> Option<(&Arc<Mapped>, usize)> {
        match (&t.data, &self.map) {
            (archive::TensorBytes::InPlace { start, .. }, Some(map)) => Some((map, *start)),
            _ => None,
        }
    }

    /// Whether `t` is read in place from the memory map.
    pub fn is_in_place(&self, t: &CheckpointTensor) -> bool {
        matches!(t.data, archive::TensorBytes::InPlace { .. }) && self.map.is_some()
    }
}

impl TorchCheckpoint {
    /// The archive's top folder (`archive` for plain `torch.save`).
    pub fn archive_name(&self) -> &str {
        &self.archive
    }

    /// Whether the storages were little-endian (big-endian ones are swapped).
    pub fn little_endian(&self) -> bool {
        self.little_endian
    }

    /// Where the state dict was found.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Every tensor of the state dict, in file order.
    pub fn tensors(&self) -> &[CheckpointTensor] {
        &self.tensors
    }

    /// The floating-point tensors (the weights).
    pub fn weights(&self) -> impl Iterator<Item = &CheckpointTensor> {
        self.tensors.iter().filter(|t| t.elem.is_float())
    }

    /// State-dict entries that are not tensors: (name, what they are), the
    /// first [`MAX_SKIPPED_LISTED`] of them.
    pub fn skipped(&self) -> &[(String, String)] {
        &self.skipped
    }

    /// How many more non-tensor entries there were than [`Self::skipped`] lists.
    pub fn skipped_unlisted(&self) -> usize {
        self.skipped_more
    }

    /// Lightning's `hyper_parameters` as plain JSON, if present.
    pub fn hyper_parameters(&self) -> Option<&serde_json::Value> {
        self.hparams.as_ref()
    }
}
