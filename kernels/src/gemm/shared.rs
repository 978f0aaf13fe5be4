//! Packed operands borrowed from bytes someone else owns (a memory-mapped
//! prepacked weight file): the kernels read them in place, so several
//! processes mapping one file share one copy of the weights in the page
//! cache, and nothing is copied at load.

use std::sync::Arc;

/// The owner of borrowed bytes (a file mapping, or a buffer in memory). The
/// bytes must not move or change while the owner lives: a memory map and a
/// `Vec<u8>` behind an `Arc` both satisfy that.
pub type ByteOwner = Arc<dyn AsRef<[u8]> + Send + Sync>;

/// Why borrowed bytes cannot serve as a packed operand.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LayoutError(pub String);

impl std::fmt::Display for LayoutError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for LayoutError {}

/// A byte range of a [`ByteOwner`], checked once to lie inside it and to be
/// aligned for the element type it is read as.
#[derive(Clone)]
pub struct SharedBytes {
    owner: ByteOwner,
    start: usize,
    len: usize,
}

impl std::fmt::Debug for SharedBytes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SharedBytes({}..{})", self.start, self.start + self.len)
    }
}

impl SharedBytes {
    /// `len` bytes of `owner` from `start`.
    pub fn new(owner: ByteOwner, start: usize, len: usize) -> Result<Self, LayoutError> {
        let total = (*owner).as_ref().len();
        if start.checked_add(len).is_none_or(|end| end > total) {
            return Err(LayoutError(format!(
                "bytes {start}..+{len} lie outside the {total}-byte buffer"
            )));
        }
        Ok(Self { owner, start, len })
    }

    /// The bytes.
    #[inline]
    pub fn bytes(&self) -> &[u8] {
        &(*self.owner).as_ref()[self.start..self.start + self.len]
    }

    /// The bytes as `T` values; `None` when the length or the address does
    /// not fit `T` (checked by bytemuck).
    pub(crate) fn try_cast<T: bytemuck::AnyBitPattern>(&self) -> Option<&[T]> {
        bytemuck::try_cast_slice(self.bytes()).ok()
    }

    /// The bytes as `T` values, for a range [`Self::try_cast`] accepted when
    /// it was wrapped (the owner's bytes do not move, so it still fits).
    #[inline]
    pub(crate) fn cast<T: bytemuck::AnyBitPattern>(&self) -> &[T] {
        bytemuck::cast_slice(self.bytes())
    }
}
