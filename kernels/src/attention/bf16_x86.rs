//! The fast mode's attention on AVX512-BF16: both products, the scores
//! `q k^T` and the weighted sum `p v`, take bf16 operands with f32
//! accumulation (`vdpbf16ps`: each lane sums a pair of products), the
//! softmax stays f32.
//!
//! Per (sequence, head), the keys are laid out as pairs along the head
//! dimension (`[d / 2][key]`, so a vector of 16 keys' pairs meets a
//! broadcast pair of one query's channels) and the values as pairs along
//! the keys (`[key / 2][channel]`, so 16 channels' pairs meet a broadcast
//! pair of one query's probabilities). Queries run in blocks of
//! [`QUERY_BLOCK`], as in the f32 kernel. Every sum runs in a fixed order,
//! so results do not depend on the thread count.

use std::arch::x86_64::*;

use seq_macro::seq;

use super::{for_each_batch, softmax_rows, AttnArgs, OutPtr, MAX_STRIP, QUERY_BLOCK};
use crate::gemm::{first_lanes, round_slice_avx512};
use crate::simd::Avx512;

/// f32 lanes of a vector.
const LANES: usize = 16;

/// The 32 bf16 lanes of a 512-bit integer vector.
#[inline(always)]
fn as_bf16(v: __m512i) -> __m512bh {
    // SAFETY: both are 512 bits of plain data, any pattern valid for either.
    unsafe { std::mem::transmute::<__m512i, __m512bh>(v) }
}

/// [`super::attention_at`]'s fast path.
///
/// # Panics
/// Where the CPU lacks AVX512-BF16 or the dispatch level is below AVX-512
/// (the caller checks [`crate::gemm::fast_unit_kind`] first).
pub(super) fn attention(args: &AttnArgs, out: &mut [f32], out_ld: usize) {
    let s = Avx512::new().expect("the fast attention runs at the AVX-512 level");
    assert!(
        crate::gemm::FastUnit::Avx512Bf16.available(),
        "the fast attention needs AVX512-BF16"
    );
    for_each_batch(args, out, |ptr, b0, b1| {
        // SAFETY: AVX512-BF16, AVX-512F/BW/VL, AVX2 and FMA are present
        // (the token and the check above); `for_each_batch` hands each
        // task its own sequences, whose query rows no other task writes.
        unsafe { batch(s, args, ptr, out_ld, b0, b1) }
    });
}

/// Buffers of one task, sized for its sequences' shapes.
struct Scratch {
    /// The sequence's queries, keys and values in bf16, `[rows][heads][dh2]`
    /// (`dh2` = the head width rounded up to pairs, the pad zero).
    qb: Vec<u16>,
    kb: Vec<u16>,
    vb: Vec<u16>,
    /// One head's keys as pairs along the head dimension: `[dp][lkp]`.
    kp: Vec<u32>,
    /// One head's values as pairs along the keys: `[jp][dhp]`, as u16
    /// halves.
    vp: Vec<u16>,
    /// Scores, then exponentials: `[QUERY_BLOCK][lkp]`.
    scores: Vec<f32>,
    /// The exponentials as bf16: `[QUERY_BLOCK][lkp]`.
    probs: Vec<u16>,
}

/// Rounds the `heads * dh` values of each of `rows` matrix rows (row `i`
/// at `src[at(i)..]`) to bf16 into `dst` (`[rows][heads][dh2]`).
///
/// # Safety
/// The CPU has AVX512-BF16 and AVX-512F/BW.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
unsafe fn round_rows(
    src: &[f32],
    rows: usize,
    at: impl Fn(usize) -> usize,
    (heads, dh, dh2): (usize, usize, usize),
    dst: &mut [u16],
) {
    for i in 0..rows {
        let (r, o) = (at(i), i * heads * dh2);
        // SAFETY: the CPU has the features (this function's contract).
        unsafe {
            if dh == dh2 {
                round_slice_avx512(&src[r..][..heads * dh], &mut dst[o..][..heads * dh]);
            } else {
                for h in 0..heads {
                    let d = &mut dst[o + h * dh2..][..dh];
                    round_slice_avx512(&src[r + h * dh..][..dh], d);
                }
            }
        }
    }
}

