//! The right-hand operand of [`super::gemm`], packed once into column panels.

use std::sync::OnceLock;

use super::bf16::PackedBf16;
use super::shared::{LayoutError, SharedBytes};

/// Columns per packed panel. Every ISA's microkernel covers a panel with
/// whole tiles (AVX-512: one 64-wide tile, 8-lane ISAs: four 16-wide ones),
/// so one packing serves every dispatch level.
pub const PANEL: usize = 64;

/// B (`k` x `n`) in `PANEL`-column panels: panel `p` holds columns
/// `p*PANEL ..` as `[k][PANEL]` rows, zero-padded past `n`. The fast mode's
/// bf16 copy is made from it on first use (only where the CPU runs it),
/// unless it came with the panels ([`PackedB::from_shared`]).
#[derive(Clone, Debug)]
pub struct PackedB {
    data: Panels,
    k: usize,
    n: usize,
    bf16: OnceLock<PackedBf16>,
}

/// Where the f32 panels live.
#[derive(Clone, Debug)]
enum Panels {
    /// Packed here, on the heap.
    Owned(Vec<f32>),
    /// Borrowed (a mapped prepacked file); checked to be 4-byte aligned and
    /// `panels * k * PANEL` values long.
    Shared(SharedBytes),
}

impl Panels {
    #[inline]
    fn as_slice(&self) -> &[f32] {
        match self {
            Panels::Owned(v) => v,
            Panels::Shared(s) => s.cast(),
        }
    }
}

impl PartialEq for PackedB {
    fn eq(&self, other: &Self) -> bool {
        self.k == other.k && self.n == other.n && self.data.as_slice() == other.data.as_slice()
    }
}

impl PackedB {
    fn build(k: usize, n: usize, at: impl Fn(usize, usize) -> f32) -> Self {
        let panels = n.div_ceil(PANEL);
        let mut data = vec![0f32; panels * k * PANEL];
        for p in 0..panels {
            let cols = PANEL.min(n - p * PANEL);
            for kk in 0..k {
                let row = &mut data[(p * k + kk) * PANEL..][..cols];
                for (j, v) in row.iter_mut().enumerate() {
                    *v = at(kk, p * PANEL + j);
                }
            }
        }
        Self {
            data: Panels::Owned(data),
            k,
            n,
            bf16: OnceLock::new(),
        }
    }

    /// f32 values the panels of a `k` x `n` B take (the length of
    /// [`Self::panel_values`]).
    pub fn panel_len(k: usize, n: usize) -> usize {
        n.div_ceil(PANEL) * k * PANEL
    }

    /// B (`k` x `n`) from panels packed earlier (a prepacked weight file):
    /// `panels` holds [`Self::panel_values`]' little-endian bytes, `bf16`
    /// (when given) [`PackedBf16::values`]'. Both are read in place; their
    /// lengths and alignment are checked here.
    pub fn from_shared(
        k: usize,
        n: usize,
        panels: SharedBytes,
        bf16: Option<SharedBytes>,
    ) -> Result<Self, LayoutError> {
        let want = Self::panel_len(k, n);
        match panels.try_cast::<f32>() {
            Some(v) if v.len() == want => {}
            Some(v) => {
                return Err(LayoutError(format!(
                    "f32 panels of a {k}x{n} matrix are {want} values, found {}",
                    v.len()
                )))
            }
            None => {
                return Err(LayoutError(format!(
                "f32 panels of a {k}x{n} matrix: {} bytes that are not whole aligned f32 values",
                panels.bytes().len()
            )))
            }
        }
        let packed = OnceLock::new();
        if let Some(b) = bf16 {
            let _ = packed.set(PackedBf16::from_shared(k, n, b)?);
        }
        Ok(Self {
            data: Panels::Shared(panels),
            k,
            n,
            bf16: packed,
        })
    }

    /// Every panel's values in order (what [`Self::from_shared`] reads back).
    pub fn panel_values(&self) -> &[f32] {
        self.data.as_slice()
    }

    /// The bf16 copy the fast mode reads, made now if it was not yet (for
    /// writing it out; any CPU can make it).
    pub fn bf16_packing(&self) -> &PackedBf16 {
        self.bf16.get_or_init(|| PackedBf16::from_packed(self))
    }

    /// Packs a linear layer's weight `w` (`[n][k]`, PyTorch's `[out][in]`):
    /// B = w^T.
    pub fn from_weight(w: &[f32], n: usize, k: usize) -> Self {
        assert_eq!(w.len(), n * k, "PackedB: weight is not {n}x{k}");
        Self::build(k, n, |kk, j| w[j * k + kk])
    }

    /// Packs a row-major `[k][n]` matrix.
    pub fn from_rows(b: &[f32], k: usize, n: usize) -> Self {
        assert_eq!(b.len(), k * n, "PackedB: matrix is not {k}x{n}");
        Self::build(k, n, |kk, j| b[kk * n + j])
    }

    /// Packs B given element-wise: `at(k, n)`.
    pub fn from_fn(k: usize, n: usize, at: impl Fn(usize, usize) -> f32) -> Self {
        Self::build(k, n, at)
    }

    /// Inner dimension (rows of B).
    pub fn k(&self) -> usize {
        self.k
    }

    /// Columns of B (outputs).
    pub fn n(&self) -> usize {
        self.n
    }

    /// Heap bytes held by the packed copies (f32, and bf16 once the fast
    /// mode made it); borrowed panels count nothing.
    pub fn bytes(&self) -> usize {
        let f32_bytes = match &self.data {
            Panels::Owned(v) => v.len() * std::mem::size_of::<f32>(),
            Panels::Shared(_) => 0,
        };
        f32_bytes + self.bf16.get().map_or(0, PackedBf16::bytes)
    }

    /// Element (`kk`, `j`) of B.
    pub(crate) fn at(&self, kk: usize, j: usize) -> f32 {
        self.panel(j / PANEL)[kk * PANEL + j % PANEL]
    }

    /// The bf16 copy, made on first call (only the x86_64 bf16 units read
    /// it).
    #[cfg(target_arch = "x86_64")]
    pub(crate) fn bf16(&self) -> &PackedBf16 {
        self.bf16_packing()
    }

    /// Panel `p`, `[k][PANEL]`.
    pub(crate) fn panel(&self, p: usize) -> &[f32] {
        &self.data.as_slice()[p * self.k * PANEL..(p + 1) * self.k * PANEL]
    }

    /// Number of panels.
    pub(crate) fn panels(&self) -> usize {
        self.n.div_ceil(PANEL)
    }
}
