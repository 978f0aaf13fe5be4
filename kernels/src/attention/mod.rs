//! Multi-head scaled dot-product attention over batches of sequences whose
//! rows are addressed by a stride pattern ([`Seqs`]), so that attention over
//! time, over views or over a token subset reads the token tensor in place,
//! with no gathers. Fused per (sequence, head): scores, softmax and the
//! weighted sum of values never leave a small scratch buffer.
//!
//! Queries run in register blocks against strips of keys transposed into
//! vectors; sequences of at most [`FEW_KEYS`] keys (a rig's views) read
//! their rows in place instead. [`attention_at`] with the fast precision
//! multiplies in bf16 on AVX512-BF16 (`bf16_x86`).

use crate::gemm::Precision;
use crate::simd::{dispatch, math, Isa, Level, SimdOp};
use seq_macro::seq;

#[cfg(target_arch = "x86_64")]
mod bf16_x86;

/// A batch of `count` sequences of `len` rows each. Row `i` of sequence `b`
/// is matrix row `offset + (b / inner) * outer_stride + (b % inner) *
/// inner_stride + i * step`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Seqs {
    pub count: usize,
    pub len: usize,
    pub inner: usize,
    pub outer_stride: usize,
    pub inner_stride: usize,
    pub offset: usize,
    pub step: usize,
}

impl Seqs {
    /// `count` contiguous sequences of `len` rows, one after another.
    pub fn contiguous(count: usize, len: usize) -> Self {
        Self {
            count,
            len,
            inner: 1,
            outer_stride: len,
            inner_stride: 0,
            offset: 0,
            step: 1,
        }
    }

    /// Matrix row of element `i` of sequence `b`.
    #[inline(always)]
    pub fn row(&self, b: usize, i: usize) -> usize {
        self.offset
            + (b / self.inner) * self.outer_stride
            + (b % self.inner) * self.inner_stride
            + i * self.step
    }

    /// Largest row index used, plus one.
    fn rows_needed(&self) -> usize {
        if self.count == 0 || self.len == 0 {
            return 0;
        }
        let last = (0..self.count)
            .map(|b| self.row(b, self.len - 1))
            .max()
            .unwrap_or(0);
        last + 1
    }

    /// Whether no two (sequence, element) pairs share a row.
    fn is_injective(&self) -> bool {
        let mut seen = vec![false; self.rows_needed()];
        for b in 0..self.count {
            for i in 0..self.len {
                let r = self.row(b, i);
                if std::mem::replace(&mut seen[r], true) {
                    return false;
                }
            }
        }
        true
    }
}

/// Operands of [`attention`]: `q` rows of stride `q_ld`; keys and values in
/// `kv` rows of stride `kv_ld`, keys at column `k_col`, values at `v_col`.
/// Heads are consecutive `head_dim`-wide column slices.
pub struct AttnArgs<'a> {
    pub q: &'a [f32],
    pub q_ld: usize,
    pub kv: &'a [f32],
    pub kv_ld: usize,
    pub k_col: usize,
    pub v_col: usize,
    pub heads: usize,
    pub head_dim: usize,
    /// Query (and output) rows.
    pub q_seqs: Seqs,
    /// Key / value rows; same `count` as `q_seqs`.
    pub kv_seqs: Seqs,
}

impl<'a> AttnArgs<'a> {
    /// The layout of a fused key-value projection: queries `[rows][heads *
    /// head_dim]`, and keys and values side by side in `kv` (`[rows][2 *
    /// heads * head_dim]`, keys first).
    pub fn fused_kv(
        q: &'a [f32],
        kv: &'a [f32],
        heads: usize,
        head_dim: usize,
        q_seqs: Seqs,
        kv_seqs: Seqs,
    ) -> Self {
        let hd = heads * head_dim;
        Self {
            q,
            q_ld: hd,
            kv,
            kv_ld: 2 * hd,
            k_col: 0,
            v_col: hd,
            heads,
            head_dim,
            q_seqs,
            kv_seqs,
        }
    }

