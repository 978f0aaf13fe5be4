//! `mvtap convert --pack`: a checkpoint's weights written as a prepacked
//! file ([`crate::weights::packed`]), every matrix in the layout the kernels
//! read.

use std::path::Path;

#[cfg(feature = "mmap")]
use super::{load_any_with, ConfigOverrides};
use crate::config::ModelConfig;
use crate::error::{Error, Result};
use crate::model::Model;
#[cfg(feature = "mmap")]
use crate::weights::packed::hash_file;
use crate::weights::packed::{write_packed, PackSummary};
use crate::weights::WeightStore;

/// Packs `weights` for `config` and writes the packed file to `output`,
/// recording `source` (the checkpoint's name) and `source_hash` (its
/// [`crate::weights::packed::Hasher64`] hash).
pub fn write_packed_store(
    weights: &WeightStore,
    config: &ModelConfig,
    source: &str,
    source_hash: u64,
    output: &Path,
) -> Result<PackSummary> {
    if weights.packed_info().is_some() {
        return Err(Error::WeightFormat(format!(
            "{source}: already a packed file (pack the checkpoint it was made from)"
        )));
    }
    let log = Model::packings(weights, config)?;
    let plain: Vec<(String, Vec<usize>, &[f32])> = weights
        .names()
        .filter(|n| !log.consumed.iter().any(|c| c == n))
        .filter_map(|n| {
            let t = weights.get(n)?;
            Some((n.to_string(), t.shape().to_vec(), t.data()))
        })
        .collect();
    write_packed(output, &log.packed, &plain, config, source, source_hash).map_err(|e| Error::Io {
        path: output.to_path_buf(),
        source: e,
    })
}

/// Reads the checkpoint or safetensors file `input` (configuration as
/// `overrides` say) and writes it to `output` as a prepacked file.
#[cfg(feature = "mmap")]
pub fn pack_file(input: &Path, output: &Path, overrides: &ConfigOverrides) -> Result<PackSummary> {
    let store = load_any_with(input, overrides)?;
    let config = store.config()?;
    let hash = hash_file(input).map_err(|source| Error::Io {
        path: input.to_path_buf(),
        source,
    })?;
    let name = input
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    write_packed_store(&store, &config, &name, hash, output)
}
