//! What a PyTorch checkpoint means to mvtap: the layout mapping from a
//! parsed [`TorchCheckpoint`] (the file format, in [`crate::io::torch`]) to
//! a [`WeightStore`] and a [`ModelConfig`], writing it as safetensors, and
//! [`load_any`], which tells the two weight formats apart.
//!
//! The configuration is inferred from the tensor shapes
//! ([`ModelConfig::infer`]), completed by what Lightning's
//! `hyper_parameters` say about the things shapes cannot tell (model
//! resolution, padding), and can be overridden ([`ConfigOverrides`]).

#[cfg(feature = "torch")]
mod convert;
mod pack;

#[cfg(feature = "mmap")]
pub use pack::pack_file;
pub use pack::write_packed_store;

#[cfg(feature = "torch")]
pub use convert::{write_safetensors, OutDType};

#[cfg(feature = "torch")]
use std::sync::Arc;

use crate::config::{Family, ModelConfig, PaddingMode};
#[cfg(feature = "mmap")]
use crate::error::Error;
use crate::error::Result;
#[cfg(feature = "torch")]
use crate::io::pickle::ElemType;
#[cfg(feature = "torch")]
use crate::io::safetensors::{convert_to_f32, DType};
pub use crate::io::torch::{CheckpointError, CheckpointTensor, Layout, Limits, TorchCheckpoint};
#[cfg(feature = "mmap")]
use crate::weights::load_safetensors_file;
#[cfg(any(feature = "torch", feature = "mmap"))]
use crate::weights::WeightStore;
#[cfg(feature = "torch")]
use crate::weights::{Storage, Tensor};

/// What overrides the configuration inferred from a checkpoint.
#[derive(Debug, Clone, Default)]
pub struct ConfigOverrides {
    /// Use this configuration as is (still checked against the shapes by the model).
    pub config: Option<ModelConfig>,
    /// Force the family instead of detecting it from the tensor names.
    pub family: Option<Family>,
    /// Force the model resolution (H, W).
    pub model_resolution: Option<[usize; 2]>,
}

// The layout mapping is written as methods of the format's type, so that a
// caller reads `checkpoint.config(..)`; the format module knows none of it.
#[cfg(feature = "torch")]
impl TorchCheckpoint {
    /// Converts the floating-point tensors into a [`WeightStore`]
    /// (int64 / bool tensors are left out), with the resolved configuration
    /// set when it can be resolved.
    pub fn to_weight_store(&self, overrides: &ConfigOverrides) -> Result<WeightStore> {
        let mut store = WeightStore::new();
        // One storage for every tensor read in place from the map.
        let mut mapped: Option<Arc<Storage>> = None;
        for t in self.weights() {
            let bytes = self.bytes(t);
            let tensor = match self.in_place(t) {
                Some((map, start)) if t.elem == ElemType::F32 && start % 4 == 0 => {
                    let storage = mapped
                        .get_or_insert_with(|| Arc::new(Storage::Mapped(map.clone())))
                        .clone();
                    Tensor::view(storage, start / 4, t.shape.clone())?
                }
                _ => {
                    let dtype = match t.elem {
                        ElemType::F32 => DType::F32,
                        ElemType::F16 => DType::F16,
                        ElemType::BF16 => DType::BF16,
                        _ => DType::F64,
                    };
                    Tensor::from_vec(t.shape.clone(), convert_to_f32(dtype, bytes))?
                }
            };
            store.insert(t.name.clone(), tensor);
        }
        if let Ok(cfg) = self.config(overrides) {
            store.set_config(cfg);
        }
        Ok(store)
    }

    /// [`Self::to_weight_store`] with the inferred configuration.
    pub fn into_store(self) -> Result<WeightStore> {
        self.to_weight_store(&ConfigOverrides::default())
    }
}

