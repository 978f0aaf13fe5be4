//! Prepacked weight files: every matrix already in the layout the kernels
//! read (GEMM panels, Winograd-transformed filters, bf16 tiles), so that a
//! mapped file is used in place — no packing at load, no packed copies on
//! the heap, and processes on one machine share one copy in the page cache.
//!
//! The container is a safetensors file (any safetensors reader lists it);
//! what makes it a packed file is its metadata:
//!
//! | key | value |
//! | --- | --- |
//! | `format` | `mvtap-packed` |
//! | `layout_version` | [`kernels::gemm::LAYOUT_VERSION`] of the writer |
//! | `panel`, `bf16_panel`, `bf16_depth` | the tile constants (informative) |
//! | `config` | the model configuration (JSON), as in plain files |
//! | `source`, `source_hash` | the checkpoint's file name and [`Hasher64`] hash |
//! | `packed_hash` | [`Hasher64`] of the data section (everything after the header) |
//!
//! Tensors: each packed matrix of a weight `W` is stored under
//! `W@{form}.panels` (F32, `[panels][k][PANEL]`: [`PackedB::panel_values`])
//! and `W@{form}.bf16` (BF16, `[values]`: [`PackedBf16::values`]), where the
//! form is `gemm` (a linear layer, B = W^T), `direct` (a convolution's
//! implicit GEMM) or `winograd.{xi}` (the 16 transformed filters of a 3x3
//! convolution). The packed tensors come first, each 64-byte aligned (the
//! header is padded with spaces so the data section starts on a 64-byte
//! boundary, and every packed tensor is a multiple of 64 bytes); then every
//! weight the model reads as is (biases, norms, embeddings) in f32.
//! Weights that were packed are not stored again.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use kernels::gemm::bf16::{PackedBf16, BF16_DEPTH, BF16_PANEL};
use kernels::gemm::{PackedB, LAYOUT_VERSION, PANEL};

use crate::config::ModelConfig;
pub use crate::io::safetensors::PackedFileError;

/// The `format` metadata value of a packed file.
pub const PACKED_FORMAT: &str = "mvtap-packed";

/// What a packed file says about itself.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PackedInfo {
    /// The file it was read from (empty for a buffer in memory).
    pub path: PathBuf,
    /// The source checkpoint's file name.
    pub source: String,
    /// The source checkpoint's hash (16 hex digits).
    pub source_hash: String,
    /// The data section's hash (16 hex digits), checked at load.
    pub packed_hash: String,
}

/// A 64-bit hash of a byte stream for telling damaged files apart (not a
/// cryptographic hash): four independent multiply-rotate lanes over 8-byte
/// words (xxHash64's round), so it runs at memory speed.
#[derive(Clone)]
pub struct Hasher64 {
    lanes: [u64; 4],
    pending: [u8; 32],
    pending_len: usize,
    total: u64,
}

const P1: u64 = 0x9E37_79B1_85EB_CA87;
const P2: u64 = 0xC2B2_AE3D_27D4_EB4F;
const P3: u64 = 0x1656_67B1_9E37_79F9;

impl Default for Hasher64 {
    fn default() -> Self {
        Self {
            lanes: [P1.wrapping_add(P2), P2, 0, 0u64.wrapping_sub(P1)],
            pending: [0; 32],
            pending_len: 0,
            total: 0,
        }
    }
}

impl Hasher64 {
    #[inline(always)]
    fn round(acc: u64, word: u64) -> u64 {
        acc.wrapping_add(word.wrapping_mul(P2))
            .rotate_left(31)
            .wrapping_mul(P1)
    }

    #[inline(always)]
    fn block(&mut self, b: &[u8]) {
        for (lane, w) in self.lanes.iter_mut().zip(b.chunks_exact(8)) {
            let word = u64::from_le_bytes(w.try_into().expect("8 bytes"));
            *lane = Self::round(*lane, word);
        }
    }

    /// Adds `bytes` to the stream.
    pub fn update(&mut self, mut bytes: &[u8]) {
        self.total += bytes.len() as u64;
        if self.pending_len > 0 {
            let take = (32 - self.pending_len).min(bytes.len());
            self.pending[self.pending_len..self.pending_len + take].copy_from_slice(&bytes[..take]);
            self.pending_len += take;
            bytes = &bytes[take..];
            if self.pending_len < 32 {
                return;
            }
            let block = self.pending;
            self.block(&block);
            self.pending_len = 0;
        }
        let mut blocks = bytes.chunks_exact(32);
        for b in &mut blocks {
            self.block(b);
        }
        let rest = blocks.remainder();
        self.pending[..rest.len()].copy_from_slice(rest);
        self.pending_len = rest.len();
    }

