//! The packed GEMM: fixed row blocks per task, K blocks of `KC`, one panel
//! of B at a time, `MR` x panel register tiles.

use super::packed::{PackedB, PANEL};
use super::Precision;
use crate::activation::Activation;
use crate::simd::{dispatch, map_in_place, Isa, Lanewise, Level, SimdOp};
use seq_macro::seq;

/// Rows per register tile.
pub const MR: usize = 6;
/// Rows per task, the unit of threading, at most: a product whose tasks
/// of `MC` rows would load the threads unevenly takes smaller ones (whole
/// register tiles). No output's arithmetic depends on which rows share its
/// task, so results are the same for any thread count.
pub const MC: usize = 96;
/// The widest strip [`micro`] runs, in vectors (AVX-512: 4 x 16 lanes,
/// one whole panel).
const MAX_NV: usize = 4;
/// Depth of one K block: a panel's block (KC x PANEL f32 = 32 KiB) stays in L1.
pub(crate) const KC: usize = 128;
/// Panels per column group (see [`Task::run_nv`]): a group's C block of
/// MC x 384 f32 (147 KiB) and its B blocks (192 KiB) share L2.
const NC_PANELS: usize = 6;
/// Columns per column group.
pub(crate) const NC: usize = NC_PANELS * PANEL;

/// The left operand of [`gemm`]: anything that can pack `MR` rows of a
/// K range.
pub trait ASource: Sync {
    /// Rows M.
    fn rows(&self) -> usize;
    /// Columns K.
    fn depth(&self) -> usize;
    /// Writes rows `r0..r0 + rows` (zero past [`ASource::rows`]) and
    /// columns `k0..k0 + kc` to `dst[r * kc + k]` (row-major, so sources
    /// copy contiguous runs).
    fn pack(&self, r0: usize, rows: usize, k0: usize, kc: usize, dst: &mut [f32]);

    /// For the bf16 GEMM: writes rows `r0..r0 + 32` already rounded to bf16
    /// in its A layout (row `r`, column `k` at
    /// `dst[(k / 32) * 1024 + r * 32 + k % 32]`, zero past the rows and the
    /// depth; `dst` may run past the blocks, and what lies there is not
    /// read) and returns true; or returns false, and the GEMM packs f32
    /// rows with [`ASource::pack`] and rounds them itself. Sources that hold
    /// bf16 copies of their data skip that pass.
    fn pack_bf16(&self, _r0: usize, _dst: &mut [u16]) -> bool {
        false
    }
}

/// A row-major matrix with row stride `ld` as an [`ASource`].
pub struct RowMajor<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    ld: usize,
}

impl<'a> RowMajor<'a> {
    /// `rows` x `cols`, row `i` at `data[i * ld..]`.
    pub fn new(data: &'a [f32], rows: usize, cols: usize, ld: usize) -> Self {
        assert!(ld >= cols, "RowMajor: stride {ld} < {cols} columns");
        if rows > 0 {
            assert!(
                data.len() >= (rows - 1) * ld + cols,
                "RowMajor: {} values cannot hold {rows}x{cols} with stride {ld}",
                data.len()
            );
        }
        Self {
            data,
            rows,
            cols,
            ld,
        }
    }
}

impl ASource for RowMajor<'_> {
    fn rows(&self) -> usize {
        self.rows
    }
    fn depth(&self) -> usize {
        self.cols
    }
    fn pack(&self, r0: usize, rows: usize, k0: usize, kc: usize, dst: &mut [f32]) {
        for (r, d) in dst[..kc * rows].chunks_exact_mut(kc).enumerate() {
            if r0 + r < self.rows {
                d.copy_from_slice(&self.data[(r0 + r) * self.ld + k0..][..kc]);
            } else {
                d.fill(0.0);
            }
        }
    }
    fn pack_bf16(&self, r0: usize, dst: &mut [u16]) -> bool {
        #[cfg(target_arch = "x86_64")]
        return super::bf16_x86::round_rows(self.data, self.ld, self.rows, self.cols, r0, dst);
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = (r0, dst);
            false
        }
    }
}