    fn check(&self, out_len: usize, out_ld: usize) {
        let width = self.heads * self.head_dim;
        assert_eq!(
            self.q_seqs.count, self.kv_seqs.count,
            "attention: batch counts differ"
        );
        assert!(
            self.q_seqs.inner > 0 && self.kv_seqs.inner > 0,
            "attention: inner is 0"
        );
        assert!(
            self.q_ld >= width && out_ld >= width,
            "attention: row stride too small"
        );
        assert!(
            self.kv_ld >= self.k_col.max(self.v_col) + width,
            "attention: kv stride too small"
        );
        let need =
            |rows: usize, ld: usize, w: usize| if rows == 0 { 0 } else { (rows - 1) * ld + w };
        assert!(
            self.q.len() >= need(self.q_seqs.rows_needed(), self.q_ld, width),
            "attention: q too short"
        );
        assert!(
            self.kv.len()
                >= need(
                    self.kv_seqs.rows_needed(),
                    self.kv_ld,
                    self.k_col.max(self.v_col) + width
                ),
            "attention: kv too short"
        );
        assert!(
            out_len >= need(self.q_seqs.rows_needed(), out_ld, width),
            "attention: out too short"
        );
        assert!(self.q_seqs.is_injective(), "attention: query rows overlap");
        assert!(
            self.kv_seqs.len > 0 || self.q_seqs.len == 0,
            "attention: no keys"
        );
    }
}

/// A raw output pointer shared by the tasks of one attention call.
#[derive(Clone, Copy)]
struct OutPtr(*mut f32);
// SAFETY: tasks write disjoint rows (checked: `q_seqs` is injective).
unsafe impl Send for OutPtr {}
// SAFETY: as above.
unsafe impl Sync for OutPtr {}

/// softmax(q k^T / sqrt(head_dim)) v for every sequence and head, written to
/// the query rows of `out` (row stride `out_ld`), in f32.
pub fn attention(args: &AttnArgs, out: &mut [f32], out_ld: usize) {
    args.check(out.len(), out_ld);
    for_each_batch(args, out, |out, b0, b1| {
        dispatch(Batch {
            args,
            out,
            out_ld,
            b0,
            b1,
        })
    });
}

/// [`attention`] at `precision`. [`Precision::Fast`], where the CPU has a
/// bf16 unit ([`crate::gemm::fast_unit`]), multiplies bf16-rounded queries
/// and keys, and bf16-rounded probabilities and values, with f32
/// accumulation; the softmax stays f32. Elsewhere, and for sequences of
/// at most [`FEW_KEYS`] keys (whose time is the rows' traffic, not the
/// products), it is [`attention`].
pub fn attention_at(args: &AttnArgs, out: &mut [f32], out_ld: usize, precision: Precision) {
    #[cfg(target_arch = "x86_64")]
    if precision == Precision::Fast
        && args.kv_seqs.len > FEW_KEYS
        && crate::gemm::fast_unit_kind().is_some()
    {
        args.check(out.len(), out_ld);
        return bf16_x86::attention(args, out, out_ld);
    }
    let _ = precision;
    attention(args, out, out_ld)
}

/// Runs `task(out, b0, b1)` over the batch's sequences in runs `b0..b1`,
/// in parallel: enough sequences per run to amortise the scheduling.
fn for_each_batch(args: &AttnArgs, out: &mut [f32], task: impl Fn(OutPtr, usize, usize) + Sync) {
    let ptr = OutPtr(out.as_mut_ptr());
    let count = args.q_seqs.count;
    let per = (4096 / (args.q_seqs.len * args.kv_seqs.len * args.heads).max(1)).clamp(1, 64);
    crate::par::for_each_index(count.div_ceil(per), |t| {
        task(ptr, t * per, ((t + 1) * per).min(count))
    });
}

struct Batch<'a, 'b> {
    args: &'a AttnArgs<'b>,
    out: OutPtr,
    out_ld: usize,
    b0: usize,
    b1: usize,
}

