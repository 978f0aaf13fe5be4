//! The weight store: named f32 tensors, borrowed from a memory map where the
//! file holds f32, converted once otherwise.
//!
//! Model modules pull tensors through a `WeightPath`, whose names are the
//! checkpoint's state-dict names (`updateformer.time_blocks.0.attn.to_q.weight`),
//! so a reader can grep one from the other.

pub mod formula;
pub mod packed;
mod safetensors_file;
mod store;

pub use packed::{PackedFileError, PackedInfo};
pub use safetensors_file::load_safetensors_bytes;
#[cfg(feature = "mmap")]
pub use safetensors_file::load_safetensors_file;
#[cfg(feature = "torch")]
pub(crate) use store::Storage;
pub(crate) use store::{PackLog, WeightPath};
pub use store::{Tensor, WeightStore};
