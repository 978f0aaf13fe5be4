//! `.safetensors` files: the header is validated by the `safetensors` crate
//! (size limits, offsets inside the buffer, no overlaps); f32 tensors of a
//! mapped file are used in place, f16/bf16/f64 converted to f32 once.

use std::path::Path;
use std::sync::Arc;

use kernels::gemm::{ByteOwner, SharedBytes};

use super::packed::{self, DataHasher, PackedFileError};
use super::store::{PackedTensor, Storage, Tensor, WeightStore};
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

/// 8-byte aligned bytes in memory: the owner of a prepacked file read from
/// a buffer (its f32 panels and bf16 tiles need 4- and 2-byte alignment).
struct AlignedBytes {
    words: Vec<u64>,
    len: usize,
}

impl AlignedBytes {
    fn copy_of(bytes: &[u8]) -> Self {
        let mut words = vec![0u64; bytes.len().div_ceil(8)];
        bytemuck::cast_slice_mut::<u64, u8>(&mut words)[..bytes.len()].copy_from_slice(bytes);
        Self {
            words,
            len: bytes.len(),
        }
    }
}

impl AsRef<[u8]> for AlignedBytes {
    fn as_ref(&self) -> &[u8] {
        &bytemuck::cast_slice(&self.words)[..self.len]
    }
}

/// Fills a store from a safetensors buffer. `mapped` is the storage that
/// owns `buffer` when f32 tensors may be viewed in place; `owner` owns it
/// as bytes, for a prepacked file's packed tensors (which are always read in
/// place); `path` names the file in errors.
fn fill(
    buffer: &[u8],
    mapped: Option<&Arc<Storage>>,
    owner: Option<ByteOwner>,
    path: &Path,
    file: Option<&std::fs::File>,
) -> Result<WeightStore> {
    let (meta, entries) = read(buffer).map_err(|e| match e {
        SafetensorsError::Format(m) => Error::WeightFormat(m),
        SafetensorsError::Dtype { name, dtype } => Error::TensorDtype { name, dtype },
    })?;
    let mut store = WeightStore::new();
    let packed_err = |source| Error::Packed {
        path: path.to_path_buf(),
        source,
    };
    let owner = if packed::is_packed(&meta) {
        // The header's length is checked by `read`: the data section follows it.
        let header = u64::from_le_bytes(buffer[..8].try_into().expect("8 bytes")) as usize;
        let data = &buffer[8 + header..];
        let data_hash = || match file {
            #[cfg(unix)]
            Some(f) => DataHasher::hash_file_range(f, 8 + header as u64, data.len()),
            _ => Ok(DataHasher::hash(data)),
        };
        let info = packed::check(&meta, data_hash, path).map_err(packed_err)?;
        store.set_packed_info(info);
        // A buffer in memory is copied once to 8-byte alignment.
        Some(owner.unwrap_or_else(|| Arc::new(AlignedBytes::copy_of(buffer))))
    } else {
        None
    };
    if let Some(cfg) = parse_config(&meta)? {
        store.set_config(cfg);
    }
    for e in entries {
        if let (Some(owner), true) = (&owner, e.name.contains('@')) {
            let bytes = SharedBytes::new(owner.clone(), e.offset, e.data.len()).map_err(|r| {
                packed_err(PackedFileError::Layout {
                    name: e.name.clone(),
                    reason: r.to_string(),
                })
            })?;
            let dtype = match e.dtype {
                DType::F32 => "F32",
                DType::BF16 => "BF16",
                DType::F16 => "F16",
                DType::F64 => "F64",
            };
            let shape = e.shape;
            store.insert_packed(
                e.name,
                PackedTensor {
                    dtype,
                    shape,
                    bytes,
                },
            );
            continue;
        }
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
    fill(bytes, None, None, Path::new(""), None)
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
    let file = std::fs::File::open(path).map_err(io)?;
    let storage = Arc::new(Storage::Mapped(map.clone()));
    let owner: ByteOwner = map.clone();
    fill(&map, Some(&storage), Some(owner), path, Some(&file)).map_err(|e| match e {
        Error::WeightFormat(m) => Error::WeightFormat(format!("{}: {m}", path.display())),
        other => other,
    })
}