    /// The hash of everything added.
    pub fn finish(&self) -> u64 {
        let [a, b, c, d] = self.lanes;
        let mut h = a
            .rotate_left(1)
            .wrapping_add(b.rotate_left(7))
            .wrapping_add(c.rotate_left(12))
            .wrapping_add(d.rotate_left(18));
        for lane in self.lanes {
            h = (h ^ Self::round(0, lane)).wrapping_mul(P1).wrapping_add(P3);
        }
        h = h.wrapping_add(self.total);
        for &byte in &self.pending[..self.pending_len] {
            h = (h ^ u64::from(byte).wrapping_mul(P3))
                .rotate_left(11)
                .wrapping_mul(P1);
        }
        h ^= h >> 33;
        h = h.wrapping_mul(P2);
        h ^= h >> 29;
        h = h.wrapping_mul(P3);
        h ^ (h >> 32)
    }

    /// The hash of `bytes`.
    pub fn hash(bytes: &[u8]) -> u64 {
        let mut h = Self::default();
        h.update(bytes);
        h.finish()
    }
}

/// Bytes per piece of [`DataHasher`].
const HASH_PIECE: usize = 4 << 20;

/// The hash of a packed file's data section: [`Hasher64`] of the
/// [`Hasher64`] hashes (little-endian) of its 4 MiB pieces, so that the
/// pieces can be hashed in parallel at load. Streaming form, for the writer.
#[derive(Default)]
pub struct DataHasher {
    piece: Hasher64,
    in_piece: usize,
    outer: Hasher64,
}

impl DataHasher {
    /// Adds `bytes` to the stream.
    pub fn update(&mut self, mut bytes: &[u8]) {
        while !bytes.is_empty() {
            let take = (HASH_PIECE - self.in_piece).min(bytes.len());
            self.piece.update(&bytes[..take]);
            self.in_piece += take;
            bytes = &bytes[take..];
            if self.in_piece == HASH_PIECE {
                self.outer.update(&self.piece.finish().to_le_bytes());
                self.piece = Hasher64::default();
                self.in_piece = 0;
            }
        }
    }

    /// The hash of everything added.
    pub fn finish(&self) -> u64 {
        let mut outer = self.outer.clone();
        if self.in_piece > 0 {
            outer.update(&self.piece.finish().to_le_bytes());
        }
        outer.finish()
    }

    /// [`DataHasher`]'s hash of `len` bytes, piece `i` of which (bytes
    /// `i * 4 MiB ..`, at most 4 MiB) `piece(i, &mut buffer)` hashes, the
    /// pieces in parallel where threads are on.
    fn of_pieces<E: Send>(
        len: usize,
        piece: impl Fn(usize, &mut Vec<u8>) -> Result<u64, E> + Sync,
    ) -> Result<u64, E> {
        let pieces = len.div_ceil(HASH_PIECE);
        #[cfg(feature = "threads")]
        let hashes: Vec<u64> = {
            use rayon::prelude::*;
            (0..pieces)
                .into_par_iter()
                .map_init(Vec::new, |buf, i| piece(i, buf))
                .collect::<Result<_, E>>()?
        };
        #[cfg(not(feature = "threads"))]
        let hashes: Vec<u64> = {
            let mut buf = Vec::new();
            (0..pieces)
                .map(|i| piece(i, &mut buf))
                .collect::<Result<_, E>>()?
        };
        let mut outer = Hasher64::default();
        for h in hashes {
            outer.update(&h.to_le_bytes());
        }
        Ok(outer.finish())
    }

    /// The hash of `data` (in parallel where threads are on).
    pub fn hash(data: &[u8]) -> u64 {
        let piece = |i: usize, _: &mut Vec<u8>| {
            let start = i * HASH_PIECE;
            let end = (start + HASH_PIECE).min(data.len());
            Ok::<u64, std::convert::Infallible>(Hasher64::hash(&data[start..end]))
        };
        match Self::of_pieces(data.len(), piece) {
            Ok(h) => h,
            Err(e) => match e {},
        }
    }

    /// The hash of `len` bytes of `file` from `offset`, read with
    /// positioned reads (in parallel where threads are on). Reading rather
    /// than touching a mapping keeps the pages out of this process's
    /// resident memory (they stay in the page cache for the mapping).
    #[cfg(unix)]
    pub fn hash_file_range(file: &std::fs::File, offset: u64, len: usize) -> std::io::Result<u64> {
        use std::os::unix::fs::FileExt;
        Self::of_pieces(len, |i, buf| {
            let start = i * HASH_PIECE;
            let n = HASH_PIECE.min(len - start);
            buf.resize(n, 0);
            file.read_exact_at(buf, offset + start as u64)?;
            Ok(Hasher64::hash(buf))
        })
    }
}

