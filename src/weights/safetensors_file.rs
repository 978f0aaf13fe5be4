//! `.safetensors` files: the header is validated by the `safetensors` crate
//! (size limits, offsets inside the buffer, no overlaps); f32 tensors of a
//! mapped file are used in place, f16/bf16/f64 converted to f32 once.

use std::sync::Arc;

use super::store::{Storage, Tensor, WeightStore};
use crate::config::ModelConfig;
use crate::error::{Error, Result};
use crate::io::safetensors::{convert_to_f32, read, DType, SafetensorsError};

fn parse_config(
    st_meta: &std::collections::HashMap<String, String>,
) -> Result<Option<ModelConfig>> {
    let Some(text) = st_meta.get("config") else {
        return Ok(None);
    };
    let cfg: ModelConfig = serde_json::from_str(text).map_err(|e| {
        Error::WeightFormat(format!(
            "metadata `config` is not a valid configuration: {e}"
        ))
    })?;
    cfg.validate()?;
    Ok(Some(cfg))
}

/// Fills a store from a safetensors buffer. `mapped` is the storage that
/// owns `buffer` when f32 tensors may be viewed in place.
fn fill(buffer: &[u8], mapped: Option<&Arc<Storage>>) -> Result<WeightStore> {
    let (meta, entries) = read(buffer).map_err(|e| match e {
        SafetensorsError::Format(m) => Error::WeightFormat(m),
        SafetensorsError::Dtype { name, dtype } => Error::TensorDtype { name, dtype },
    })?;
    let mut store = WeightStore::new();
    if let Some(cfg) = parse_config(&meta)? {
        store.set_config(cfg);
    }
    for e in entries {
        let tensor = match mapped {
            Some(storage)
                if e.dtype == DType::F32
                    && e.offset.is_multiple_of(4)
                    && (buffer.as_ptr() as usize).is_multiple_of(4) =>
            {
                Tensor::view(storage.clone(), e.offset / 4, e.shape)?
            }
            _ => Tensor::from_vec(e.shape, convert_to_f32(e.dtype, e.data))?,
        };
        store.insert(e.name, tensor);
    }
    Ok(store)
}

/// Loads a safetensors file held in memory (copies every tensor). Used where
/// files cannot be mapped (wasm32) and by tests.
pub fn load_safetensors_bytes(bytes: &[u8]) -> Result<WeightStore> {
    fill(bytes, None)
}

/// Memory-maps a safetensors file; aligned f32 tensors are borrowed from the
/// map, others converted to owned f32.
#[cfg(feature = "mmap")]
pub fn load_safetensors_file(path: &std::path::Path) -> Result<WeightStore> {
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let map = Arc::new(crate::io::mmap::map_file(path).map_err(io)?);
    let storage = Arc::new(Storage::Mapped(map.clone()));
    fill(&map, Some(&storage)).map_err(|e| match e {
        Error::WeightFormat(m) => Error::WeightFormat(format!("{}: {m}", path.display())),
        other => other,
    })
}