/// Sequences `b0..b1`, every head.
///
/// # Safety
/// The CPU has AVX512-BF16, AVX-512F/BW/VL, AVX2 and FMA; no other thread
/// writes these sequences' query rows of `out` (stride `out_ld`), which
/// `args` was checked against.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma,avx512bf16")]
unsafe fn batch(s: Avx512, a: &AttnArgs, out: OutPtr, out_ld: usize, b0: usize, b1: usize) {
    let (lq, lk, dh, heads) = (a.q_seqs.len, a.kv_seqs.len, a.head_dim, a.heads);
    let lkp = lk.next_multiple_of(LANES);
    let dpairs = dh.div_ceil(2);
    let dh2 = 2 * dpairs;
    let dhp = dh.next_multiple_of(LANES);
    let mut w = Scratch {
        qb: vec![0; lq * heads * dh2],
        kb: vec![0; lk * heads * dh2],
        vb: vec![0; lk * heads * dh2],
        kp: vec![0; dpairs * lkp],
        vp: vec![0; lk.div_ceil(2) * dhp * 2],
        scores: vec![0.0; QUERY_BLOCK * lkp],
        probs: vec![0; QUERY_BLOCK * lkp],
    };
    let scale = 1.0 / (dh as f32).sqrt();
    let shape = (heads, dh, dh2);
    for b in b0..b1 {
        // The sequence's operands in bf16, all heads at once.
        let kv_row = |j: usize| a.kv_seqs.row(b, j) * a.kv_ld;
        // SAFETY: the CPU has the features (this function's contract).
        unsafe {
            round_rows(a.q, lq, |i| a.q_seqs.row(b, i) * a.q_ld, shape, &mut w.qb);
            round_rows(a.kv, lk, |j| kv_row(j) + a.k_col, shape, &mut w.kb);
            round_rows(a.kv, lk, |j| kv_row(j) + a.v_col, shape, &mut w.vb);
        }
        for h in 0..heads {
            let col = h * dh;
            // The head's keys as pairs along d, keys side by side (keys
            // past lk stay zero: the same positions are written for every
            // head).
            for j in 0..lk {
                let k = &w.kb[(j * heads + h) * dh2..][..dh2];
                for (dp, pair) in k.chunks_exact(2).enumerate() {
                    w.kp[dp * lkp + j] = pair[0] as u32 | (pair[1] as u32) << 16;
                }
            }
            // SAFETY: the CPU has the features; `vb` holds lk rows of the
            // head's dh2 values at that offset, `vp` lk / 2 rounded up rows
            // of 2 * dhp.
            unsafe { value_pairs(&w.vb, lk, heads * dh2, h * dh2, dh, dhp, &mut w.vp) };
            let mut i0 = 0;
            while i0 < lq {
                let qb = if lq - i0 >= QUERY_BLOCK {
                    QUERY_BLOCK
                } else {
                    1
                };
                let rows: [usize; QUERY_BLOCK] =
                    std::array::from_fn(|q| a.q_seqs.row(b, i0 + q.min(qb - 1)) * out_ld + col);
                let head = HeadBf16 {
                    lk,
                    lkp,
                    dh,
                    dpairs,
                    dhp,
                    scale,
                    q0: (i0 * heads + h) * dh2,
                    q_ld: heads * dh2,
                };
                // SAFETY: as this function's contract; `rows` are the
                // query rows i0..i0 + qb of sequence b.
                unsafe {
                    if qb == QUERY_BLOCK {
                        head.queries::<QUERY_BLOCK>(s, &mut w, out, &rows);
                    } else {
                        head.queries::<1>(s, &mut w, out, &rows);
                    }
                }
                i0 += qb;
            }
        }
    }
}

/// Interleaves key rows 2 jp and 2 jp + 1 of one head's values (row `j`'s
/// `dh` values at `vb[j * ld + col..]`) into `vp[jp][d] = (v[2 jp][d],
/// v[2 jp + 1][d])` (rows of `2 * dhp` u16; a missing odd row and the
/// channels past dh read as zero), 32 channels per permute pair.
///
/// # Safety
/// The CPU has AVX-512F/BW; `vb` holds the rows, `vp` `lk / 2` rounded up
/// rows of `2 * dhp` with `dhp >= dh` a multiple of 16.
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn value_pairs(
    vb: &[u16],
    lk: usize,
    ld: usize,
    col: usize,
    dh: usize,
    dhp: usize,
    vp: &mut [u16],
) {
    // Output lane 2i takes the first row's value i, lane 2i + 1 the
    // second's (indices 32.. select the second operand).
    let lo: [u16; 32] = std::array::from_fn(|i| (i / 2 + 32 * (i % 2)) as u16);
    let hi: [u16; 32] = std::array::from_fn(|i| (16 + i / 2 + 32 * (i % 2)) as u16);
    // SAFETY: (whole body) masked loads stay within each row's dh values,
    // stores within vp's rows (d + 16 < dhp checked for the upper half).
    unsafe {
        let (lo, hi) = (
            _mm512_loadu_si512(lo.as_ptr().cast()),
            _mm512_loadu_si512(hi.as_ptr().cast()),
        );
        for jp in 0..lk.div_ceil(2) {
            let (j0, j1) = (2 * jp, 2 * jp + 1);
            let dst = vp.as_mut_ptr().add(jp * 2 * dhp);
            for d in (0..dh).step_by(32) {
                let mask = first_lanes(dh - d);
                let load = |j: usize| {
                    if j < lk {
                        _mm512_maskz_loadu_epi16(mask, vb.as_ptr().add(j * ld + col + d).cast())
                    } else {
                        _mm512_setzero_si512()
                    }
                };
                let (r0, r1) = (load(j0), load(j1));
                _mm512_storeu_si512(dst.add(2 * d).cast(), _mm512_permutex2var_epi16(r0, lo, r1));
                if d + 16 < dhp {
                    let upper = _mm512_permutex2var_epi16(r0, hi, r1);
                    _mm512_storeu_si512(dst.add(2 * d + 32).cast(), upper);
                }
            }
        }
    }
}