/// The hash of a whole file ([`Hasher64`]), read in 1 MiB pieces.
pub fn hash_file(path: &Path) -> std::io::Result<u64> {
    use std::io::Read;
    let mut f = std::fs::File::open(path)?;
    let mut buf = vec![0u8; 1 << 20];
    let mut h = Hasher64::default();
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            return Ok(h.finish());
        }
        h.update(&buf[..n]);
    }
}

/// One packed matrix to write: its name base (`W@form`) and the packing.
pub type PackedEntry = (String, PackedB);

/// The tensor name suffixes of a packing's two forms.
pub(crate) const PANELS: &str = ".panels";
pub(crate) const BF16: &str = ".bf16";

/// What [`write_packed`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PackSummary {
    /// Packed matrices (each with its f32 panels and bf16 tiles).
    pub packed: usize,
    /// Tensors stored as they are.
    pub plain: usize,
    /// Bytes of the file.
    pub bytes: u64,
    /// The data section's hash.
    pub packed_hash: u64,
}

/// Bytes of `values` as they lie in memory (little-endian on every target
/// mvtap maps files on).
fn le_bytes<T: bytemuck::NoUninit>(values: &[T]) -> &[u8] {
    bytemuck::cast_slice(values)
}

/// Writes a packed file to `path`: the `packed` matrices (their f32 panels
/// and bf16 tiles) and the `plain` f32 tensors, with `config` and the
/// source's name and hash. Written to a temporary file beside `path` and
/// renamed, so a failed write leaves no partial file under that name.
pub fn write_packed(
    path: &Path,
    packed: &[PackedEntry],
    plain: &[(String, Vec<usize>, &[f32])],
    config: &ModelConfig,
    source: &str,
    source_hash: u64,
) -> std::io::Result<PackSummary> {
    let other = |m: String| std::io::Error::new(std::io::ErrorKind::InvalidInput, m);
    // (name, dtype, shape, bytes) in file order.
    let mut tensors: Vec<(String, &str, Vec<usize>, &[u8])> = Vec::new();
    for (base, b) in packed {
        let panels = le_bytes(b.panel_values());
        let tiles = le_bytes(b.bf16_packing().values());
        for (len, what) in [(panels.len(), "panels"), (tiles.len(), "tiles")] {
            if len % 64 != 0 {
                return Err(other(format!(
                    "{base}: {what} of {len} bytes are not whole 64-byte lines"
                )));
            }
        }
        let shape = vec![b.n().div_ceil(PANEL), b.k(), PANEL];
        tensors.push((format!("{base}{PANELS}"), "F32", shape, panels));
        let tiles_len = PackedBf16::tile_len(b.k(), b.n());
        tensors.push((format!("{base}{BF16}"), "BF16", vec![tiles_len], tiles));
    }
    for (name, shape, data) in plain {
        tensors.push((name.clone(), "F32", shape.clone(), le_bytes(data)));
    }
    // The f32 panels first, then the bf16 tiles, then the plain tensors: a
    // mode's pages lie together (the exact mode reads no tile, the fast mode
    // few panels), so the kernel's fault-around maps few unread pages.
    tensors.sort_by_key(|(name, ..)| match name {
        n if n.contains('@') && n.ends_with(PANELS) => 0,
        n if n.contains('@') => 1,
        _ => 2,
    });
    let mut hasher = DataHasher::default();
    let mut header = serde_json::Map::new();
    let mut offset = 0usize;
    for (name, dtype, shape, bytes) in &tensors {
        hasher.update(bytes);
        header.insert(
            name.clone(),
            serde_json::json!({
                "dtype": dtype,
                "shape": shape,
                "data_offsets": [offset, offset + bytes.len()],
            }),
        );
        offset += bytes.len();
    }
    let packed_hash = hasher.finish();
    let config_json = serde_json::to_string(config).map_err(|e| other(e.to_string()))?;
    let meta: HashMap<&str, String> = HashMap::from([
        ("format", PACKED_FORMAT.to_string()),
        ("layout_version", LAYOUT_VERSION.to_string()),
        ("panel", PANEL.to_string()),
        ("bf16_panel", BF16_PANEL.to_string()),
        ("bf16_depth", BF16_DEPTH.to_string()),
        ("config", config_json),
        ("source", source.to_string()),
        ("source_hash", format!("{source_hash:016x}")),
        ("packed_hash", format!("{packed_hash:016x}")),
    ]);
    header.insert(
        "__metadata__".into(),
        serde_json::to_value(meta).map_err(|e| other(e.to_string()))?,
    );
    let mut json = serde_json::to_vec(&header).map_err(|e| other(e.to_string()))?;
    // The data section starts on a 64-byte boundary: pad the header with
    // spaces (safetensors allows trailing whitespace in the header).
    while (8 + json.len()) % 64 != 0 {
        json.push(b' ');
    }
    crate::io::output::write_atomic(path, |out| {
        out.write_all(&(json.len() as u64).to_le_bytes())?;
        out.write_all(&json)?;
        for (_, _, _, bytes) in &tensors {
            out.write_all(bytes)?;
        }
        Ok(())
    })?;
    Ok(PackSummary {
        packed: packed.len(),
        plain: plain.len(),
        bytes: (8 + json.len() + offset) as u64,
        packed_hash,
    })
}

