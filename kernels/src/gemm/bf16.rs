//! bf16 operands with f32 accumulation: the fast mode's GEMM.
//!
//! B is packed (once, from the f32 packing) into the pair-interleaved tile
//! layout that both AMX (`tdpbf16ps`) and AVX512-BF16 (`vdpbf16ps`) read;
//! A is rounded to bf16 (round to nearest, ties to even) as it is packed.
//! Products of two bf16 values are exact in f32, so the only roundings are
//! the two input roundings and the f32 accumulation.

use super::packed::PackedB;
use super::shared::{LayoutError, SharedBytes};
use crate::activation::Activation;

/// Columns per bf16 panel: two 16-column tiles.
pub const BF16_PANEL: usize = 32;
/// Depth per block: one 64-byte tile row holds 32 bf16 values.
pub const BF16_DEPTH: usize = 32;
/// Values in one 16-column half of a panel's depth block
/// (`[16 pairs][16 columns][2]`).
const HALF: usize = 16 * 16 * 2;

/// `x` rounded to bf16 (nearest, ties to even), as its bit pattern. NaN stays
/// a (quiet) NaN; infinities and signed zeros are kept.
#[inline]
pub fn to_bf16(x: f32) -> u16 {
    let bits = x.to_bits();
    if x.is_nan() {
        return ((bits >> 16) as u16) | 0x0040;
    }
    let round = 0x7fff + ((bits >> 16) & 1);
    (bits.wrapping_add(round) >> 16) as u16
}

/// The f32 value of a bf16 bit pattern (exact).
#[inline]
pub fn bf16_to_f32(b: u16) -> f32 {
    f32::from_bits((b as u32) << 16)
}

/// Rounds `src` to bf16 into `dst` (the same length), as [`to_bf16`] does
/// (vectorised where the CPU has AVX512-BF16, which also flushes subnormal
/// inputs to zero, as the bf16 units themselves do).
pub fn to_bf16_slice(src: &[f32], dst: &mut [u16]) {
    assert_eq!(src.len(), dst.len(), "to_bf16_slice: lengths differ");
    #[cfg(target_arch = "x86_64")]
    if super::bf16_x86::round_slice(src, dst) {
        return;
    }
    for (d, &s) in dst.iter_mut().zip(src) {
        *d = to_bf16(s);
    }
}

/// Copies a run of at most 32 bf16 values (`src` and `dst` the same
/// length): one masked vector move where the CPU has AVX-512BW.
#[inline]
pub(crate) fn copy_short(dst: &mut [u16], src: &[u16]) {
    #[cfg(target_arch = "x86_64")]
    return super::bf16_x86::copy_short(dst, src);
    #[cfg(not(target_arch = "x86_64"))]
    dst.copy_from_slice(src);
}

/// `x` rounded through bf16 and back.
#[inline]
pub fn round_bf16(x: f32) -> f32 {
    bf16_to_f32(to_bf16(x))
}

/// A zeroed run of `len` bf16 values starting on a 64-byte boundary (a
/// cache line): the tile loads read 64-byte rows, and a row split across two
/// lines costs them about half their speed. Safe code: the vector is
/// over-allocated and the run starts at the first aligned element.
#[derive(Debug)]
pub(crate) struct AlignedBf16 {
    buf: Vec<u16>,
    off: usize,
    len: usize,
}

impl AlignedBf16 {
    /// `len` zeros.
    pub(crate) fn zeroed(len: usize) -> Self {
        let buf = vec![0u16; len + 31];
        // At most 31 elements for a 2-byte-aligned pointer; should the
        // platform not tell, start at 0 (correct, only slower).
        let off = Some(buf.as_ptr().align_offset(64))
            .filter(|&o| o <= 31)
            .unwrap_or(0);
        Self { buf, off, len }
    }

    pub(crate) fn as_slice(&self) -> &[u16] {
        &self.buf[self.off..self.off + self.len]
    }

    pub(crate) fn as_mut_slice(&mut self) -> &mut [u16] {
        &mut self.buf[self.off..self.off + self.len]
    }
}

impl Clone for AlignedBf16 {
    fn clone(&self) -> Self {
        // A new allocation has its own aligned start: copy the run, not the
        // vector.
        let mut c = Self::zeroed(self.len);
        c.as_mut_slice().copy_from_slice(self.as_slice());
        c
    }
}

impl PartialEq for AlignedBf16 {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}

/// B (`k` x `n`) as bf16 in [`BF16_PANEL`]-column panels of
/// [`BF16_DEPTH`]-deep blocks; each block holds two 16-column halves laid out
/// `[k / 2][16 columns][2]` (the two values of a depth pair side by side, as
/// the dot-product instructions want them). Zero-padded in `k` and `n`.
#[derive(Clone, Debug)]
pub struct PackedBf16 {
    data: Tiles,
    k: usize,
    n: usize,
}

/// Where the bf16 tiles live.
#[derive(Clone, Debug)]
enum Tiles {
    /// Made here, on the heap.
    Owned(AlignedBf16),
    /// Borrowed (a mapped prepacked file); checked to be 2-byte aligned and
    /// [`PackedBf16::tile_len`] values long. The file aligns them to 64 bytes
    /// as the tile loads prefer; another alignment is only slower.
    Shared(SharedBytes),
}