/// The shapes of one (sequence, head) and the block's first query.
struct HeadBf16 {
    lk: usize,
    lkp: usize,
    dh: usize,
    dpairs: usize,
    dhp: usize,
    scale: f32,
    /// Where the block's first query starts in the bf16 queries, and
    /// their stride.
    q0: usize,
    q_ld: usize,
}

impl HeadBf16 {
    /// The block's `QB` queries (from `q0` in the bf16 queries): scores,
    /// softmax, weighted sums, written at `out + rows[q]`.
    ///
    /// # Safety
    /// As [`batch`]; `rows[q] .. + dh` writable for q < QB.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma,avx512bf16")]
    unsafe fn queries<const QB: usize>(
        &self,
        s: Avx512,
        w: &mut Scratch,
        out: OutPtr,
        rows: &[usize; QUERY_BLOCK],
    ) {
        let (lkp, dpairs) = (self.lkp, self.dpairs);
        let qp: [&[u16]; QB] =
            std::array::from_fn(|q| &w.qb[self.q0 + q * self.q_ld..][..2 * dpairs]);
        let mut j0 = 0;
        while j0 < lkp {
            let nv = ((lkp - j0) / LANES).min(MAX_STRIP);
            let kp = &w.kp[j0..];
            let sc = &mut w.scores[j0..];
            // SAFETY: `kp` holds dpairs rows of stride lkp with j0 + nv *
            // LANES <= lkp, `sc` QB rows of stride lkp likewise.
            unsafe {
                match nv {
                    1 => score_strip::<1, QB>(&qp, kp, lkp, self.scale, sc),
                    2 => score_strip::<2, QB>(&qp, kp, lkp, self.scale, sc),
                    3 => score_strip::<3, QB>(&qp, kp, lkp, self.scale, sc),
                    _ => score_strip::<MAX_STRIP, QB>(&qp, kp, lkp, self.scale, sc),
                }
            }
            j0 += nv * LANES;
        }
        let inv = softmax_rows::<Avx512, QB>(s, &mut w.scores, lkp, self.lk);
        // SAFETY: the CPU has the features (this function's contract).
        unsafe { round_slice_avx512(&w.scores[..QB * lkp], &mut w.probs[..QB * lkp]) };
        let jpairs = self.lk.div_ceil(2);
        let mut d0 = 0;
        while d0 < self.dh {
            let nv = ((self.dhp - d0) / LANES).min(MAX_STRIP);
            let strip = Strip {
                probs: &w.probs,
                lkp,
                jpairs,
                vp: &w.vp[2 * d0..],
                dhp: self.dhp,
                width: (self.dh - d0).min(nv * LANES),
            };
            let o: [*mut f32; QB] = std::array::from_fn(|q| out.0.wrapping_add(rows[q] + d0));
            // SAFETY: `vp` holds jpairs rows of 2 * dhp u16 from 2 * d0
            // with d0 + nv * LANES <= dhp; the writes stay within each row's
            // dh columns (`width`).
            unsafe {
                match nv {
                    1 => pv_strip::<1, QB>(&strip, &inv, &o),
                    2 => pv_strip::<2, QB>(&strip, &inv, &o),
                    3 => pv_strip::<3, QB>(&strip, &inv, &o),
                    _ => pv_strip::<MAX_STRIP, QB>(&strip, &inv, &o),
                }
            }
            d0 += nv * LANES;
        }
    }
}