/// Queries per register block: their score rows (and their weighted sums)
/// are computed together, so that each key (value) vector loaded serves
/// `QUERY_BLOCK` independent FMA chains instead of one, whose latency
/// bounded the time attention's 16-key rows.
pub const QUERY_BLOCK: usize = 4;
/// Vectors of keys (of channels) per strip, at most.
pub const MAX_STRIP: usize = 4;
/// Sequences of at most this many keys (attention over a rig's views) read
/// their rows in place, each score one dot product, where the strips would
/// transpose the keys and pad them to a whole vector per query.
pub const FEW_KEYS: usize = 8;

/// What one (sequence, head) pair of a [`Batch`] works from.
struct Head<'s> {
    /// Keys transposed, `[head_dim][lkp]`, zero past the keys.
    kt: &'s [f32],
    lkp: usize,
    /// Matrix row offsets (times `kv_ld`, plus the value column and the
    /// head's column) of the sequence's values.
    vrows: &'s [usize],
}

impl SimdOp for Batch<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Isa>(self, s: S) {
        if self.args.kv_seqs.len <= FEW_KEYS {
            return self.few_keys(s);
        }
        // Key and channel vectors per strip: with QUERY_BLOCK rows, up to
        // 4 x 4 accumulators and the loaded vectors fit AVX-512's 32
        // registers; AVX2's 16 take 2 per row; the portable f32x8 (two
        // 128-bit registers) one.
        if S::LANES == 16 {
            self.run_nv::<S, MAX_STRIP>(s)
        } else if S::LEVEL == Level::Portable {
            self.run_nv::<S, 1>(s)
        } else {
            self.run_nv::<S, 2>(s)
        }
    }
}

impl Batch<'_, '_> {
    /// The attention of sequences with at most [`FEW_KEYS`] keys: per
    /// query and head, each score is one dot product of the query with a
    /// key row read in place (channels in vectors, then the lanes summed),
    /// and the output one weighted sum of the value rows in place.
    #[inline(always)]
    fn few_keys<S: Isa>(self, s: S) {
        let a = self.args;
        let (lq, lk, dh) = (a.q_seqs.len, a.kv_seqs.len, a.head_dim);
        let scale = 1.0 / (dh as f32).sqrt();
        let mut kvrows = [0usize; FEW_KEYS];
        let vec_part = dh / S::LANES * S::LANES;
        for b in self.b0..self.b1 {
            for (j, r) in kvrows[..lk].iter_mut().enumerate() {
                *r = a.kv_seqs.row(b, j) * a.kv_ld;
            }
            for h in 0..a.heads {
                let col = h * dh;
                for i in 0..lq {
                    let q = &a.q[a.q_seqs.row(b, i) * a.q_ld + col..][..dh];
                    let mut e = [0f32; FEW_KEYS];
                    for (e, &row) in e[..lk].iter_mut().zip(&kvrows) {
                        let k = &a.kv[row + a.k_col + col..][..dh];
                        let mut acc = s.zero();
                        for d in (0..vec_part).step_by(S::LANES) {
                            acc = s.fma(s.load(&q[d..]), s.load(&k[d..]), acc);
                        }
                        if vec_part < dh {
                            let (qt, kt) = (
                                s.load_partial(&q[vec_part..]),
                                s.load_partial(&k[vec_part..]),
                            );
                            acc = s.fma(qt, kt, acc);
                        }
                        *e = s.reduce_add(acc) * scale;
                    }
                    let max = e[..lk].iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    let mut sum = 0.0;
                    for e in &mut e[..lk] {
                        *e = (*e - max).exp();
                        sum += *e;
                    }
                    let inv = s.splat(1.0 / sum);
                    let o = a.q_seqs.row(b, i) * self.out_ld + col;
                    let mut d = 0;
                    while d < dh {
                        let lanes = S::LANES.min(dh - d);
                        let mut acc = s.zero();
                        for (&p, &row) in e[..lk].iter().zip(&kvrows) {
                            let v = &a.kv[row + a.v_col + col + d..][..lanes];
                            let v = s.load_n(v, lanes);
                            acc = s.fma(s.splat(p), v, acc);
                        }
                        let y = s.mul(acc, inv);
                        // SAFETY: each query row belongs to one sequence alone
                        // (the query pattern is injective, checked) and `check`
                        // bounded every row's `head_dim` columns by the
                        // output's length; d + lanes <= head_dim.
                        let dst =
                            unsafe { std::slice::from_raw_parts_mut(self.out.0.add(o + d), lanes) };
                        s.store_n(dst, lanes, y);
                        d += lanes;
                    }
                }
            }
        }
    }

