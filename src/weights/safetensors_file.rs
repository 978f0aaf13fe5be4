//! `.safetensors` files: the header is validated by the `safetensors` crate
//! (size limits, offsets inside the buffer, no overlaps); f32 tensors of a
//! mapped file are used in place, f16/bf16/f64 converted to f32 once.

use std::sync::Arc;

use safetensors::tensor::{Dtype as StDtype, SafeTensors};

use super::store::{Storage, Tensor, WeightStore};
use crate::config::ModelConfig;
use crate::error::{Error, Result};

/// Element types the engine converts to f32.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    F32,
    F16,
    BF16,
    F64,
}

impl DType {
    fn from_st(name: &str, d: StDtype) -> Result<Self> {
        Ok(match d {
            StDtype::F32 => DType::F32,
            StDtype::F16 => DType::F16,
            StDtype::BF16 => DType::BF16,
            StDtype::F64 => DType::F64,
            other => {
                return Err(Error::TensorDtype {
                    name: name.to_string(),
                    dtype: format!("{other:?}"),
                })
            }
        })
    }

    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::F16 | DType::BF16 => 2,
            DType::F64 => 8,
        }
    }
}

/// Converts little-endian `bytes` of `dtype` to f32 values.
pub fn convert_to_f32(dtype: DType, bytes: &[u8]) -> Vec<f32> {
    match dtype {
        DType::F32 => bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
        DType::F16 => bytes
            .chunks_exact(2)
            .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect(),
        DType::BF16 => bytes
            .chunks_exact(2)
            .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect(),
        DType::F64 => bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8-byte chunk")) as f32)
            .collect(),
    }
}

fn parse_config(
    st_meta: Option<&std::collections::HashMap<String, String>>,
) -> Result<Option<ModelConfig>> {
    let Some(text) = st_meta.and_then(|m| m.get("config")) else {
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

/// Fills a store from a validated buffer. `mapped` is the storage that owns
/// `buffer` when f32 tensors may be viewed in place.
fn fill(buffer: &[u8], mapped: Option<&Arc<Storage>>) -> Result<WeightStore> {
    let fmt = |e: safetensors::SafeTensorError| Error::WeightFormat(e.to_string());
    let (_, meta) = SafeTensors::read_metadata(buffer).map_err(fmt)?;
    let st = SafeTensors::deserialize(buffer).map_err(fmt)?;
    let mut store = WeightStore::new();
    if let Some(cfg) = parse_config(meta.metadata().as_ref())? {
        store.set_config(cfg);
    }
    for (name, view) in st.iter() {
        let dtype = DType::from_st(name, view.dtype())?;
        let shape = view.shape().to_vec();
        let data = view.data();
        let n: usize = shape.iter().product();
        if data.len() != n * dtype.size() {
            return Err(Error::WeightFormat(format!(
                "tensor `{name}`: {} bytes for shape {shape:?}",
                data.len()
            )));
        }
        // Byte position of the tensor inside the buffer (both point into it).
        let byte_offset = data.as_ptr() as usize - buffer.as_ptr() as usize;
        let tensor = match mapped {
            Some(storage)
                if dtype == DType::F32
                    && byte_offset.is_multiple_of(4)
                    && (buffer.as_ptr() as usize).is_multiple_of(4) =>
            {
                Tensor::view(storage.clone(), byte_offset / 4, shape)?
            }
            _ => Tensor::from_vec(shape, convert_to_f32(dtype, data))?,
        };
        store.insert(name, tensor);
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
    let file = std::fs::File::open(path).map_err(io)?;
    // SAFETY: the map is read-only and private to this process; mvtap never
    // writes weight files, and a file truncated by another process while
    // mapped is outside what any mmap-based reader can defend against.
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
    let storage = Arc::new(Storage::Mmap(map));
    let Storage::Mmap(map) = &*storage else {
        unreachable!("just built as Mmap")
    };
    fill(map, Some(&storage)).map_err(|e| match e {
        Error::WeightFormat(m) => Error::WeightFormat(format!("{}: {m}", path.display())),
        other => other,
    })
}
