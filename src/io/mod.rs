//! File formats, independent of the model: frame sources (in memory, frame
//! folders, video files), NumPy `.npy` / `.npz`, the
//! restricted pickle machine (and the pickled NumPy dicts read with it),
//! PyTorch `torch.save` archives, safetensors, read-only file mappings,
//! and (feature `files`) camera calibrations and query lists.
//!
//! Nothing here knows what a tensor means; `weights` and `checkpoint` build
//! on these readers. Each format has its own error type.

#[cfg(feature = "files")]
pub mod cameras;
pub mod frames;
pub mod grid;
#[cfg(feature = "files")]
pub mod input_file;
#[cfg(feature = "files")]
pub mod json_strict;
pub(crate) mod npy;
#[cfg(feature = "npz")]
pub mod npz;
pub mod pickle;
#[cfg(feature = "files")]
pub mod queries;
pub mod safetensors;
pub mod torch;

#[cfg(feature = "mmap")]
#[allow(unsafe_code)] // mapping a file is unsafe (see the module); the crate denies it elsewhere
pub(crate) mod mmap;
pub mod output;

/// A read-only file mapping and the function that maps a file (feature
/// `mmap`).
#[cfg(feature = "mmap")]
pub use mmap::{map_file, Mapped};

/// A read-only file mapping; without the `mmap` feature there is none.
#[cfg(not(feature = "mmap"))]
#[derive(Debug)]
pub enum Mapped {}

#[cfg(not(feature = "mmap"))]
impl Mapped {
    /// Nothing to release without mappings.
    pub fn release_resident_pages(&self) {
        match *self {}
    }
}

#[cfg(not(feature = "mmap"))]
impl std::ops::Deref for Mapped {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match *self {}
    }
}

/// Whether `bytes` start like a zip archive (`PK\x03\x04`: npz files and
/// `torch.save` checkpoints).
pub fn is_zip(bytes: &[u8]) -> bool {
    bytes.starts_with(b"PK\x03\x04")
}

/// Whether the file at `path` starts like a zip archive ([`is_zip`]).
pub fn file_is_zip(path: &std::path::Path) -> std::io::Result<bool> {
    use std::io::Read;
    let mut magic = [0u8; 4];
    let mut f = std::fs::File::open(path)?;
    let mut n = 0;
    while n < 4 {
        match f.read(&mut magic[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(is_zip(&magic[..n]))
}