    #[inline(always)]
    fn run_nv<S: Isa, const NV: usize>(self, s: S) {
        let a = self.args;
        let (lq, lk, dh) = (a.q_seqs.len, a.kv_seqs.len, a.head_dim);
        let lkp = lk.div_ceil(S::LANES) * S::LANES;
        let mut kt = vec![0f32; dh * lkp];
        let mut scores = vec![0f32; QUERY_BLOCK * lkp];
        let mut vrows = vec![0usize; lk];
        let mut qrows = vec![0usize; lq];
        // Offsets of the sequence's key/value rows, found once per sequence
        // (not once per head).
        let mut kvrows = vec![0usize; lk];
        for b in self.b0..self.b1 {
            for (i, r) in qrows.iter_mut().enumerate() {
                *r = a.q_seqs.row(b, i);
            }
            for (j, r) in kvrows.iter_mut().enumerate() {
                *r = a.kv_seqs.row(b, j) * a.kv_ld;
            }
            for h in 0..a.heads {
                let col = h * dh;
                for (j, (vr, &row)) in vrows.iter_mut().zip(&kvrows).enumerate() {
                    *vr = row + a.v_col + col;
                    let kr = row + a.k_col + col;
                    for (d, &v) in a.kv[kr..kr + dh].iter().enumerate() {
                        kt[d * lkp + j] = v;
                    }
                }
                let head = Head {
                    kt: &kt,
                    lkp,
                    vrows: &vrows,
                };
                let mut blocks = qrows.chunks_exact(QUERY_BLOCK);
                for rows in &mut blocks {
                    let rows: &[usize; QUERY_BLOCK] = rows.try_into().expect("a whole block");
                    self.queries::<S, NV, QUERY_BLOCK>(s, &head, col, rows, &mut scores);
                }
                for &row in blocks.remainder() {
                    self.queries::<S, NV, 1>(s, &head, col, &[row], &mut scores);
                }
            }
        }
    }

    /// Attention of the `QB` queries at matrix rows `rows` (one head) to
    /// the head's keys and values, written to the same rows of the output.
    /// Every score sums its `head_dim` products in order from zero, and
    /// every output channel its keys' terms in order from zero, whatever
    /// `QB` and `NV`: blocking changes which sums run side by side, never
    /// the sums.
    #[inline(always)]
    fn queries<S: Isa, const NV: usize, const QB: usize>(
        &self,
        s: S,
        head: &Head,
        col: usize,
        rows: &[usize; QB],
        scores: &mut [f32],
    ) {
        let a = self.args;
        let (lk, dh, lkp) = (a.kv_seqs.len, a.head_dim, head.lkp);
        let scale = 1.0 / (dh as f32).sqrt();
        let q: [&[f32]; QB] = std::array::from_fn(|i| &a.q[rows[i] * a.q_ld + col..][..dh]);
        let mut j0 = 0;
        while j0 < lkp {
            let nv = ((lkp - j0) / S::LANES).min(NV);
            match nv {
                1 => score_strip::<S, 1, QB>(s, &q, &head.kt[j0..], lkp, scale, &mut scores[j0..]),
                2 => score_strip::<S, 2, QB>(s, &q, &head.kt[j0..], lkp, scale, &mut scores[j0..]),
                3 => score_strip::<S, 3, QB>(s, &q, &head.kt[j0..], lkp, scale, &mut scores[j0..]),
                _ => score_strip::<S, NV, QB>(s, &q, &head.kt[j0..], lkp, scale, &mut scores[j0..]),
            }
            j0 += nv * S::LANES;
        }
        let inv = softmax_rows::<S, QB>(s, scores, lkp, lk);
        let out: [usize; QB] = std::array::from_fn(|i| rows[i] * self.out_ld + col);
        let mut d0 = 0;
        while d0 + S::LANES <= dh {
            let nv = ((dh - d0) / S::LANES).min(NV);
            let args = (s, &*scores, lkp, head.vrows, a.kv, d0);
            // SAFETY: each query row belongs to one sequence alone (the
            // query pattern is injective, checked) and `check` bounded every
            // row's `head_dim` columns by the output's length; d0 + nv *
            // LANES <= head_dim.
            unsafe {
                match nv {
                    1 => pv_strip::<S, 1, QB>(args, &inv, self.out.0, &out),
                    2 => pv_strip::<S, 2, QB>(args, &inv, self.out.0, &out),
                    3 => pv_strip::<S, 3, QB>(args, &inv, self.out.0, &out),
                    _ => pv_strip::<S, NV, QB>(args, &inv, self.out.0, &out),
                }
            }
            d0 += nv * S::LANES;
        }
        for qi in 0..QB {
            let p = &scores[qi * lkp..qi * lkp + lk];
            for dd in d0..dh {
                let v: f32 = p
                    .iter()
                    .zip(head.vrows)
                    .map(|(&p, &vr)| p * a.kv[vr + dd])
                    .sum();
                // SAFETY: as for the strips above.
                unsafe { *self.out.0.add(out[qi] + dd) = v * inv[qi] };
            }
        }
    }
}