/// Whether safetensors metadata marks a packed file.
pub(crate) fn is_packed(meta: &HashMap<String, String>) -> bool {
    meta.get("format").map(String::as_str) == Some(PACKED_FORMAT)
}

/// Checks a packed file's metadata and data hash (`data_hash` computes the
/// data section's [`DataHasher`] hash) and returns what it says about
/// itself.
pub(crate) fn check(
    meta: &HashMap<String, String>,
    data_hash: impl FnOnce() -> std::io::Result<u64>,
    path: &Path,
) -> Result<PackedInfo, PackedFileError> {
    let get = |key: &'static str| {
        meta.get(key).ok_or(PackedFileError::Metadata {
            key,
            reason: "absent".into(),
        })
    };
    let version = get("layout_version")?;
    if version.parse::<u32>().ok() != Some(LAYOUT_VERSION) {
        return Err(PackedFileError::LayoutVersion {
            found: version.clone(),
            expected: LAYOUT_VERSION,
        });
    }
    let recorded = get("packed_hash")?;
    let found = data_hash().map_err(|e| PackedFileError::Metadata {
        key: "packed_hash",
        reason: format!("the data could not be read to check it: {e}"),
    })?;
    if u64::from_str_radix(recorded, 16).ok() != Some(found) {
        return Err(PackedFileError::Hash {
            recorded: recorded.clone(),
            found,
        });
    }
    get("config")?;
    Ok(PackedInfo {
        path: path.to_path_buf(),
        source: meta.get("source").cloned().unwrap_or_default(),
        source_hash: get("source_hash")?.clone(),
        packed_hash: recorded.clone(),
    })
}

/// The first field (JSON key path) where `a` and `b` differ, if any.
#[cfg_attr(not(feature = "mmap"), allow(dead_code))]
pub(crate) fn config_difference(a: &ModelConfig, b: &ModelConfig) -> Option<String> {
    let (a, b) = (serde_json::to_value(a).ok()?, serde_json::to_value(b).ok()?);
    match (a.as_object(), b.as_object()) {
        (Some(x), Some(y)) => x
            .iter()
            .find(|(k, v)| y.get(*k) != Some(v))
            .map(|(k, _)| k.clone())
            .or_else(|| y.keys().find(|k| !x.contains_key(*k)).cloned()),
        _ => (a != b).then(|| "config".to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hash_does_not_depend_on_how_the_stream_is_cut() {
        let bytes: Vec<u8> = (0..1000u32).map(|i| (i * 7 + i / 13) as u8).collect();
        let whole = Hasher64::hash(&bytes);
        for cut in [0, 1, 7, 31, 32, 33, 65, 999, 1000] {
            let mut h = Hasher64::default();
            h.update(&bytes[..cut]);
            h.update(&bytes[cut..]);
            assert_eq!(h.finish(), whole, "cut at {cut}");
        }
        // One flipped bit anywhere changes it; so does the length.
        for at in [0, 31, 32, 500, 999] {
            let mut b = bytes.clone();
            b[at] ^= 4;
            assert_ne!(Hasher64::hash(&b), whole, "bit at {at}");
        }
        assert_ne!(Hasher64::hash(&bytes[..999]), whole);
        assert_ne!(Hasher64::hash(&[]), Hasher64::hash(&[0]));
    }

    #[test]
    fn the_data_hash_streamed_equals_the_data_hash_in_pieces() {
        // Around the piece size: 0, 1, one piece -1, +0, +1, two pieces +1.
        let p = HASH_PIECE;
        let bytes: Vec<u8> = (0..2 * p + 1).map(|i| (i ^ (i >> 11)) as u8).collect();
        for len in [0, 1, p - 1, p, p + 1, 2 * p + 1] {
            let data = &bytes[..len];
            let mut streamed = DataHasher::default();
            for part in data.chunks(1_000_003) {
                streamed.update(part);
            }
            assert_eq!(streamed.finish(), DataHasher::hash(data), "len {len}");
        }
        let dir = std::env::temp_dir().join(format!("mvtap-hash-{}", std::process::id()));
        std::fs::write(&dir, &bytes).unwrap();
        let f = std::fs::File::open(&dir).unwrap();
        let h = DataHasher::hash_file_range(&f, 5, p + 2).unwrap();
        std::fs::remove_file(&dir).unwrap();
        assert_eq!(h, DataHasher::hash(&bytes[5..p + 7]));
    }
}
