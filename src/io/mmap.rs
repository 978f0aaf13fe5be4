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

impl AsRef<[u8]> for Mapped {
    fn as_ref(&self) -> &[u8] {
        &self.0
    }
}

impl std::fmt::Debug for Mapped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Mapped({} bytes)", self.0.len())
    }
}

impl Mapped {
    /// Hands the pages read so far back to the page cache: they leave this
    /// process's resident memory, and a later read maps them in again with
    /// the same bytes. Used once the model has packed its copies of the
    /// weights, so that the file's pages are not counted twice.
    pub fn release_resident_pages(&self) {
        // SAFETY: MADV_DONTNEED on a read-only MAP_SHARED file mapping only
        // drops this process's page-table entries; the next access faults
        // the page in from the page cache (the file's bytes, unchanged), so
        // no reader sees different data. (On private anonymous memory it
        // would zero pages; this mapping is neither private nor anonymous.)
        // Failure only means the pages stay resident.
        let _ = unsafe { self.0.unchecked_advise(memmap2::UncheckedAdvice::DontNeed) };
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
