//! The right-hand operand of [`super::gemm`], packed once into column panels.

use std::sync::OnceLock;

use super::bf16::PackedBf16;

/// Columns per packed panel. Every ISA's microkernel covers a panel with
/// whole tiles (AVX-512: one 64-wide tile, 8-lane ISAs: four 16-wide ones),
/// so one packing serves every dispatch level.
pub const PANEL: usize = 64;

/// B (`k` x `n`) in `PANEL`-column panels: panel `p` holds columns
/// `p*PANEL ..` as `[k][PANEL]` rows, zero-padded past `n`. The fast mode's
/// bf16 copy is made from it on first use (only where the CPU runs it).
#[derive(Clone, Debug, PartialEq)]
pub struct PackedB {
    data: Vec<f32>,
    k: usize,
    n: usize,
    bf16: OnceLock<PackedBf16>,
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
            data,
            k,
            n,
            bf16: OnceLock::new(),
        }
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

    /// Bytes held by the packed copies (f32, and bf16 once the fast mode
    /// made it).
    pub fn bytes(&self) -> usize {
        self.data.len() * std::mem::size_of::<f32>() + self.bf16.get().map_or(0, PackedBf16::bytes)
    }

    /// Element (`kk`, `j`) of B.
    pub(crate) fn at(&self, kk: usize, j: usize) -> f32 {
        self.panel(j / PANEL)[kk * PANEL + j % PANEL]
    }

    /// The bf16 copy, made on first call (only the x86_64 bf16 units read
    /// it).
    #[cfg(target_arch = "x86_64")]
    pub(crate) fn bf16(&self) -> &PackedBf16 {
        self.bf16.get_or_init(|| PackedBf16::from_packed(self))
    }

    /// Panel `p`, `[k][PANEL]`.
    pub(crate) fn panel(&self, p: usize) -> &[f32] {
        &self.data[p * self.k * PANEL..(p + 1) * self.k * PANEL]
    }

    /// Number of panels.
    pub(crate) fn panels(&self) -> usize {
        self.n.div_ceil(PANEL)
    }
}
