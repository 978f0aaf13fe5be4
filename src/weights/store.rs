use std::collections::BTreeMap;
use std::sync::Arc;

use crate::config::ModelConfig;
use crate::error::{Error, Result};

/// Where a tensor's f32 values live. Tensors are views into one of these.
pub(crate) enum Storage {
    /// A read-only memory map of a weight file (f32 data used in place).
    #[cfg_attr(not(feature = "mmap"), allow(dead_code))]
    Mapped(Arc<crate::io::Mapped>),
    /// Values owned by the store (converted from f16/bf16/f64, or unaligned).
    Owned(Vec<f32>),
}

impl Storage {
    fn as_f32(&self) -> &[f32] {
        match self {
            // A map starts on a page boundary, so its bytes are 4-byte
            // aligned; only whole f32 ranges are viewed.
            Storage::Mapped(m) => bytemuck::cast_slice(&m[..m.len() / 4 * 4]),
            Storage::Owned(v) => v,
        }
    }
}

/// A named tensor: a row-major f32 view into shared storage (a memory map
/// or an owned buffer).
#[derive(Clone)]
pub struct Tensor {
    storage: Arc<Storage>,
    /// Start, in f32 elements, within the storage.
    offset: usize,
    shape: Vec<usize>,
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Tensor{:?}", self.shape)
    }
}

impl Tensor {
    /// A tensor owning `data` (row-major) of the given shape.
    pub fn from_vec(shape: Vec<usize>, data: Vec<f32>) -> Result<Self> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(Error::WeightFormat(format!(
                "shape {shape:?} needs {n} values, got {}",
                data.len()
            )));
        }
        Ok(Self {
            storage: Arc::new(Storage::Owned(data)),
            offset: 0,
            shape,
        })
    }

    /// A view of `shape` starting `offset` f32 elements into `storage`.
    pub(crate) fn view(storage: Arc<Storage>, offset: usize, shape: Vec<usize>) -> Result<Self> {
        let n: usize = shape.iter().product();
        let len = storage.as_f32().len();
        if offset.checked_add(n).is_none_or(|end| end > len) {
            return Err(Error::WeightFormat(format!(
                "view of {shape:?} at element {offset} exceeds storage of {len} values"
            )));
        }
        Ok(Self {
            storage,
            offset,
            shape,
        })
    }

    /// The values, row-major.
    pub fn data(&self) -> &[f32] {
        let n: usize = self.shape.iter().product();
        &self.storage.as_f32()[self.offset..self.offset + n]
    }

    /// Extent of each axis.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// Whether the values are read in place from a memory-mapped file.
    pub fn is_mapped(&self) -> bool {
        matches!(*self.storage, Storage::Mapped(_))
    }

    /// The file mapping the values are read from, if any.
    fn mapping(&self) -> Option<&Arc<crate::io::Mapped>> {
        match &*self.storage {
            Storage::Mapped(m) => Some(m),
            Storage::Owned(_) => None,
        }
    }
}

/// All tensors of a checkpoint plus its configuration, if it carried one.
#[derive(Default, Clone)]
pub struct WeightStore {
    tensors: BTreeMap<String, Tensor>,
    config: Option<ModelConfig>,
}

impl WeightStore {
    /// An empty store (fill it with [`WeightStore::insert`]).
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds or replaces a tensor.
    pub fn insert(&mut self, name: impl Into<String>, tensor: Tensor) {
        self.tensors.insert(name.into(), tensor);
    }

    /// Hands the resident pages of the store's file mappings back to the
    /// page cache (see [`crate::io::Mapped::release_resident_pages`]): for
    /// after a model has packed its copies, so that the weights are not
    /// resident twice. Tensors stay valid; reading one maps its pages again.
    pub fn release_resident_pages(&self) {
        let mut done: Vec<*const crate::io::Mapped> = Vec::new();
        for m in self.tensors.values().filter_map(Tensor::mapping) {
            if !done.contains(&Arc::as_ptr(m)) {
                done.push(Arc::as_ptr(m));
                m.release_resident_pages();
            }
        }
    }

    /// The tensor called `name`, if present.
    pub fn get(&self, name: &str) -> Option<&Tensor> {
        self.tensors.get(name)
    }

    /// Tensor names in sorted order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// Number of tensors.
    pub fn len(&self) -> usize {
        self.tensors.len()
    }

    /// Whether the store holds no tensors.
    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }

    /// The configuration stored with the weights, if any.
    pub fn stored_config(&self) -> Option<&ModelConfig> {
        self.config.as_ref()
    }

    /// Records the configuration the weights belong to.
    pub fn set_config(&mut self, config: ModelConfig) {
        self.config = Some(config);
    }

    /// The stored configuration, or one inferred from the tensor shapes.
    pub fn config(&self) -> Result<ModelConfig> {
        if let Some(c) = &self.config {
            c.validate()?;
            return Ok(c.clone());
        }
        let shapes: Vec<(&str, &[usize])> = self
            .tensors
            .iter()
            .map(|(n, t)| (n.as_str(), t.shape()))
            .collect();
        ModelConfig::infer(&shapes, None)
    }

    /// The root of the state-dict name tree.
    pub(crate) fn root(&self) -> WeightPath<'_> {
        WeightPath {
            store: self,
            prefix: String::new(),
        }
    }
}

/// A position in the state-dict name tree (`updateformer.time_blocks.0`).
#[derive(Clone)]
pub(crate) struct WeightPath<'a> {
    store: &'a WeightStore,
    prefix: String,
}

impl<'a> WeightPath<'a> {
    /// The child path `self.name`.
    pub fn pp(&self, name: impl std::fmt::Display) -> WeightPath<'a> {
        let prefix = if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        };
        WeightPath {
            store: self.store,
            prefix,
        }
    }

    fn full(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        }
    }

    /// The tensor `self.name`, checked to have `shape`.
    pub fn get(&self, name: &str, shape: &[usize]) -> Result<Tensor> {
        let full = self.full(name);
        let t = self
            .store
            .get(&full)
            .ok_or_else(|| Error::MissingTensor { name: full.clone() })?;
        if t.shape() != shape {
            return Err(Error::TensorShape {
                name: full,
                expected: shape.to_vec(),
                found: t.shape().to_vec(),
            });
        }
        Ok(t.clone())
    }
}
