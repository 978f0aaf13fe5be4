//! The bf16 GEMM on x86_64's bf16 units, computed a 32x32 block of C at a
//! time from the same packed operands:
//!
//! - [`FastUnit::Amx`] (Sapphire Rapids and later): `tdpbf16ps` on 16x32
//!   bf16 A tiles and 16x(16 pairs) B tiles into 16x16 f32 tiles; four C
//!   tiles (tmm0-3), two A tiles (tmm4-5) and two B tiles (tmm6-7) per
//!   32-deep step. Stable Rust has no AMX intrinsics: the tile instructions
//!   are `asm!`.
//! - [`FastUnit::Avx512Bf16`] (Cooper Lake, Zen 4 and later): `vdpbf16ps`,
//!   a broadcast pair of A against 16 columns' pairs of B, 8 rows x 32
//!   columns of accumulators at a time.
//!
//! Every output element is one full-depth accumulation in a fixed order, so
//! the result does not depend on the thread count. The conversions to bf16
//! and the epilogue use AVX-512.
//!
//! Linux hands out the tile state only to a process that asks for it
//! (`arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`), once.

use std::arch::asm;
use std::arch::x86_64::*;
use std::sync::OnceLock;

use super::bf16::{AlignedBf16, PackedBf16, BF16_DEPTH, BF16_PANEL};
use super::micro::{ASource, Epilogue, Split};
use crate::activation::{activate, Activation};

/// Rows of A (and C) per register block.
pub(crate) const BLOCK_ROWS: usize = 32;

/// A bf16 unit the fast mode can run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FastUnit {
    /// AMX-BF16 tiles.
    Amx,
    /// AVX512-BF16 dot products.
    Avx512Bf16,
}

impl FastUnit {
    /// Lower-case name (`amx`, `avx512bf16`).
    pub fn name(self) -> &'static str {
        match self {
            FastUnit::Amx => "amx",
            FastUnit::Avx512Bf16 => "avx512bf16",
        }
    }

    /// Whether this CPU (and, for AMX, the OS) lets the unit run. Checked
    /// once; independent of the dispatch level chosen with `MVTAP_SIMD`.
    pub fn available(self) -> bool {
        static AVX512_BF16: OnceLock<bool> = OnceLock::new();
        static AMX: OnceLock<bool> = OnceLock::new();
        let bf16 = *AVX512_BF16.get_or_init(|| {
            std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx512bw")
                && std::is_x86_feature_detected!("avx512bf16")
        });
        match self {
            FastUnit::Avx512Bf16 => bf16,
            FastUnit::Amx => {
                bf16 && *AMX.get_or_init(|| cpu_has_amx() && request_tile_permission())
            }
        }
    }
}

fn cpu_has_amx() -> bool {
    // CPUID leaf 7, sub-leaf 0: EDX bit 22 AMX-BF16, bit 24 AMX-TILE.
    let leaf = __cpuid_count(7, 0);
    (leaf.edx >> 22) & 1 == 1 && (leaf.edx >> 24) & 1 == 1
}

#[cfg(target_os = "linux")]
fn request_tile_permission() -> bool {
    const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
    const XFEATURE_XTILEDATA: libc::c_long = 18;
    // SAFETY: arch_prctl with ARCH_REQ_XCOMP_PERM only changes this
    // process's permission to use the AMX state; it reads no memory.
    let r = unsafe {
        libc::syscall(
            libc::SYS_arch_prctl,
            ARCH_REQ_XCOMP_PERM,
            XFEATURE_XTILEDATA,
        )
    };
    r == 0
}

#[cfg(not(target_os = "linux"))]
fn request_tile_permission() -> bool {
    // Other systems need no request (or have no AMX support we know of):
    // stay on the f32 path rather than fault.
    false
}

/// The tile configuration: palette 1, all eight tiles 16 rows x 64 bytes.
#[repr(C, align(64))]
pub(super) struct TileConfig(pub(super) [u8; 64]);

