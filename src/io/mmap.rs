//! Read-only file mappings: the crate's one place that maps a file.

use std::path::Path;

/// A read-only memory map of a whole file, used in place by the weight
/// store and the checkpoint reader.
pub struct Mapped(memmap2::Mmap);

impl std::ops::Deref for Mapped {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &self.0
    }
}

impl std::fmt::Debug for Mapped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Mapped({} bytes)", self.0.len())
    }
}

/// Maps the file at `path` read-only.
pub fn map_file(path: &Path) -> std::io::Result<Mapped> {
    let file = std::fs::File::open(path)?;
    // SAFETY: `Mmap::map` makes a read-only MAP_SHARED mapping: the bytes
    // are the file's page cache, not a private copy. The assumption is that
    // no one modifies or truncates the file while it is mapped (mvtap never
    // writes the files it maps). If another process does, the weights seen
    // through the map change under the running model (wrong values, which
    // safe code cannot tell apart from real ones), and reading a page that
    // truncation removed raises SIGBUS and kills the process.
    let map = unsafe { memmap2::Mmap::map(&file) }?;
    Ok(Mapped(map))
}