impl TorchCheckpoint {
    /// The configuration: `overrides.config` if given; otherwise inferred
    /// from the weights' shapes, the family from `overrides.family`, else the
    /// hyper-parameters, else the tensor names; model resolution, stride and
    /// padding from the hyper-parameters where they say, then
    /// `overrides.model_resolution`.
    pub fn config(&self, overrides: &ConfigOverrides) -> Result<ModelConfig> {
        if let Some(c) = &overrides.config {
            c.validate()?;
            return Ok(c.clone());
        }
        let hp = self.hyper_parameters().and_then(find_model_hparams);
        let hp_family = hp
            .and_then(|h| h.get("family"))
            .and_then(|f| serde_json::from_value::<Family>(f.clone()).ok());
        let shapes: Vec<(&str, &[usize])> = self
            .weights()
            .map(|t| (t.name.as_str(), t.shape.as_slice()))
            .collect();
        let mut cfg = ModelConfig::infer(&shapes, overrides.family.or(hp_family))?;
        if let Some(h) = hp {
            apply_hparams(&mut cfg, h);
        }
        if let Some(r) = overrides.model_resolution {
            cfg.model_resolution = r;
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

/// The object of the hyper-parameters that configures the model: the
/// hyper-parameters themselves or one of their direct children.
fn find_model_hparams(
    hp: &serde_json::Value,
) -> Option<&serde_json::Map<String, serde_json::Value>> {
    let looks = |m: &serde_json::Map<String, serde_json::Value>| {
        [
            "model_resolution",
            "model_resolution_H",
            "latent_dim",
            "window_len",
        ]
        .iter()
        .any(|k| m.contains_key(*k))
    };
    let top = hp.as_object()?;
    if looks(top) {
        return Some(top);
    }
    ["model_cfg", "model", "cfg", "config"]
        .iter()
        .filter_map(|k| top.get(*k)?.as_object())
        .chain(top.values().filter_map(|v| v.as_object()))
        .find(|m| looks(m))
}

/// Takes what shapes cannot tell from the hyper-parameters (names of the
/// fixture / mvtap config and of MV-TAP's `configs/model/mvtap.yaml`).
fn apply_hparams(cfg: &mut ModelConfig, h: &serde_json::Map<String, serde_json::Value>) {
    let uint = |k: &str| h.get(k).and_then(|v| v.as_u64()).map(|v| v as usize);
    if let Some(r) = h.get("model_resolution").and_then(|v| v.as_array()) {
        if let [Some(a), Some(b)] = [r.first(), r.get(1)].map(|x| x.and_then(|v| v.as_u64())) {
            cfg.model_resolution = [a as usize, b as usize];
        }
    } else if let (Some(a), Some(b)) = (uint("model_resolution_H"), uint("model_resolution_W")) {
        cfg.model_resolution = [a, b];
    }
    if let Some(s) = uint("stride") {
        cfg.stride = s;
    }
    let pad = h
        .get("padding_mode")
        .or_else(|| h.get("bilinear_mode"))
        .and_then(|v| v.as_str());
    match pad {
        Some("border") => cfg.padding_mode = PaddingMode::Border,
        Some("zeros") => cfg.padding_mode = PaddingMode::Zeros,
        _ => {}
    }
}

/// Reads a checkpoint file at `path` (`.pth`, `.pt`, `.ckpt`).
#[cfg(all(feature = "torch", feature = "mmap"))]
pub fn load_torch_checkpoint(path: &std::path::Path) -> Result<TorchCheckpoint, CheckpointError> {
    TorchCheckpoint::open(path, &Limits::default())
}

/// Loads weights from a safetensors file or a torch checkpoint, told apart
/// by their first bytes, with the configuration as `overrides` say.
#[cfg(feature = "mmap")]
pub fn load_any_with(path: &std::path::Path, overrides: &ConfigOverrides) -> Result<WeightStore> {
    let zip = crate::io::file_is_zip(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if zip {
        #[cfg(feature = "torch")]
        return TorchCheckpoint::open(path, &Limits::default())?.to_weight_store(overrides);
        #[cfg(not(feature = "torch"))]
        return Err(Error::WeightFormat(format!(
            "{}: torch checkpoints need the `torch` feature",
            path.display()
        )));
    }
    let mut store = load_safetensors_file(path)?;
    let packed_config = store
        .packed_info()
        .and_then(|_| store.stored_config().cloned());
    if overrides.config.is_some()
        || overrides.family.is_some()
        || overrides.model_resolution.is_some()
    {
        let mut cfg = match &overrides.config {
            Some(c) => c.clone(),
            None => match store.stored_config() {
                Some(c) if overrides.family.is_none_or(|f| f == c.family) => c.clone(),
                _ => {
                    let shapes: Vec<(String, Vec<usize>)> = store
                        .names()
                        .filter_map(|n| Some((n.to_string(), store.get(n)?.shape().to_vec())))
                        .collect();
                    let refs: Vec<(&str, &[usize])> = shapes
                        .iter()
                        .map(|(n, s)| (n.as_str(), s.as_slice()))
                        .collect();
                    ModelConfig::infer(&refs, overrides.family)?
                }
            },
        };
        if let Some(r) = overrides.model_resolution {
            cfg.model_resolution = r;
        }
        cfg.validate()?;
        // A packed file's matrices are laid out for its own configuration.
        if let Some(packed) = &packed_config {
            if let Some(field) = crate::weights::packed::config_difference(packed, &cfg) {
                return Err(Error::Packed {
                    path: path.to_path_buf(),
                    source: crate::weights::PackedFileError::Config { field },
                });
            }
        }
        store.set_config(cfg);
    }
    Ok(store)
}

/// Loads weights from a safetensors file or a torch checkpoint (`.pth`,
/// `.pt`, `.ckpt`), told apart by their first bytes.
#[cfg(feature = "mmap")]
pub fn load_any(path: &std::path::Path) -> Result<WeightStore> {
    load_any_with(path, &ConfigOverrides::default())
}