impl Tiles {
    #[inline]
    fn as_slice(&self) -> &[u16] {
        match self {
            Tiles::Owned(a) => a.as_slice(),
            Tiles::Shared(s) => s.cast(),
        }
    }
}

impl PartialEq for PackedBf16 {
    fn eq(&self, other: &Self) -> bool {
        self.k == other.k && self.n == other.n && self.data.as_slice() == other.data.as_slice()
    }
}

impl PackedBf16 {
    /// Packs B given element-wise: `at(k, n)` (rounded to bf16).
    pub fn from_fn(k: usize, n: usize, at: impl Fn(usize, usize) -> f32) -> Self {
        let (panels, blocks) = (n.div_ceil(BF16_PANEL), k.div_ceil(BF16_DEPTH));
        let mut packed = AlignedBf16::zeroed(panels * blocks * 2 * HALF);
        let data = packed.as_mut_slice();
        for kk in 0..k {
            let (kb, pair, e) = (kk / BF16_DEPTH, (kk % BF16_DEPTH) / 2, kk % 2);
            for j in 0..n {
                let (p, h, c) = (j / BF16_PANEL, (j % BF16_PANEL) / 16, j % 16);
                let at_block = ((p * blocks + kb) * 2 + h) * HALF;
                data[at_block + pair * 32 + c * 2 + e] = to_bf16(at(kk, j));
            }
        }
        Self {
            data: Tiles::Owned(packed),
            k,
            n,
        }
    }

    /// bf16 values the tiles of a `k` x `n` B take (the length of
    /// [`Self::values`]).
    pub fn tile_len(k: usize, n: usize) -> usize {
        n.div_ceil(BF16_PANEL) * k.div_ceil(BF16_DEPTH) * 2 * HALF
    }

    /// B (`k` x `n`) from tiles made earlier: `tiles` holds
    /// [`Self::values`]' little-endian bytes, read in place (length and
    /// alignment checked here).
    pub fn from_shared(k: usize, n: usize, tiles: SharedBytes) -> Result<Self, LayoutError> {
        let want = Self::tile_len(k, n);
        match tiles.try_cast::<u16>() {
            Some(v) if v.len() == want => Ok(Self {
                data: Tiles::Shared(tiles),
                k,
                n,
            }),
            Some(v) => Err(LayoutError(format!(
                "bf16 tiles of a {k}x{n} matrix are {want} values, found {}",
                v.len()
            ))),
            None => Err(LayoutError(format!(
                "bf16 tiles of a {k}x{n} matrix: {} bytes that are not whole aligned bf16 values",
                tiles.bytes().len()
            ))),
        }
    }

    /// Every panel's tiles in order, as bf16 bit patterns (what
    /// [`Self::from_shared`] reads back).
    pub fn values(&self) -> &[u16] {
        self.data.as_slice()
    }

    /// The bf16 copy of an f32 packing.
    pub fn from_packed(b: &PackedB) -> Self {
        Self::from_fn(b.k(), b.n(), |kk, j| b.at(kk, j))
    }

    /// Inner dimension (rows of B).
    pub fn k(&self) -> usize {
        self.k
    }

    /// Columns of B.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Depth blocks per panel.
    pub fn blocks(&self) -> usize {
        self.k.div_ceil(BF16_DEPTH)
    }

    /// Number of panels.
    pub fn panels(&self) -> usize {
        self.n.div_ceil(BF16_PANEL)
    }

    /// Panel `p`: `blocks()` depth blocks of two halves.
    pub fn panel(&self, p: usize) -> &[u16] {
        let len = self.blocks() * 2 * HALF;
        &self.data.as_slice()[p * len..(p + 1) * len]
    }

    /// Heap bytes held (none for borrowed tiles).
    pub fn bytes(&self) -> usize {
        match &self.data {
            Tiles::Owned(a) => a.buf.len() * std::mem::size_of::<u16>(),
            Tiles::Shared(_) => 0,
        }
    }
}

/// The reference the bf16 kernels are held against:
/// `out[i][j] = act(sum_k bf16(a[i][k]) bf16(b(k, j)) + bias[j])` (+ old
/// `out` when accumulating), products and sums in f64. `a` is `[m][k]`,
/// `out` `[m][n]`.
pub fn gemm_bf16_scalar(
    a: &[f32],
    b: impl Fn(usize, usize) -> f32,
    m: usize,
    k: usize,
    n: usize,
    bias: Option<&[f32]>,
    act: Activation,
    accumulate: bool,
    out: &mut [f32],
) {
    for i in 0..m {
        for j in 0..n {
            let mut s = bias.map_or(0.0, |b| b[j] as f64);
            for p in 0..k {
                s += round_bf16(a[i * k + p]) as f64 * round_bf16(b(p, j)) as f64;
            }
            let v = act.apply_scalar(s as f32);
            let o = &mut out[i * n + j];
            *o = if accumulate { *o + v } else { v };
        }
    }
}
