//! `.safetensors` files: the header is validated by the `safetensors` crate
//! (size limits, offsets inside the buffer, no overlaps); this module lists
//! the tensors as borrowed byte ranges and writes files.

use std::collections::HashMap;

use safetensors::tensor::{Dtype as StDtype, SafeTensors, TensorView};

/// Element types the engine reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    /// IEEE binary32.
    F32,
    /// IEEE binary16.
    F16,
    /// bfloat16.
    BF16,
    /// IEEE binary64.
    F64,
}

impl DType {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::F16 | DType::BF16 => 2,
            DType::F64 => 8,
        }
    }

    fn to_st(self) -> StDtype {
        match self {
            DType::F32 => StDtype::F32,
            DType::F16 => StDtype::F16,
            DType::BF16 => StDtype::BF16,
            DType::F64 => StDtype::F64,
        }
    }
}

/// Why a safetensors buffer could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum SafetensorsError {
    /// The header or the data layout is malformed.
    #[error("{0}")]
    Format(String),
    /// A tensor has an element type other than [`DType`]'s.
    #[error("tensor `{name}` has dtype {dtype}")]
    Dtype {
        /// The tensor.
        name: String,
        /// Its element type as the file names it.
        dtype: String,
    },
}

/// One tensor of a safetensors buffer.
#[derive(Debug, Clone)]
pub struct Entry<'a> {
    /// Tensor name.
    pub name: String,
    /// Element type.
    pub dtype: DType,
    /// Extent of each axis.
    pub shape: Vec<usize>,
    /// Little-endian element bytes, `shape.product() * dtype.size()` of them.
    pub data: &'a [u8],
    /// Byte offset of `data` from the buffer's start.
    pub offset: usize,
}

/// The tensors of a safetensors buffer and its string metadata.
pub fn read(buffer: &[u8]) -> Result<(HashMap<String, String>, Vec<Entry<'_>>), SafetensorsError> {
    let fmt = |e: safetensors::SafeTensorError| SafetensorsError::Format(e.to_string());
    let (_, meta) = SafeTensors::read_metadata(buffer).map_err(fmt)?;
    let st = SafeTensors::deserialize(buffer).map_err(fmt)?;
    let mut entries = Vec::new();
    for (name, view) in st.iter() {
        let dtype = match view.dtype() {
            StDtype::F32 => DType::F32,
            StDtype::F16 => DType::F16,
            StDtype::BF16 => DType::BF16,
            StDtype::F64 => DType::F64,
            other => {
                return Err(SafetensorsError::Dtype {
                    name: name.to_string(),
                    dtype: format!("{other:?}"),
                })
            }
        };
        let shape = view.shape().to_vec();
        let data = view.data();
        let n: usize = shape.iter().product();
        if data.len() != n * dtype.size() {
            return Err(SafetensorsError::Format(format!(
                "tensor `{name}`: {} bytes for shape {shape:?}",
                data.len()
            )));
        }
        // Both point into `buffer`.
        let offset = data.as_ptr() as usize - buffer.as_ptr() as usize;
        entries.push(Entry {
            name: name.to_string(),
            dtype,
            shape,
            data,
            offset,
        });
    }
    Ok((meta.metadata().clone().unwrap_or_default(), entries))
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
            .map(|c| {
                let mut b = [0u8; 8];
                b.copy_from_slice(c);
                f64::from_le_bytes(b) as f32
            })
            .collect(),
    }
}

/// A tensor to write: name, element type, shape, little-endian bytes.
pub type Outgoing<'a> = (&'a str, DType, Vec<usize>, &'a [u8]);

/// Writes `tensors` and `metadata` to `path` as a safetensors file.
pub fn write_file(
    path: &std::path::Path,
    tensors: &[Outgoing<'_>],
    metadata: HashMap<String, String>,
) -> Result<(), SafetensorsError> {
    let mut views = Vec::with_capacity(tensors.len());
    for (name, dtype, shape, data) in tensors {
        let view = TensorView::new(dtype.to_st(), shape.clone(), data)
            .map_err(|e| SafetensorsError::Format(format!("tensor `{name}`: {e}")))?;
        views.push((name.to_string(), view));
    }
    // Through a temporary file renamed into place: an interrupted or failed
    // conversion never leaves a truncated weight file.
    super::output::write_atomic_path(path, |temp| {
        safetensors::serialize_to_file(views, Some(metadata), temp)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })
    .map_err(|e| SafetensorsError::Format(format!("{}: {e}", path.display())))
}

/// Why a prepacked weight file (a safetensors container written by
/// `mvtap::weights::packed`) was refused.
#[derive(Debug, thiserror::Error)]
pub enum PackedFileError {
    /// Written by a build whose kernels read another layout.
    #[error("kernel layout version {found}, this build reads version {expected} (re-run `mvtap convert --pack` on the checkpoint)")]
    LayoutVersion {
        /// The file's `layout_version` (as written).
        found: String,
        /// `kernels::gemm::LAYOUT_VERSION`.
        expected: u32,
    },
    /// The data does not hash to the recorded `packed_hash`: the file was
    /// damaged or altered after it was written.
    #[error("data hash {found:016x} differs from the recorded {recorded} (the file is damaged; re-run `mvtap convert --pack`)")]
    Hash {
        /// The `packed_hash` metadata.
        recorded: String,
        /// The hash of the data as read.
        found: u64,
    },
    /// A metadata field is absent or unreadable.
    #[error("metadata `{key}`: {reason}")]
    Metadata {
        /// The key.
        key: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The configuration asked for differs from the one the file was packed
    /// for.
    #[error(
        "packed for another configuration ({field} differs); pack the checkpoint for this one"
    )]
    Config {
        /// The first field (JSON key) that differs.
        field: String,
    },
    /// A packed tensor is missing.
    #[error("packed tensor `{name}` is missing")]
    Missing {
        /// Its name.
        name: String,
    },
    /// A packed tensor's dtype, shape, length or alignment does not fit
    /// the matrix the model expects there.
    #[error("packed tensor `{name}`: {reason}")]
    Layout {
        /// Its name.
        name: String,
        /// What does not fit.
        reason: String,
    },
}
