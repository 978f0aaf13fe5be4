//! Writing a checkpoint's weights as safetensors, with the `config`
//! metadata the engine reads. Tensors already in the output dtype are copied
//! byte for byte; others are rounded to nearest-even.

use std::collections::HashMap;

use super::TorchCheckpoint;
use crate::config::ModelConfig;
use crate::error::{Error, Result};
use crate::io::pickle::ElemType;
use crate::io::safetensors::{write_file, DType};

/// Element type of the written file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutDType {
    /// 32-bit floats (what the engine computes in; lossless from f32/f16/bf16).
    F32,
    /// IEEE half precision.
    F16,
    /// bfloat16.
    BF16,
}

impl std::str::FromStr for OutDType {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "f32" | "float32" => Ok(OutDType::F32),
            "f16" | "float16" => Ok(OutDType::F16),
            "bf16" | "bfloat16" => Ok(OutDType::BF16),
            other => Err(format!("unknown dtype `{other}` (f32, f16 or bf16)")),
        }
    }
}

fn to_f64(elem: ElemType, bytes: &[u8]) -> Vec<f64> {
    match elem {
        ElemType::F64 => bytes
            .chunks_exact(8)
            .map(|c| {
                let mut a = [0u8; 8];
                a.copy_from_slice(c);
                f64::from_le_bytes(a)
            })
            .collect(),
        ElemType::F32 => bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
            .collect(),
        ElemType::F16 => bytes
            .chunks_exact(2)
            .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f64())
            .collect(),
        ElemType::BF16 => bytes
            .chunks_exact(2)
            .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f64())
            .collect(),
        _ => Vec::new(),
    }
}

/// `bytes` of `elem` as little-endian `out` bytes (borrowed when equal).
fn encode(elem: ElemType, bytes: &[u8], out: OutDType) -> std::borrow::Cow<'_, [u8]> {
    use std::borrow::Cow;
    match (elem, out) {
        (ElemType::F32, OutDType::F32)
        | (ElemType::F16, OutDType::F16)
        | (ElemType::BF16, OutDType::BF16) => Cow::Borrowed(bytes),
        // Every f64 -> narrower conversion rounds once, from the f64 value.
        (_, OutDType::F32) => Cow::Owned(
            to_f64(elem, bytes)
                .into_iter()
                .flat_map(|x| (x as f32).to_le_bytes())
                .collect(),
        ),
        (_, OutDType::F16) => Cow::Owned(
            to_f64(elem, bytes)
                .into_iter()
                .flat_map(|x| half::f16::from_f64(x).to_le_bytes())
                .collect(),
        ),
        (_, OutDType::BF16) => Cow::Owned(
            to_f64(elem, bytes)
                .into_iter()
                .flat_map(|x| half::bf16::from_f64(x).to_le_bytes())
                .collect(),
        ),
    }
}

/// A tensor ready to write: name, shape, little-endian bytes.
type Encoded<'a> = (&'a str, Vec<usize>, std::borrow::Cow<'a, [u8]>);

/// Writes the floating-point tensors of `ckpt` to `path` as safetensors in
/// `dtype`, with `config` as the `config` metadata. Returns how many tensors
/// were written.
pub fn write_safetensors(
    ckpt: &TorchCheckpoint,
    path: &std::path::Path,
    dtype: OutDType,
    config: &ModelConfig,
) -> Result<usize> {
    let st_dtype = match dtype {
        OutDType::F32 => DType::F32,
        OutDType::F16 => DType::F16,
        OutDType::BF16 => DType::BF16,
    };
    let encoded: Vec<Encoded<'_>> = ckpt
        .weights()
        .map(|t| {
            (
                t.name.as_str(),
                t.shape.clone(),
                encode(t.elem, ckpt.bytes(t), dtype),
            )
        })
        .collect();
    let tensors: Vec<_> = encoded
        .iter()
        .map(|(name, shape, data)| (*name, st_dtype, shape.clone(), &data[..]))
        .collect();
    let json = serde_json::to_string(config).map_err(|e| Error::Config(e.to_string()))?;
    let meta = HashMap::from([("config".to_string(), json)]);
    write_file(path, &tensors, meta).map_err(|e| Error::WeightFormat(e.to_string()))?;
    Ok(encoded.len())
}