/// What [`gemm`] does around the product.
#[derive(Clone, Copy, Debug)]
pub struct Epilogue<'a> {
    /// Added to every row (`[n]`).
    pub bias: Option<&'a [f32]>,
    /// Applied to `A B + bias`.
    pub act: Activation,
    /// Add the result to `out` instead of overwriting it (only with
    /// `act == None`).
    pub accumulate: bool,
}

/// `out[i][j] = act(sum_k A[i][k] B[k][j] + bias[j])` (+ old `out[i][j]`
/// when accumulating) for the `A.rows()` rows of `out` (row stride `ldc`),
/// in f32 or, with [`Precision::Fast`] where [`super::fast_unit_kind`] finds
/// a unit, with bf16 operands.
pub fn gemm(
    a: &impl ASource,
    b: &PackedB,
    out: &mut [f32],
    ldc: usize,
    epi: Epilogue,
    precision: Precision,
) {
    product(a, b, out, ldc, epi, precision, Split::Threads);
}

/// How a product's row blocks are run.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Split {
    /// Spread over the threads, in blocks of [`task_rows`].
    Threads,
    /// On the calling thread, in blocks of [`MC`].
    Caller,
}

impl Split {
    /// Runs `f(first row, rows, the block's output)` for each row block of
    /// an `m`-row product (row blocks a multiple of `granule` rows) whose
    /// output rows have stride `ldc`.
    pub(super) fn for_each_block(
        self,
        out: &mut [f32],
        m: usize,
        ldc: usize,
        granule: usize,
        f: impl Fn(usize, usize, &mut [f32]) + Sync + Send,
    ) {
        match self {
            Split::Threads => {
                let mc = task_rows(m, crate::par::threads(), granule);
                crate::par::for_each_chunk(out, mc * ldc, |block, c| {
                    f(block * mc, mc.min(m - block * mc), c)
                });
            }
            Split::Caller => {
                for (block, c) in out.chunks_mut(MC * ldc).enumerate() {
                    f(block * MC, MC.min(m - block * MC), c);
                }
            }
        }
    }
}

