use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use kernels::conv::{Conv2d, PackedConv};
use kernels::gemm::{PackedB, SharedBytes, PANEL};
use kernels::winograd::Winograd3x3;

use super::packed::{PackedEntry, PackedFileError, PackedInfo, BF16, PANELS};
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

/// A packed tensor of a prepacked file: its dtype name, shape and bytes
/// (borrowed from the file).
#[derive(Clone, Debug)]
pub(crate) struct PackedTensor {
    pub dtype: &'static str,
    pub shape: Vec<usize>,
    pub bytes: SharedBytes,
}

/// The packings a model made from a store's weights, recorded for writing a
/// packed file ([`WeightStore::recording`]).
#[derive(Default)]
pub(crate) struct PackLog {
    /// Packed matrices, by name base (`W@form`).
    pub packed: Vec<PackedEntry>,
    /// The weights they were made from.
    pub consumed: Vec<String>,
}

/// All tensors of a checkpoint plus its configuration, if it carried one.
/// A prepacked file's store also holds the packed matrices, which the model
/// uses in place of packing.
#[derive(Default, Clone)]
pub struct WeightStore {
    tensors: BTreeMap<String, Tensor>,
    config: Option<ModelConfig>,
    packed_tensors: BTreeMap<String, PackedTensor>,
    packed_info: Option<PackedInfo>,
    recorder: Option<Arc<Mutex<PackLog>>>,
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

    /// Adds a packed tensor (a prepacked file's).
    pub(crate) fn insert_packed(&mut self, name: String, tensor: PackedTensor) {
        self.packed_tensors.insert(name, tensor);
    }

    /// Marks the store as a prepacked file's.
    pub(crate) fn set_packed_info(&mut self, info: PackedInfo) {
        self.packed_info = Some(info);
    }

    /// What the prepacked file this store was read from says about itself;
    /// `None` for plain weights.
    pub fn packed_info(&self) -> Option<&PackedInfo> {
        self.packed_info.as_ref()
    }

    /// Names of the packed tensors (`W@form.panels`, `W@form.bf16`), sorted.
    pub fn packed_names(&self) -> impl Iterator<Item = &str> {
        self.packed_tensors.keys().map(String::as_str)
    }

    /// A copy of this store that records every packing a model makes from
    /// it (read back with [`Self::take_log`]).
    pub(crate) fn recording(&self) -> Self {
        let mut s = self.clone();
        s.recorder = Some(Arc::default());
        s
    }

    /// The packings recorded so far (see [`Self::recording`]).
    pub(crate) fn take_log(&self) -> PackLog {
        self.recorder
            .as_ref()
            .map(|r| std::mem::take(&mut *r.lock().unwrap_or_else(|e| e.into_inner())))
            .unwrap_or_default()
    }

    fn record(&self, consumed: &str, packed: impl IntoIterator<Item = PackedEntry>) {
        if let Some(r) = &self.recorder {
            let mut log = r.lock().unwrap_or_else(|e| e.into_inner());
            log.consumed.push(consumed.to_string());
            log.packed.extend(packed);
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

    /// A prepacked file's error about a packed tensor of this path.
    fn packed_error(&self, e: PackedFileError) -> Error {
        Error::Packed {
            path: self
                .store
                .packed_info
                .as_ref()
                .map(|i| i.path.clone())
                .unwrap_or_default(),
            source: e,
        }
    }

    /// The packing `{base}` (`k` x `n`) of a prepacked store, its f32
    /// panels and bf16 tiles read in place.
    fn shared_packing(&self, base: &str, k: usize, n: usize) -> Result<PackedB> {
        let store = self.store;
        let find = |suffix: &str, dtype: &str, shape: &[usize]| {
            let name = format!("{base}{suffix}");
            let t = store
                .packed_tensors
                .get(&name)
                .ok_or_else(|| PackedFileError::Missing { name: name.clone() })?;
            if t.dtype != dtype || t.shape != shape {
                return Err(PackedFileError::Layout {
                    name,
                    reason: format!("{} {:?}, expected {dtype} {shape:?}", t.dtype, t.shape),
                });
            }
            Ok(t.bytes.clone())
        };
        let tiles = kernels::gemm::bf16::PackedBf16::tile_len(k, n);
        let panels = find(PANELS, "F32", &[n.div_ceil(PANEL), k, PANEL])
            .map_err(|e| self.packed_error(e))?;
        let bf16 = find(BF16, "BF16", &[tiles]).map_err(|e| self.packed_error(e))?;
        PackedB::from_shared(k, n, panels, Some(bf16)).map_err(|e| {
            self.packed_error(PackedFileError::Layout {
                name: base.to_string(),
                reason: e.to_string(),
            })
        })
    }

    /// A linear layer's weight `{self}.{name}` (`[n][k]`, PyTorch's
    /// `[out][in]`) as the GEMM's B = W^T: read in place from a prepacked
    /// file, packed here otherwise.
    pub fn packed_linear(&self, name: &str, n: usize, k: usize) -> Result<PackedB> {
        let full = self.full(name);
        if self.store.packed_info.is_some() {
            return self.shared_packing(&format!("{full}@gemm"), k, n);
        }
        let w = self.get(name, &[n, k])?;
        let packed = PackedB::from_weight(w.data(), n, k);
        if self.store.recorder.is_some() {
            self.store
                .record(&full, [(format!("{full}@gemm"), packed.clone())]);
        }
        Ok(packed)
    }

    /// A convolution's filters `{self}.{name}` (`[out][in][k][k]`) packed
    /// for [`PackedConv`]: read in place from a prepacked file, packed here
    /// otherwise (in every form when recording for one).
    pub fn packed_conv(&self, name: &str, shape: Conv2d) -> Result<PackedConv> {
        let full = self.full(name);
        let (ci, co, k) = (shape.in_channels, shape.out_channels, shape.kernel);
        let layout = |e: kernels::gemm::LayoutError| {
            self.packed_error(PackedFileError::Layout {
                name: full.clone(),
                reason: e.to_string(),
            })
        };
        if self.store.packed_info.is_some() {
            // A Winograd shape runs its transformed filters in both modes
            // and has no direct packing (files written before the fast mode
            // ran Winograd hold one, which is not read).
            if PackedConv::has_winograd(&shape) {
                let u = (0..16)
                    .map(|xi| self.shared_packing(&format!("{full}@winograd.{xi}"), ci, co))
                    .collect::<Result<Vec<_>>>()?;
                let winograd = Winograd3x3::from_transformed(ci, co, u).map_err(layout)?;
                return PackedConv::from_packings(shape, None, Some(winograd)).map_err(layout);
            }
            let direct = self.shared_packing(&format!("{full}@direct"), k * k * ci, co)?;
            return PackedConv::from_packings(shape, Some(direct), None).map_err(layout);
        }
        let w = self.get(name, &[co, ci, k, k])?;
        if self.store.recorder.is_none() {
            return Ok(PackedConv::new(shape, w.data()));
        }
        let conv = PackedConv::new(shape, w.data());
        let mut entries = Vec::new();
        if let Some(d) = conv.direct() {
            entries.push((format!("{full}@direct"), d.clone()));
        }
        if let Some(wg) = conv.winograd() {
            for (xi, u) in wg.transformed().iter().enumerate() {
                entries.push((format!("{full}@winograd.{xi}"), u.clone()));
            }
        }
        self.store.record(&full, entries);
        Ok(conv)
    }
}