/// `scores[q * lkp + j] = scale * sum_dp <qp[q] pair dp, key j's pair dp>`
/// for NV vectors of keys, the pairs in order.
///
/// # Safety
/// AVX512-BF16 and AVX-512F; `kp` readable for `dpairs` rows of stride
/// `lkp` and NV vectors, `scores` writable for QB rows of stride `lkp`
/// and NV vectors.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
#[inline]
#[allow(clippy::erasing_op, clippy::identity_op)]
unsafe fn score_strip<const NV: usize, const QB: usize>(
    qp: &[&[u16]; QB],
    kp: &[u32],
    lkp: usize,
    scale: f32,
    scores: &mut [f32],
) {
    const { assert!(NV <= 4 && QB <= 4, "strips are at most 4 x 4") };
    let dpairs = qp[0].len() / 2;
    // SAFETY: (whole body) the offsets stay within the bounds above.
    unsafe {
        let mut acc = [_mm512_setzero_ps(); 16];
        for dp in 0..dpairs {
            let row = kp.as_ptr().add(dp * lkp);
            let mut kv: [__m512bh; 4] = [as_bf16(_mm512_setzero_si512()); 4];
            seq!(V in 0..4 {
                if V < NV {
                    kv[V] = as_bf16(_mm512_loadu_si512(row.add(V * LANES).cast()));
                }
            });
            seq!(Q in 0..4 {
                if Q < QB {
                    let pair = qp[Q].as_ptr().add(2 * dp).cast::<i32>().read_unaligned();
                    let qv = as_bf16(_mm512_set1_epi32(pair));
                    seq!(V in 0..4 {
                        if V < NV {
                            acc[Q * 4 + V] = _mm512_dpbf16_ps(acc[Q * 4 + V], qv, kv[V]);
                        }
                    });
                }
            });
        }
        let sv = _mm512_set1_ps(scale);
        seq!(Q in 0..4 {
            if Q < QB {
                seq!(V in 0..4 {
                    if V < NV {
                        let at = scores.as_mut_ptr().add(Q * lkp + V * LANES);
                        _mm512_storeu_ps(at, _mm512_mul_ps(acc[Q * 4 + V], sv));
                    }
                });
            }
        });
    }
}

/// What [`pv_strip`] reads: the probabilities (`[QB][lkp]` bf16), the
/// values' pairs from the strip's first channel (`jpairs` rows of stride
/// `2 * dhp` u16), and how many channels the strip writes.
struct Strip<'a> {
    probs: &'a [u16],
    lkp: usize,
    jpairs: usize,
    vp: &'a [u16],
    dhp: usize,
    width: usize,
}

/// `out[q][d] = inv[q] * sum_jp <probs[q] pair jp, channel d's pair jp>`
/// for NV vectors of channels, the pairs in order; only the strip's
/// `width` channels are written.
///
/// # Safety
/// AVX512-BF16 and AVX-512F; `out[q] .. + width` writable; the strip's
/// reads within `probs` and `vp` (see [`Strip`]).
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
#[inline]
#[allow(clippy::erasing_op, clippy::identity_op)]
unsafe fn pv_strip<const NV: usize, const QB: usize>(
    st: &Strip,
    inv: &[f32; QB],
    out: &[*mut f32; QB],
) {
    const { assert!(NV <= 4 && QB <= 4, "strips are at most 4 x 4") };
    // SAFETY: (whole body) the offsets stay within the bounds above.
    unsafe {
        let mut acc = [_mm512_setzero_ps(); 16];
        for jp in 0..st.jpairs {
            let row = st.vp.as_ptr().add(jp * 2 * st.dhp);
            let mut vv: [__m512bh; 4] = [as_bf16(_mm512_setzero_si512()); 4];
            seq!(V in 0..4 {
                if V < NV {
                    vv[V] = as_bf16(_mm512_loadu_si512(row.add(V * 2 * LANES).cast()));
                }
            });
            seq!(Q in 0..4 {
                if Q < QB {
                    let p = st.probs.as_ptr().add(Q * st.lkp + 2 * jp);
                    let pv = as_bf16(_mm512_set1_epi32(p.cast::<i32>().read_unaligned()));
                    seq!(V in 0..4 {
                        if V < NV {
                            acc[Q * 4 + V] = _mm512_dpbf16_ps(acc[Q * 4 + V], pv, vv[V]);
                        }
                    });
                }
            });
        }
        seq!(Q in 0..4 {
            if Q < QB {
                let iv = _mm512_set1_ps(inv[Q]);
                seq!(V in 0..4 {
                    if V < NV {
                        let lanes = st.width.saturating_sub(V * LANES).min(LANES);
                        let mask = ((1u32 << lanes) - 1) as __mmask16;
                        let y = _mm512_mul_ps(acc[Q * 4 + V], iv);
                        _mm512_mask_storeu_ps(out[Q].add(V * LANES), mask, y);
                    }
                });
            }
        });
    }
}