impl TileConfig {
    pub(super) fn all_16x64() -> Self {
        let mut c = [0u8; 64];
        c[0] = 1; // palette
        for t in 0..8 {
            c[16 + 2 * t] = 64; // bytes per row (u16, little-endian)
            c[48 + t] = 16; // rows
        }
        Self(c)
    }
}

/// `out = act(A B + bias)` (+ old `out` when accumulating), `A` rounded to
/// bf16, for the `a.rows()` rows of `out` (stride `ldc`) on `unit`, its
/// row blocks run as `split` says (the same arithmetic per output either
/// way, so the same bits).
///
/// # Panics
/// When `unit` is not [`FastUnit::available`], or `a` has no columns.
pub(crate) fn gemm(
    unit: FastUnit,
    a: &impl ASource,
    b: &PackedBf16,
    out: &mut [f32],
    ldc: usize,
    epi: Epilogue,
    split: Split,
) {
    assert!(
        unit.available(),
        "bf16 GEMM on {}, which this CPU lacks",
        unit.name()
    );
    assert!(a.depth() > 0, "bf16 GEMM with no depth");
    let (m, n) = (a.rows(), b.n());
    let out = &mut out[..(m - 1) * ldc + n];
    split.for_each_block(out, m, ldc, BLOCK_ROWS, |r0, rows, c| {
        // SAFETY: `unit.available()` holds: the CPU has AVX512-BF16 and
        // AVX-512F/BW, and for AMX also AMX-BF16 and the tile permission.
        unsafe { task(unit, a, b, c, ldc, r0, rows, epi) };
    });
}

/// One row block (`rows` rows from `r0`) of [`gemm`].
///
/// # Safety
/// `unit` is available (the CPU has AVX512-BF16 and AVX-512F/BW, and for
/// AMX also AMX-BF16, and the process holds the tile permission).
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
unsafe fn task(
    unit: FastUnit,
    a: &impl ASource,
    b: &PackedBf16,
    c: &mut [f32],
    ldc: usize,
    r0: usize,
    rows: usize,
    epi: Epilogue,
) {
    let (k, n) = (a.depth(), b.n());
    let blocks = b.blocks();
    if unit == FastUnit::Amx {
        let config = TileConfig::all_16x64();
        // SAFETY: a valid palette-1 configuration, 64-byte aligned.
        unsafe { asm!("ldtilecfg [{}]", in(reg) config.0.as_ptr(), options(nostack, readonly)) };
    }
    // One 32-row block of A at a time, rounded into aligned tiles, against
    // every panel of B: the block stays in L1 while the panels stream from
    // L2 (measured faster than the reverse order for wide B).
    let block_len = blocks * BLOCK_ROWS * BF16_DEPTH;
    let mut af = Vec::new();
    let mut ab = match A_BLOCK.take() {
        Some(ab) if ab.as_slice().len() >= block_len => ab,
        _ => AlignedBf16::zeroed(block_len),
    };
    let mut acc = Scratch([0f32; BLOCK_ROWS * BF16_PANEL]);
    for mt in (0..rows).step_by(BLOCK_ROWS) {
        let dst = ab.as_mut_slice();
        if !a.pack_bf16(r0 + mt, dst) {
            af.resize(BLOCK_ROWS * k, 0f32);
            a.pack(r0 + mt, BLOCK_ROWS, 0, k, &mut af);
            let row = |r: usize| Some(&af[r * k..(r + 1) * k]);
            // SAFETY: AVX512-BF16 is present (caller).
            unsafe { pack_a_bf16(row, k, blocks, dst) };
        }
        let block_rows = BLOCK_ROWS.min(rows - mt);
        for p in 0..b.panels() {
            let cols = BF16_PANEL.min(n - p * BF16_PANEL);
            let bias = epi.bias.map(|b| &b[p * BF16_PANEL..][..cols]);
            let (ap, bp) = (ab.as_slice().as_ptr(), b.panel(p).as_ptr());
            if unit == FastUnit::Avx512Bf16 {
                let block = &mut c[mt * ldc + p * BF16_PANEL..][..(block_rows - 1) * ldc + cols];
                let out = CBlock {
                    c: block.as_mut_ptr(),
                    ldc,
                    rows: block_rows,
                    cols,
                    bias: bias.map_or(std::ptr::null(), <[f32]>::as_ptr),
                    accumulate: epi.accumulate,
                };
                // SAFETY: `ap` holds `blocks` steps of 32 rows x 32 values,
                // `bp` `blocks` steps of two 16x32 halves; `block` holds
                // `block_rows` rows of `cols` values at stride `ldc`, `bias`
                // `cols` values; the unit is available.
                unsafe { block_dpbf16(blocks, ap, bp, out) };
                continue;
            }
            // SAFETY: as above, with `acc` 32x32 f32 and the tile
            // configuration loaded.
            unsafe { block_amx(blocks, ap, bp, acc.0.as_mut_ptr()) };
            for r in 0..block_rows {
                let o = &mut c[(mt + r) * ldc + p * BF16_PANEL..][..cols];
                store_row(o, &acc.0[r * BF16_PANEL..][..cols], bias, epi.accumulate);
            }
        }
        if epi.act != Activation::None {
            for r in mt..mt + block_rows {
                activate(&mut c[r * ldc..][..n], epi.act);
            }
        }
    }
    A_BLOCK.set(Some(ab));
    if unit == FastUnit::Amx {
        // SAFETY: returns the tiles to their initial state (no operands).
        unsafe { asm!("tilerelease", options(nostack, nomem)) };
    }
}