/// [`gemm`] and [`gemm_seq`]: the shapes checked, then the bf16 product
/// where asked for and a unit exists, else the f32 one.
fn product(
    a: &impl ASource,
    b: &PackedB,
    out: &mut [f32],
    ldc: usize,
    epi: Epilogue,
    precision: Precision,
    split: Split,
) {
    if !check(a, b, out, ldc, epi) {
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if precision == Precision::Fast && a.depth() > 0 {
        if let Some(unit) = super::fast_unit_kind() {
            return super::bf16_x86::gemm(unit, a, b.bf16(), out, ldc, epi, split);
        }
    }
    let _ = precision;
    gemm_f32(a, b, out, ldc, epi, split);
}

/// Checks the shapes [`gemm`] documents (panics on a mismatch); false when
/// there is nothing to compute.
pub(super) fn check(a: &impl ASource, b: &PackedB, out: &[f32], ldc: usize, epi: Epilogue) -> bool {
    let (m, k, n) = (a.rows(), a.depth(), b.n());
    assert_eq!(k, b.k(), "gemm: A has {k} columns, B {} rows", b.k());
    assert!(ldc >= n, "gemm: output stride {ldc} < {n} columns");
    assert!(
        !(epi.accumulate && epi.act != Activation::None),
        "gemm: accumulate with an activation"
    );
    if let Some(bias) = epi.bias {
        assert_eq!(bias.len(), n, "gemm: bias is not {n}");
    }
    if m == 0 || n == 0 {
        return false;
    }
    assert!(
        out.len() >= (m - 1) * ldc + n,
        "gemm: output holds {} values, needs {m}x{n} with stride {ldc}",
        out.len()
    );
    true
}

/// The f32 product, after [`check`].
pub(super) fn gemm_f32(
    a: &impl ASource,
    b: &PackedB,
    out: &mut [f32],
    ldc: usize,
    epi: Epilogue,
    split: Split,
) {
    let (m, n) = (a.rows(), b.n());
    split.for_each_block(&mut out[..(m - 1) * ldc + n], m, ldc, MR, |r0, rows, c| {
        dispatch(Task {
            a,
            b,
            c,
            ldc,
            r0,
            rows,
            epi,
        })
    });
}

/// Rows per task of an `m`-row product on `threads` threads, a multiple
/// of `granule` (the register block): [`MC`], or fewer where `MC` would
/// leave the threads unevenly loaded (1,024 rows are 11 tasks of 96: one
/// thread runs 6, the other 5 and a bit). The first task count from there
/// up that splits into whole rounds of `threads` with a last task at least
/// half full wins. Which rows share a task does not change any output's
/// arithmetic, so results stay the same for every thread count.
pub(super) fn task_rows(m: usize, threads: usize, granule: usize) -> usize {
    let tasks = m.div_ceil(MC);
    if threads <= 1 || tasks.is_multiple_of(threads) {
        return MC;
    }
    let balanced = |t: usize| {
        let rows = m.div_ceil(t).next_multiple_of(granule);
        let chunks = m.div_ceil(rows);
        let last = m - (chunks - 1) * rows;
        (chunks.is_multiple_of(threads) && 2 * last >= rows).then_some(rows)
    };
    (tasks.next_multiple_of(threads)..=4 * tasks)
        .step_by(threads)
        .find_map(balanced)
        .unwrap_or(MC)
}

/// [`gemm`] on the calling thread only, for callers that already split
/// their work across threads (the same arithmetic per output as [`gemm`],
/// so the same bits).
pub fn gemm_seq(
    a: &impl ASource,
    b: &PackedB,
    out: &mut [f32],
    ldc: usize,
    epi: Epilogue,
    precision: Precision,
) {
    product(a, b, out, ldc, epi, precision, Split::Caller);
}

thread_local! {
    /// [`Task`]'s packed A tiles, reused from task to task on each thread.
    static A_PACK: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// One row block of [`gemm`].
struct Task<'a, 'b, A: ASource> {
    a: &'a A,
    b: &'a PackedB,
    c: &'b mut [f32],
    ldc: usize,
    r0: usize,
    rows: usize,
    epi: Epilogue<'a>,
}

impl<A: ASource> SimdOp for Task<'_, '_, A> {
    type Output = ();
    #[inline(always)]
    fn run<S: Isa>(self, s: S) {
        // MR x (NV * LANES) accumulators plus NV B vectors and one splat
        // must fit the register file: 32 zmm (AVX-512), 16 ymm (AVX2). The
        // portable f32x8 is two 128-bit registers (SSE2, wasm simd128 on a
        // 16-register host), so it takes one vector per row. The sums run
        // over k in the same order for any NV: results are identical.
        if S::LANES == 16 {
            self.run_nv::<S, 4>(s)
        } else if S::LEVEL == Level::Portable {
            self.run_nv::<S, 1>(s)
        } else {
            self.run_nv::<S, 2>(s)
        }
    }
}

impl<A: ASource> Task<'_, '_, A> {
    #[inline(always)]
    fn run_nv<S: Isa, const NV: usize>(self, s: S) {
        let Task {
            a,
            b,
            c,
            ldc,
            r0,
            rows,
            epi,
        } = self;
        let (k, n) = (b.k(), b.n());
        // Without `accumulate`, the first K block starts its accumulators
        // from the bias (or zero) instead of reading C, so C needs no pass
        // beforehand; the same values enter the same sums. Accumulating
        // rows start from their old value plus the bias, set up front.
        let fresh = !epi.accumulate && k > 0;
        if !fresh {
            for i in 0..rows {
                let row = &mut c[i * ldc..i * ldc + n];
                match (epi.bias, epi.accumulate) {
                    (Some(bias), true) => row.iter_mut().zip(bias).for_each(|(o, b)| *o += b),
                    (Some(bias), false) => row.copy_from_slice(bias),
                    (None, true) => {}
                    (None, false) => row.fill(0.0),
                }
            }
        }
        let tiles = rows.div_ceil(MR);
        // The packed A tiles live in a per-thread buffer: allocating and
        // zeroing them per task cost ~5% on small products (every value
        // read below is written by `pack` first).
        let mut apack = A_PACK.take();
        if apack.len() < tiles * KC * MR {
            apack.resize(tiles * KC * MR, 0.0);
        }
        // (Reading whole row tiles of a row-major A in place, without the
        // packing copy, measured 2-3% slower on the refiner's shapes: the
        // packed tiles are contiguous.)
        //
        // Panels in groups of NC_PANELS, each group through every K block
        // before the next: the group's C block (MC x NC_PANELS * PANEL)
        // stays in L2 between K blocks, where a sweep over all of a wide
        // product's panels (fc1's 1536 columns) sent C to memory and back
        // once per K block. Each output still sums its K blocks in order.
        let panels = b.panels();
        for g0 in (0..panels).step_by(NC_PANELS) {
            let group = g0..panels.min(g0 + NC_PANELS);
            let mut k0 = 0;
            while k0 < k {
                let kc = KC.min(k - k0);
                // The activation is applied to the accumulators of the last
                // K block before they are stored: the same function on the
                // same values as a pass over C afterwards, without the pass.
                let act = if k0 + kc == k {
                    epi.act
                } else {
                    Activation::None
                };
                // (Packed again for each group: a copy of MC x KC values
                // against NC_PANELS * MC * KC * PANEL multiply-adds.)
                for t in 0..tiles {
                    a.pack(r0 + t * MR, MR, k0, kc, &mut apack[t * KC * MR..]);
                }
                for p in group.clone() {
                    let bp = &b.panel(p)[k0 * PANEL..];
                    let cols = PANEL.min(n - p * PANEL);
                    // What this K block's accumulators start from.
                    let bias = epi.bias.map(|b| &b[p * PANEL..p * PANEL + cols]);
                    let start = match (fresh && k0 == 0, bias) {
                        (false, _) => Start::Load,
                        (true, None) => Start::Zero,
                        (true, Some(b)) => Start::Bias(b.as_ptr()),
                    };
                    for t in 0..tiles {
                        // A packed tile: MR rows of stride kc.
                        let (ap, lda) = (&apack[t * KC * MR..][..kc * MR], kc);
                        let rows_t = MR.min(rows - t * MR);
                        let c0 = t * MR * ldc + p * PANEL;
                        // Edge tiles (a partial panel or row tile), in strips of
                        // NV vectors: whole strips of a whole row tile run in
                        // place; a partial strip or a partial row tile runs
                        // through a copy with only the vectors it needs.
                        if rows_t == MR && cols == PANEL {
                            // Whole tile, in place: the panel's strips side by
                            // side (the hot path, kept as one tight loop).
                            let ct = &mut c[c0..c0 + (MR - 1) * ldc + PANEL];
                            // SAFETY: `ap` holds MR rows of stride lda and kc
                            // columns, `bp` kc rows of PANEL, `ct` MR rows of
                            // stride ldc and PANEL columns, a bias pointer a
                            // whole panel.
                            unsafe {
                                let (a_ptr, b_ptr) = (ap.as_ptr(), bp.as_ptr());
                                tile::<S, NV>(
                                    s,
                                    kc,
                                    a_ptr,
                                    lda,
                                    b_ptr,
                                    ct.as_mut_ptr(),
                                    ldc,
                                    start,
                                    act,
                                )
                            };
                            continue;
                        }
                        let w = NV * S::LANES;
                        for j in (0..cols).step_by(w) {
                            let width = w.min(cols - j);
                            let (a_ptr, b_ptr) = (ap.as_ptr(), bp[j..].as_ptr());
                            if rows_t == MR && width == w {
                                let ct = &mut c[c0 + j..c0 + j + (MR - 1) * ldc + w];
                                // SAFETY: `ap` holds MR rows of stride lda and kc
                                // columns, `bp[j..]` kc rows of stride PANEL with
                                // j + w <= PANEL, `ct` MR rows of stride ldc and
                                // w columns, a bias pointer `cols` columns.
                                unsafe {
                                    micro::<S, NV>(
                                        s,
                                        kc,
                                        a_ptr,
                                        lda,
                                        b_ptr,
                                        ct.as_mut_ptr(),
                                        ldc,
                                        start.offset(j),
                                        act,
                                    )
                                };
                                continue;
                            }
                            let mut tmp = [0f32; MR * PANEL];
                            for r in 0..rows_t {
                                let t = &mut tmp[r * w..r * w + width];
                                let at = c0 + r * ldc + j;
                                match (start, bias) {
                                    (Start::Load, _) => t.copy_from_slice(&c[at..at + width]),
                                    (_, Some(b)) => t.copy_from_slice(&b[j..j + width]),
                                    (_, None) => {} // already zero
                                }
                            }
                            let (o, load) = (tmp.as_mut_ptr(), Start::Load);
                            // SAFETY: as above with `tmp` (MR rows of stride w
                            // >= the vectors' columns, w <= PANEL); the strip's
                            // vectors stay within the panel (j + w <= PANEL).
                            unsafe {
                                match width.div_ceil(S::LANES) {
                                    1 => micro::<S, 1>(s, kc, a_ptr, lda, b_ptr, o, w, load, act),
                                    2 => micro::<S, 2>(s, kc, a_ptr, lda, b_ptr, o, w, load, act),
                                    3 => micro::<S, 3>(s, kc, a_ptr, lda, b_ptr, o, w, load, act),
                                    _ => micro::<S, NV>(s, kc, a_ptr, lda, b_ptr, o, w, load, act),
                                }
                            };
                            for r in 0..rows_t {
                                let at = c0 + r * ldc + j;
                                c[at..at + width].copy_from_slice(&tmp[r * w..r * w + width]);
                            }
                        }
                    }
                }
                k0 += kc;
            }
        }
        A_PACK.set(apack);
        if k == 0 && epi.act != Activation::None {
            // No K block ran: C holds the bias.
            for i in 0..rows {
                map_in_place(s, &mut c[i * ldc..i * ldc + n], epi.act);
            }
        }
    }
}

/// `C[MR][PANEL] += A B` over `kc` steps (then `act`), as
/// `PANEL / (NV * LANES)` microkernel calls side by side.
///
/// # Safety
/// `a` readable for `(MR - 1) * lda + kc`, `b` for `kc * PANEL`, `c`
/// readable and writable for `(MR - 1) * ldc + PANEL` values, a
/// [`Start::Bias`] pointer readable for `PANEL` values.
#[inline(always)]
unsafe fn tile<S: Isa, const NV: usize>(
    s: S,
    kc: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    c: *mut f32,
    ldc: usize,
    start: Start,
    act: Activation,
) {
    for j in (0..PANEL).step_by(NV * S::LANES) {
        // SAFETY: column j + NV * LANES <= PANEL, within the caller's bounds.
        unsafe {
            let (bj, cj) = (b.add(j), c.add(j));
            micro::<S, NV>(s, kc, a, lda, bj, cj, ldc, start.offset(j), act)
        };
    }
}

/// Where a microkernel's accumulators start.
#[derive(Clone, Copy)]
enum Start {
    /// From C (a later K block, or accumulating into C).
    Load,
    /// From zero (the first K block, no bias).
    Zero,
    /// From the bias of the tile's columns (the first K block).
    Bias(*const f32),
}

impl Start {
    /// The same start `j` columns further right (the pointer is only read
    /// by [`micro`], within the bounds its caller guarantees).
    #[inline(always)]
    fn offset(self, j: usize) -> Self {
        match self {
            Start::Bias(b) => Start::Bias(b.wrapping_add(j)),
            other => other,
        }
    }
}

/// `C[MR][NV*LANES] += A B` over `kc` steps, `act` applied to the sums
/// before they are stored: `a` is MR rows of stride `lda`, `b` rows of
/// stride `PANEL`, `c` rows of stride `ldc`.
///
/// # Safety
/// `a` readable for `(MR - 1) * lda + kc`, `b` for
/// `(kc - 1) * PANEL + NV * LANES`, `c` readable and writable for
/// `(MR - 1) * ldc + NV * LANES` values, a [`Start::Bias`] pointer
/// readable for `NV * LANES` values.
#[inline(always)]
// `seq!` spells the indices out as literals, 0 and 1 among them.
#[allow(clippy::erasing_op, clippy::identity_op)]
unsafe fn micro<S: Isa, const NV: usize>(
    s: S,
    kc: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    c: *mut f32,
    ldc: usize,
    start: Start,
    act: Activation,
) {
    // The accumulators are addressed with literal indices (`seq!`), never
    // through loops over the array: LLVM keeps an array indexed by loop
    // counters in memory unless it happens to unroll those loops before
    // promoting the array to registers, and when it did not (it depended on
    // inlining elsewhere in the crate) every FMA stored its accumulator to
    // the stack and the refiner ran 2.5x slower. Strips narrower than
    // `MAX_NV` skip the unused indices (`V < NV` is a constant).
    const _: () = assert!(MR == 6, "micro's seq! ranges spell out MR = 6");
    const { assert!(NV <= MAX_NV, "a strip is at most MAX_NV vectors") };
    // SAFETY: (whole body) every offset stays within the bounds the caller
    // guarantees.
    unsafe {
        let mut acc = [s.zero(); MR * MAX_NV];
        seq!(R in 0..6 {
            seq!(V in 0..4 {
                if V < NV {
                    acc[R * MAX_NV + V] = match start {
                        Start::Load => s.loadu(c.add(R * ldc + V * S::LANES)),
                        Start::Zero => s.zero(),
                        Start::Bias(bias) => s.loadu(bias.add(V * S::LANES)),
                    };
                }
            });
        });
        for k in 0..kc {
            let bk = b.add(k * PANEL);
            let mut bv = [s.zero(); MAX_NV];
            seq!(V in 0..4 {
                if V < NV {
                    bv[V] = s.loadu(bk.add(V * S::LANES));
                }
            });
            let ak = a.add(k);
            seq!(R in 0..6 {
                let ar = s.splat(*ak.add(R * lda));
                seq!(V in 0..4 {
                    if V < NV {
                        acc[R * MAX_NV + V] = s.fma(ar, bv[V], acc[R * MAX_NV + V]);
                    }
                });
            });
        }
        if act != Activation::None {
            seq!(R in 0..6 {
                seq!(V in 0..4 {
                    if V < NV {
                        acc[R * MAX_NV + V] = act.apply(s, acc[R * MAX_NV + V]);
                    }
                });
            });
        }
        seq!(R in 0..6 {
            seq!(V in 0..4 {
                if V < NV {
                    s.storeu(c.add(R * ldc + V * S::LANES), acc[R * MAX_NV + V]);
                }
            });
        });
    }
}

#[cfg(test)]
mod tests {
    use super::{task_rows, MC, MR};

    #[test]
    fn task_rows_are_whole_granules_and_share_rows_evenly() {
        for granule in [MR, 32] {
            for threads in 1..=4 {
                for m in 1..=3000 {
                    let rows = task_rows(m, threads, granule);
                    assert!(rows > 0 && rows <= MC, "{m} rows on {threads}: {rows}");
                    assert!(
                        rows == MC || rows.is_multiple_of(granule),
                        "{m} rows on {threads}: {rows} is not whole granules of {granule}"
                    );
                }
            }
        }
        // The case that motivated it: 1,024 rows on two threads.
        let rows = task_rows(1024, 2, MR);
        let tasks = 1024usize.div_ceil(rows);
        assert!(tasks.is_multiple_of(2), "{tasks} tasks of {rows}");
        assert!(2 * (1024 - (tasks - 1) * rows) >= rows);
        // Already even: MC as before.
        assert_eq!(task_rows(2 * MC, 2, MR), MC);
        assert_eq!(task_rows(1024, 1, MR), MC);
    }
}