/// Turns `QB` rows of scores (`[QB][lkp]`, keys past `lk` ignored) into
/// their exponentials relative to each row's maximum, in place (zero past
/// `lk`), and returns each row's 1 / sum: the softmax, its division left
/// to the weighted sums.
#[inline(always)]
fn softmax_rows<S: Isa, const QB: usize>(
    s: S,
    scores: &mut [f32],
    lkp: usize,
    lk: usize,
) -> [f32; QB] {
    let mut inv = [0f32; QB];
    for (qi, inv) in inv.iter_mut().enumerate() {
        let row = &mut scores[qi * lkp..(qi + 1) * lkp];
        row[lk..].fill(f32::NEG_INFINITY);
        let mut mv = s.splat(f32::NEG_INFINITY);
        for c in row.chunks_exact(S::LANES) {
            mv = s.max(mv, s.load(c));
        }
        let max = s.splat(s.reduce_max(mv));
        let mut sum = s.zero();
        for c in row.chunks_exact_mut(S::LANES) {
            let e = math::exp(s, s.sub(s.load(c), max));
            sum = s.add(sum, e);
            s.store(c, e);
        }
        *inv = 1.0 / s.reduce_add(sum);
    }
    inv
}

/// Scores of `QB` queries against `NV` vectors of keys: `scores[qi * lkp +
/// j] = scale * sum_d q[qi][d] kt[d * lkp + j]`, the sum over d in order.
#[inline(always)]
// `seq!` spells the indices out as literals, 0 and 1 among them.
#[allow(clippy::erasing_op, clippy::identity_op)]
fn score_strip<S: Isa, const NV: usize, const QB: usize>(
    s: S,
    q: &[&[f32]; QB],
    kt: &[f32],
    lkp: usize,
    scale: f32,
    scores: &mut [f32],
) {
    // Literal indices (`seq!`), as in the GEMM microkernel: an accumulator
    // array indexed by loop counters can stay in memory.
    const { assert!(NV <= 4 && QB <= 4, "strips are at most 4 x 4") };
    let dh = q[0].len();
    let mut acc = [s.zero(); 16];
    for d in 0..dh {
        let row = &kt[d * lkp..];
        let mut kv = [s.zero(); 4];
        seq!(V in 0..4 {
            if V < NV {
                kv[V] = s.load(&row[V * S::LANES..]);
            }
        });
        seq!(Q in 0..4 {
            if Q < QB {
                let qv = s.splat(q[Q][d]);
                seq!(V in 0..4 {
                    if V < NV {
                        acc[Q * 4 + V] = s.fma(qv, kv[V], acc[Q * 4 + V]);
                    }
                });
            }
        });
    }
    let sv = s.splat(scale);
    seq!(Q in 0..4 {
        if Q < QB {
            seq!(V in 0..4 {
                if V < NV {
                    s.store(&mut scores[Q * lkp + V * S::LANES..], s.mul(acc[Q * 4 + V], sv));
                }
            });
        }
    });
}