thread_local! {
    /// [`task`]'s rounded A block, reused from task to task on each thread
    /// instead of allocated and zeroed per task: every value the products
    /// read is written by the packing first (`ASource::pack_bf16` and
    /// `pack_a_bf16` write whole blocks, zeros past the rows and depth).
    static A_BLOCK: std::cell::Cell<Option<AlignedBf16>> = const { std::cell::Cell::new(None) };
}

/// A 64-byte aligned 32x32 f32 accumulator.
#[repr(C, align(64))]
struct Scratch([f32; BLOCK_ROWS * BF16_PANEL]);

/// `out = sum (+ bias) (+ out when accumulating)`.
#[inline(always)]
fn store_row(out: &mut [f32], sum: &[f32], bias: Option<&[f32]>, accumulate: bool) {
    match (bias, accumulate) {
        (Some(b), true) => {
            for ((o, s), b) in out.iter_mut().zip(sum).zip(b) {
                *o += s + b;
            }
        }
        (Some(b), false) => {
            for ((o, s), b) in out.iter_mut().zip(sum).zip(b) {
                *o = s + b;
            }
        }
        (None, true) => out.iter_mut().zip(sum).for_each(|(o, s)| *o += s),
        (None, false) => out.copy_from_slice(sum),
    }
}

/// Rounds `src` to bf16 into `dst` (the same length) with
/// `vcvtne2ps2bf16`; false, with nothing written, where the CPU lacks
/// AVX512-BF16.
pub(crate) fn round_slice(src: &[f32], dst: &mut [u16]) -> bool {
    assert_eq!(src.len(), dst.len(), "round_slice: lengths differ");
    if !FastUnit::Avx512Bf16.available() {
        return false;
    }
    // SAFETY: AVX512-BF16 and AVX-512F/BW are present (checked above).
    unsafe { round_slice_avx512(src, dst) };
    true
}

