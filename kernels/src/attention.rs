//! Multi-head scaled dot-product attention over batches of sequences whose
//! rows are addressed by a stride pattern ([`Seqs`]), so that attention over
//! time, over views or over a token subset reads the token tensor in place,
//! with no gathers. Fused per (sequence, head): scores, softmax and the
//! weighted sum of values never leave a small scratch buffer.

use crate::simd::{dispatch, math, Isa, SimdOp};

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

impl AttnArgs<'_> {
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
/// the query rows of `out` (row stride `out_ld`).
pub fn attention(args: &AttnArgs, out: &mut [f32], out_ld: usize) {
    args.check(out.len(), out_ld);
    let ptr = OutPtr(out.as_mut_ptr());
    let count = args.q_seqs.count;
    // Enough sequences per task to amortise the scheduling.
    let per = (4096 / (args.q_seqs.len * args.kv_seqs.len * args.heads).max(1)).clamp(1, 64);
    crate::par::for_each_index(count.div_ceil(per), |t| {
        let p = ptr;
        dispatch(Batch {
            args,
            out: p,
            out_ld,
            b0: t * per,
            b1: ((t + 1) * per).min(count),
        })
    });
}

struct Batch<'a, 'b> {
    args: &'a AttnArgs<'b>,
    out: OutPtr,
    out_ld: usize,
    b0: usize,
    b1: usize,
}

impl SimdOp for Batch<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Isa>(self, s: S) {
        let a = self.args;
        let (lq, lk, dh) = (a.q_seqs.len, a.kv_seqs.len, a.head_dim);
        let lkp = lk.div_ceil(S::LANES) * S::LANES;
        let scale = 1.0 / (dh as f32).sqrt();
        // Keys of one head transposed, `[dh][lkp]` (zero past lk), and scores.
        let mut kt = vec![0f32; dh * lkp];
        let mut scores = vec![0f32; lkp];
        let mut acc = vec![0f32; dh];
        for b in self.b0..self.b1 {
            for h in 0..a.heads {
                let col = h * dh;
                for j in 0..lk {
                    let r = a.kv_seqs.row(b, j) * a.kv_ld + a.k_col + col;
                    for (d, &v) in a.kv[r..r + dh].iter().enumerate() {
                        kt[d * lkp + j] = v;
                    }
                }
                for i in 0..lq {
                    let qr = a.q_seqs.row(b, i);
                    let q = &a.q[qr * a.q_ld + col..][..dh];
                    // Scores, up to four vectors of keys at a time.
                    let mut j0 = 0;
                    while j0 < lkp {
                        let nv = ((lkp - j0) / S::LANES).min(4);
                        let mut sv = [s.zero(); 4];
                        for (d, &qd) in q.iter().enumerate() {
                            let qv = s.splat(qd);
                            let row = &kt[d * lkp + j0..];
                            for (u, acc) in sv.iter_mut().enumerate().take(nv) {
                                *acc = s.fma(qv, s.load(&row[u * S::LANES..]), *acc);
                            }
                        }
                        for (u, acc) in sv.iter().enumerate().take(nv) {
                            s.store(
                                &mut scores[j0 + u * S::LANES..],
                                s.mul(*acc, s.splat(scale)),
                            );
                        }
                        j0 += nv * S::LANES;
                    }
                    scores[lk..].fill(f32::NEG_INFINITY);
                    let mut mv = s.splat(f32::NEG_INFINITY);
                    for c in scores.chunks_exact(S::LANES) {
                        mv = s.max(mv, s.load(c));
                    }
                    let max = s.splat(s.reduce_max(mv));
                    let mut sum = s.zero();
                    for c in scores.chunks_exact_mut(S::LANES) {
                        let e = math::exp(s, s.sub(s.load(c), max));
                        sum = s.add(sum, e);
                        s.store(c, e);
                    }
                    let inv = 1.0 / s.reduce_add(sum);
                    // Weighted sum of values, up to four vectors of channels
                    // held in registers across all keys.
                    let mut d0 = 0;
                    while d0 + S::LANES <= dh {
                        let nv = ((dh - d0) / S::LANES).min(4);
                        let mut av = [s.zero(); 4];
                        for (j, &p) in scores[..lk].iter().enumerate() {
                            let vr = a.kv_seqs.row(b, j) * a.kv_ld + a.v_col + col + d0;
                            let vrow = &a.kv[vr..vr + nv * S::LANES];
                            let pv = s.splat(p);
                            for (u, x) in av.iter_mut().enumerate().take(nv) {
                                *x = s.fma(pv, s.load(&vrow[u * S::LANES..]), *x);
                            }
                        }
                        for (u, x) in av.iter().enumerate().take(nv) {
                            s.store(&mut acc[d0 + u * S::LANES..], *x);
                        }
                        d0 += nv * S::LANES;
                    }
                    for (dd, slot) in acc.iter_mut().enumerate().skip(d0) {
                        *slot = scores[..lk]
                            .iter()
                            .enumerate()
                            .map(|(j, &p)| {
                                p * a.kv[a.kv_seqs.row(b, j) * a.kv_ld + a.v_col + col + dd]
                            })
                            .sum();
                    }
                    let orow = qr * self.out_ld + col;
                    for (d, &v) in acc.iter().enumerate() {
                        // SAFETY: row `qr` belongs to sequence b alone (the
                        // query pattern is injective, checked), and `check`
                        // bounded every row's `head_dim` columns by out.len().
                        unsafe { *self.out.0.add(orow + d) = v * inv };
                    }
                }
            }
        }
    }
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