/// The weighted sums of `NV` vectors of channels from `d0` for `QB` query
/// rows: `out[qi] + d = inv[qi] * sum_j p[qi][j] v[j][d]`, the sum over j
/// in order. `args` is (isa, scores `[QB][lkp]`, lkp, the values' row
/// offsets, the values' matrix, d0).
///
/// # Safety
/// `out_ptr + out[qi] + d0 .. + NV * LANES` writable for every qi.
#[inline(always)]
#[allow(clippy::erasing_op, clippy::identity_op)]
unsafe fn pv_strip<S: Isa, const NV: usize, const QB: usize>(
    args: (S, &[f32], usize, &[usize], &[f32], usize),
    inv: &[f32; QB],
    out_ptr: *mut f32,
    out: &[usize; QB],
) {
    let (s, scores, lkp, vrows, kv, d0) = args;
    const { assert!(NV <= 4 && QB <= 4, "strips are at most 4 x 4") };
    let mut acc = [s.zero(); 16];
    for (j, &vr) in vrows.iter().enumerate() {
        let vrow = &kv[vr + d0..vr + d0 + NV * S::LANES];
        let mut vv = [s.zero(); 4];
        seq!(V in 0..4 {
            if V < NV {
                vv[V] = s.load(&vrow[V * S::LANES..]);
            }
        });
        seq!(Q in 0..4 {
            if Q < QB {
                let pv = s.splat(scores[Q * lkp + j]);
                seq!(V in 0..4 {
                    if V < NV {
                        acc[Q * 4 + V] = s.fma(pv, vv[V], acc[Q * 4 + V]);
                    }
                });
            }
        });
    }
    seq!(Q in 0..4 {
        if Q < QB {
            let iv = s.splat(inv[Q]);
            seq!(V in 0..4 {
                if V < NV {
                    // SAFETY: the caller guarantees these NV vectors of the
                    // row are writable.
                    unsafe {
                        s.storeu(out_ptr.add(out[Q] + d0 + V * S::LANES), s.mul(acc[Q * 4 + V], iv))
                    };
                }
            });
        }
    });
}

/// Scalar reference for [`attention`] (f64 arithmetic).
pub fn attention_scalar(args: &AttnArgs, out: &mut [f32], out_ld: usize) {
    args.check(out.len(), out_ld);
    let (lq, lk, dh) = (args.q_seqs.len, args.kv_seqs.len, args.head_dim);
    let scale = 1.0 / (dh as f64).sqrt();
    for b in 0..args.q_seqs.count {
        for h in 0..args.heads {
            let col = h * dh;
            for i in 0..lq {
                let qr = args.q_seqs.row(b, i) * args.q_ld + col;
                let sc: Vec<f64> = (0..lk)
                    .map(|j| {
                        let kr = args.kv_seqs.row(b, j) * args.kv_ld + args.k_col + col;
                        (0..dh)
                            .map(|d| args.q[qr + d] as f64 * args.kv[kr + d] as f64)
                            .sum::<f64>()
                            * scale
                    })
                    .collect();
                let max = sc.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = sc.iter().map(|v| (v - max).exp()).collect();
                let sum: f64 = e.iter().sum();
                for d in 0..dh {
                    let acc: f64 = (0..lk)
                        .map(|j| {
                            let vr = args.kv_seqs.row(b, j) * args.kv_ld + args.v_col + col;
                            e[j] / sum * args.kv[vr + d] as f64
                        })
                        .sum();
                    out[args.q_seqs.row(b, i) * out_ld + col + d] = acc as f32;
                }
            }
        }
    }
}