/// Copies `src` into `dst` (the same length, at most 32 values) with one
/// masked load and store where the CPU has AVX-512BW: the fast mode's patch
/// gather copies many such short runs, for which a `memcpy` call costs more
/// than the copy.
#[inline]
pub(crate) fn copy_short(dst: &mut [u16], src: &[u16]) {
    assert!(
        src.len() == dst.len() && src.len() <= 32,
        "copy_short: lengths"
    );
    if !FastUnit::Avx512Bf16.available() {
        return dst.copy_from_slice(src);
    }
    // SAFETY: AVX-512BW is present (checked above); the lengths are checked.
    unsafe { copy_short_avx512(dst, src) }
}

/// [`copy_short`]'s masked move.
///
/// # Safety
/// The CPU has AVX-512BW; `src.len() == dst.len() <= 32`.
#[target_feature(enable = "avx512f,avx512bw")]
#[inline]
unsafe fn copy_short_avx512(dst: &mut [u16], src: &[u16]) {
    let len = src.len();
    let mask = first_lanes(len);
    // SAFETY: the mask limits both accesses to `len` values.
    unsafe {
        let v = _mm512_maskz_loadu_epi16(mask, src.as_ptr().cast());
        _mm512_mask_storeu_epi16(dst.as_mut_ptr().cast(), mask, v);
    }
}

/// The mask of the first `len` of 32 lanes (all of them from 32 up).
#[inline(always)]
pub(crate) fn first_lanes(len: usize) -> __mmask32 {
    if len >= 32 {
        u32::MAX
    } else {
        (1u32 << len) - 1
    }
}

/// [`round_slice`]'s loop (for callers already running with these
/// features, which skip the check).
///
/// # Safety
/// The CPU has AVX512-BF16 and AVX-512F/BW.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
#[inline]
pub(crate) unsafe fn round_slice_avx512(src: &[f32], dst: &mut [u16]) {
    let n = src.len().min(dst.len());
    for i in (0..n).step_by(32) {
        let len = (n - i).min(32);
        let mask = first_lanes(len);
        // SAFETY: `round32` reads and the masked store writes only
        // `src[i..i + len]` and `dst[i..i + len]`.
        unsafe {
            let v = round32(src[i..].as_ptr(), len);
            _mm512_mask_storeu_epi16(dst.as_mut_ptr().add(i).cast(), mask, v);
        }
    }
}

/// `len` (<= 32) values from `src` rounded to bf16, zero past `len`.
///
/// # Safety
/// The CPU has AVX512-BF16 and AVX-512F/BW; `src` is readable for `len`
/// values.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
#[inline]
unsafe fn round32(src: *const f32, len: usize) -> __m512i {
    let mask = first_lanes(len);
    let (lo_mask, hi_mask) = (mask as __mmask16, (mask >> 16) as __mmask16);
    // SAFETY: the masks keep the loads within `src[..len]`.
    unsafe {
        let lo = _mm512_maskz_loadu_ps(lo_mask, src);
        let hi = _mm512_maskz_loadu_ps(hi_mask, src.add(16));
        std::mem::transmute::<__m512bh, __m512i>(_mm512_cvtne2ps_pbh(hi, lo))
    }
}

/// Rows `r0..r0 + 32` of the row-major `data` (`rows` x `k`, row stride
/// `ld`) rounded to bf16 in the A tile layout, zero past `rows` and `k`
/// (the [`ASource::pack_bf16`] of a plain matrix: no f32 copy first);
/// false, with nothing written, where the CPU lacks AVX512-BF16.
pub(crate) fn round_rows(
    data: &[f32],
    ld: usize,
    rows: usize,
    k: usize,
    r0: usize,
    dst: &mut [u16],
) -> bool {
    if !FastUnit::Avx512Bf16.available() || k == 0 {
        return false;
    }
    let row = |r: usize| (r0 + r < rows).then(|| &data[(r0 + r) * ld..(r0 + r) * ld + k]);
    // SAFETY: AVX512-BF16 and AVX-512F/BW are present (checked above).
    unsafe { pack_a_bf16(row, k, k.div_ceil(BF16_DEPTH), dst) };
    true
}

/// Rounds 32 rows (`row(r)`, `k` values each, `None`: a zero row) to bf16
/// in the A tile layout `ab[block][row][32]`, zero past `k`.
///
/// # Safety
/// The CPU has AVX512-BF16 and AVX-512F/BW.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
unsafe fn pack_a_bf16<'a>(
    row: impl Fn(usize) -> Option<&'a [f32]>,
    k: usize,
    blocks: usize,
    ab: &mut [u16],
) {
    assert!(ab.len() >= blocks * BLOCK_ROWS * BF16_DEPTH);
    for r in 0..BLOCK_ROWS {
        let Some(row) = row(r) else {
            for kb in 0..blocks {
                ab[(kb * BLOCK_ROWS + r) * BF16_DEPTH..][..BF16_DEPTH].fill(0);
            }
            continue;
        };
        assert!(row.len() >= k);
        for kb in 0..blocks {
            let k0 = kb * BF16_DEPTH;
            let dst = &mut ab[(kb * BLOCK_ROWS + r) * BF16_DEPTH..][..BF16_DEPTH];
            // SAFETY: `round32` reads `row[k0..k0 + len]`; `dst` holds 32
            // u16 (64 bytes).
            unsafe {
                let v = round32(row[k0..].as_ptr(), BF16_DEPTH.min(k - k0));
                _mm512_storeu_si512(dst.as_mut_ptr().cast(), v);
            }
        }
    }
}

/// `acc[32][32] = A B` over `blocks` depth steps: `a` is `[blocks][32][32]`
/// bf16, `b` `[blocks][2][16][32]`.
///
/// # Safety
/// The tile configuration of [`TileConfig::all_16x64`] is loaded; `a` and
/// `b` are readable for `blocks * 1024` u16 each, `acc` writable for 1024
/// f32; `blocks >= 1`.
#[inline(always)]
unsafe fn block_amx(blocks: usize, a: *const u16, b: *const u16, acc: *mut f32) {
    // A: 32 rows of 64 bytes per step (rows 16.. at +1024 bytes); B: two
    // halves of 16 pair-rows of 64 bytes (the second at +1024); C: 32 rows
    // of 128 bytes (columns 16.. at +64 bytes, rows 16.. at +2048).
    // SAFETY: the caller's bounds; the loop reads `blocks` steps of 2048
    // bytes from each of `a` and `b`.
    unsafe {
        asm!(
            "tilezero tmm0",
            "tilezero tmm1",
            "tilezero tmm2",
            "tilezero tmm3",
            "2:",
            // Loads interleaved with the products that need them, so the
            // next load overlaps the products still running (tile
            // registers are not renamed).
            "tileloadd tmm4, [{a} + {s64}*1]",
            "tileloadd tmm6, [{b} + {s64}*1]",
            "tdpbf16ps tmm0, tmm4, tmm6",
            "tileloadd tmm7, [{b} + {s64}*1 + 1024]",
            "tdpbf16ps tmm1, tmm4, tmm7",
            "tileloadd tmm5, [{a} + {s64}*1 + 1024]",
            "tdpbf16ps tmm2, tmm5, tmm6",
            "tdpbf16ps tmm3, tmm5, tmm7",
            "add {a}, 2048",
            "add {b}, 2048",
            "dec {n}",
            "jnz 2b",
            "tilestored [{c} + {s128}*1], tmm0",
            "tilestored [{c} + {s128}*1 + 64], tmm1",
            "tilestored [{c} + {s128}*1 + 2048], tmm2",
            "tilestored [{c} + {s128}*1 + 2112], tmm3",
            a = inout(reg) a => _,
            b = inout(reg) b => _,
            n = inout(reg) blocks => _,
            c = in(reg) acc,
            s64 = in(reg) 64usize,
            s128 = in(reg) 128usize,
            options(nostack),
        );
    }
}

/// Where and how [`block_dpbf16`] writes its 32x32 block of C: `rows` x
/// `cols` of it exist (the rest are the padding of a last row block or
/// panel), row `r` at `c + r * ldc`; [`store_row`]'s arithmetic.
#[derive(Clone, Copy)]
struct CBlock {
    c: *mut f32,
    ldc: usize,
    rows: usize,
    cols: usize,
    /// The panel's `cols` bias values, or null.
    bias: *const f32,
    accumulate: bool,
}

/// [`block_amx`]'s product with `vdpbf16ps`, stored into C: 8 rows x 32
/// columns of f32 accumulators per pass, each step a broadcast pair of A
/// (two bf16 of one row) against one 16-column half of B's pair row. Each
/// pass stores its rows straight from the registers (the bias added as
/// [`store_row`] does), so C's stores overlap the next pass's products
/// instead of coming in one burst after the block (stalling ~10% of a
/// 4096x384x384 product on Zen 4 through a scratch block).
///
/// # Safety
/// The CPU has AVX512-BF16 and AVX-512F; `a` and `b` are readable for
/// `blocks * 1024` u16 each; `out.c` is readable and writable for
/// `out.rows` rows of `out.cols <= 32` values at stride `out.ldc`, a
/// non-null `out.bias` readable for `out.cols` values.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
#[inline]
unsafe fn block_dpbf16(blocks: usize, a: *const u16, b: *const u16, out: CBlock) {
    const ROWS: usize = 8;
    let mask = first_lanes(out.cols);
    let halves = [mask as __mmask16, (mask >> 16) as __mmask16];
    // SAFETY: (whole body) offsets stay within `blocks` steps of 1024 u16
    // (A: row r, pair p of step kb at kb*1024 + r*32 + 2p; B: half h, pair
    // p at kb*1024 + h*512 + p*32, 32 u16); C, bias: masked to `cols`
    // columns of the first `rows` rows.
    unsafe {
        for g in (0..BLOCK_ROWS.min(out.rows.next_multiple_of(ROWS))).step_by(ROWS) {
            let mut c = [[_mm512_setzero_ps(); 2]; ROWS];
            for kb in 0..blocks {
                let ak = a.add(kb * 1024 + g * 32);
                let bk = b.add(kb * 1024);
                for p in 0..16 {
                    let b0: __m512bh =
                        std::mem::transmute(_mm512_loadu_si512(bk.add(p * 32).cast()));
                    let b1: __m512bh =
                        std::mem::transmute(_mm512_loadu_si512(bk.add(512 + p * 32).cast()));
                    for (r, cr) in c.iter_mut().enumerate() {
                        let pair = ak.add(r * 32 + 2 * p).cast::<i32>().read_unaligned();
                        let av: __m512bh = std::mem::transmute(_mm512_set1_epi32(pair));
                        cr[0] = _mm512_dpbf16_ps(cr[0], av, b0);
                        cr[1] = _mm512_dpbf16_ps(cr[1], av, b1);
                    }
                }
            }
            for (r, cr) in c.iter().enumerate().take(out.rows.saturating_sub(g)) {
                let row = out.c.add((g + r) * out.ldc);
                for (h, (&sum, &m)) in cr.iter().zip(&halves).enumerate() {
                    // The second half's address may lie past C's end (and
                    // the bias's) when `cols <= 16`; its mask is then empty
                    // and nothing there is touched, hence `wrapping_add`.
                    let (at, bias_at) = (row.wrapping_add(16 * h), out.bias.wrapping_add(16 * h));
                    let mut v = sum;
                    if !out.bias.is_null() {
                        v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(m, bias_at));
                    }
                    if out.accumulate {
                        v = _mm512_add_ps(_mm512_maskz_loadu_ps(m, at), v);
                    }
                    _mm512_mask_storeu_ps(at, m, v);
                }
            }
        }
    }
}
