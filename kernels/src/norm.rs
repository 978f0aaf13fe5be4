//! Normalisations: instance norm (HWC maps), layer norm and L2 norm (rows).
//! SIMD through [`crate::simd`]; two passes (mean, then centred variance),
//! with f32 lane sums combined in f64 every `BLOCK` values so long planes
//! stay exact. The `*_scalar` references accumulate in f64 throughout.

use crate::simd::{dispatch, Isa, Lanewise, SimdOp};

/// Values summed in f32 lanes before the partial sum moves to f64.
const BLOCK: usize = 1024;

#[derive(Clone, Copy)]
struct Identity;

impl Lanewise for Identity {
    #[inline(always)]
    fn apply<S: Isa>(self, _: S, v: S::F) -> S::F {
        v
    }
}

/// (x - mean)^2.
#[derive(Clone, Copy)]
struct SquaredDeviation(f32);

impl Lanewise for SquaredDeviation {
    #[inline(always)]
    fn apply<S: Isa>(self, s: S, v: S::F) -> S::F {
        let d = s.sub(v, s.splat(self.0));
        s.mul(d, d)
    }
}

/// Sum of `f(x)` (f32 lanes per block, blocks in f64).
#[inline(always)]
fn sum<S: Isa, F: Lanewise>(s: S, x: &[f32], f: F) -> f64 {
    let mut total = 0f64;
    for blk in x.chunks(BLOCK) {
        let mut acc = s.zero();
        let mut chunks = blk.chunks_exact(S::LANES);
        for c in &mut chunks {
            acc = s.add(acc, f.apply(s, s.load(c)));
        }
        let mut t = s.reduce_add(acc) as f64;
        for &v in chunks.remainder() {
            t += s.reduce_add(f.apply(s, s.load_partial(&[v]))) as f64;
        }
        total += t;
    }
    total
}

/// (mean, 1 / sqrt(biased var + eps)) of `x`.
#[inline(always)]
fn moments<S: Isa>(s: S, x: &[f32], eps: f32) -> (f32, f32) {
    let n = x.len() as f64;
    let mean = (sum(s, x, Identity) / n) as f32;
    // Lanes past a remainder are zero-padded: (0 - mean)^2 must not count.
    let full = x.len() / S::LANES * S::LANES;
    let mut var = sum(s, &x[..full], SquaredDeviation(mean));
    for &v in &x[full..] {
        let d = (v - mean) as f64;
        var += d * d;
    }
    let inv = (1.0 / (var / n + eps as f64).sqrt()) as f32;
    (mean, inv)
}

/// Pixels per task of [`instance_norm_hwc`]; partial sums per task are
/// combined in f64 in task order (deterministic for any thread count).
const HWC_CHUNK: usize = 256;

struct ChannelSums<'a> {
    x: &'a [f32],
    c: usize,
    /// Subtract and square (the variance pass) when given.
    mean: Option<&'a [f32]>,
    out: &'a mut [f64],
}

impl SimdOp for ChannelSums<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Isa>(self, s: S) {
        let c = self.c;
        let mut acc = vec![0f32; c];
        for px in self.x.chunks_exact(c) {
            let mut j = 0;
            while j + S::LANES <= c {
                let mut v = s.load(&px[j..]);
                if let Some(m) = self.mean {
                    let d = s.sub(v, s.load(&m[j..]));
                    v = s.mul(d, d);
                }
                let sum = s.add(s.load(&acc[j..]), v);
                s.store(&mut acc[j..], sum);
                j += S::LANES;
            }
            for jj in j..c {
                let v = match self.mean {
                    Some(m) => (px[jj] - m[jj]) * (px[jj] - m[jj]),
                    None => px[jj],
                };
                acc[jj] += v;
            }
        }
        for (o, a) in self.out.iter_mut().zip(&acc) {
            *o = *a as f64;
        }
    }
}

/// Per-channel sums of an HWC map (of squared deviations from `mean` if given).
fn channel_sums(x: &[f32], c: usize, mean: Option<&[f32]>) -> Vec<f64> {
    let chunks = (x.len() / c).div_ceil(HWC_CHUNK);
    let mut partial = vec![0f64; chunks * c];
    crate::par::for_each_chunk(&mut partial, c, |i, out| {
        let xs = &x[i * HWC_CHUNK * c..((i + 1) * HWC_CHUNK * c).min(x.len())];
        dispatch(ChannelSums {
            x: xs,
            c,
            mean,
            out,
        })
    });
    let mut total = vec![0f64; c];
    for p in partial.chunks_exact(c) {
        for (t, v) in total.iter_mut().zip(p) {
            *t += v;
        }
    }
    total
}

/// Instance norm of an HWC map (`hw` pixels of `c` channels), in place: per
/// channel (x - mean) / sqrt(biased var + eps), no affine; then ReLU if
/// `relu`.
pub fn instance_norm_hwc(x: &mut [f32], hw: usize, c: usize, eps: f32, relu: bool) {
    assert_eq!(x.len(), hw * c, "instance_norm_hwc: not {hw}x{c}");
    if hw == 0 || c == 0 {
        return;
    }
    let n = hw as f64;
    let mean: Vec<f32> = channel_sums(x, c, None)
        .iter()
        .map(|s| (s / n) as f32)
        .collect();
    let inv: Vec<f32> = channel_sums(x, c, Some(&mean))
        .iter()
        .map(|v| (1.0 / (v / n + eps as f64).sqrt()) as f32)
        .collect();
    crate::par::for_each_chunk(x, HWC_CHUNK * c, |_, xs| {
        for px in xs.chunks_exact_mut(c) {
            for ((v, m), iv) in px.iter_mut().zip(&mean).zip(&inv) {
                let y = (*v - m) * iv;
                *v = if relu { y.max(0.0) } else { y };
            }
        }
    });
}

/// Scalar reference for [`instance_norm_hwc`] (f64 throughout).
pub fn instance_norm_hwc_scalar(x: &mut [f32], hw: usize, c: usize, eps: f32, relu: bool) {
    for ch in 0..c {
        let n = hw as f64;
        let mean = (0..hw).map(|p| x[p * c + ch] as f64).sum::<f64>() / n;
        let var = (0..hw)
            .map(|p| (x[p * c + ch] as f64 - mean).powi(2))
            .sum::<f64>()
            / n;
        let inv = 1.0 / (var + eps as f64).sqrt();
        for p in 0..hw {
            let y = ((x[p * c + ch] as f64 - mean) * inv) as f32;
            x[p * c + ch] = if relu { y.max(0.0) } else { y };
        }
    }
}

struct LayerNorm<'a> {
    x: &'a [f32],
    out: &'a mut [f32],
    cols: usize,
    eps: f32,
    affine: Option<(&'a [f32], &'a [f32])>,
}

impl SimdOp for LayerNorm<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Isa>(self, s: S) {
        let cols = self.cols;
        for (row, o) in self
            .x
            .chunks_exact(cols)
            .zip(self.out.chunks_exact_mut(cols))
        {
            let (mean, inv) = moments(s, row, self.eps);
            let (m, iv) = (s.splat(mean), s.splat(inv));
            let full = cols / S::LANES * S::LANES;
            let mut j = 0;
            while j < full {
                let mut y = s.mul(s.sub(s.load(&row[j..]), m), iv);
                if let Some((g, b)) = self.affine {
                    y = s.fma(y, s.load(&g[j..]), s.load(&b[j..]));
                }
                s.store(&mut o[j..], y);
                j += S::LANES;
            }
            for j in full..cols {
                let y = (row[j] - mean) * inv;
                o[j] = match self.affine {
                    Some((g, b)) => y * g[j] + b[j],
                    None => y,
                };
            }
        }
    }
}

/// Layer norm of each `cols`-wide row of `x` into `out`: (x - mean) /
/// sqrt(var + eps) * gamma + beta (affine when both are given).
pub fn layer_norm(
    x: &[f32],
    out: &mut [f32],
    cols: usize,
    eps: f32,
    affine: Option<(&[f32], &[f32])>,
) {
    assert_eq!(x.len(), out.len(), "layer_norm: length mismatch");
    if cols == 0 {
        return;
    }
    if let Some((g, b)) = affine {
        assert!(
            g.len() == cols && b.len() == cols,
            "layer_norm: affine width"
        );
    }
    // Rows per task: enough work to amortise scheduling.
    let rows_per = (16384 / cols).max(1);
    let chunk = rows_per * cols;
    crate::par::for_each_chunk(out, chunk, |i, o| {
        let xs = &x[i * chunk..i * chunk + o.len()];
        dispatch(LayerNorm {
            x: xs,
            out: o,
            cols,
            eps,
            affine,
        })
    });
}

/// Scalar reference for [`layer_norm`] (f64 arithmetic).
pub fn layer_norm_scalar(
    x: &[f32],
    out: &mut [f32],
    cols: usize,
    eps: f32,
    affine: Option<(&[f32], &[f32])>,
) {
    if cols == 0 {
        return;
    }
    for (row, o) in x.chunks_exact(cols).zip(out.chunks_exact_mut(cols)) {
        let n = cols as f64;
        let mean = row.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
        let inv = 1.0 / (var + eps as f64).sqrt();
        for j in 0..cols {
            let y = (row[j] as f64 - mean) * inv;
            o[j] = match affine {
                Some((g, b)) => (y * g[j] as f64 + b[j] as f64) as f32,
                None => y as f32,
            };
        }
    }
}

/// How an L2 normalisation guards against zero vectors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum L2Guard {
    /// x / max(|x|, eps) (PyTorch `F.normalize`).
    MaxNorm(f32),
    /// x / sqrt(max(|x|^2, eps)).
    MaxSquared(f32),
}

/// L2-normalises each `cols`-wide row of `x` in place.
pub fn l2_normalize_rows(x: &mut [f32], cols: usize, guard: L2Guard) {
    if cols == 0 {
        return;
    }
    for row in x.chunks_exact_mut(cols) {
        let sq: f64 = row.iter().map(|&v| (v as f64) * (v as f64)).sum();
        let denom = match guard {
            L2Guard::MaxNorm(eps) => sq.sqrt().max(eps as f64),
            L2Guard::MaxSquared(eps) => sq.max(eps as f64).sqrt(),
        };
        let inv = 1.0 / denom;
        for v in row.iter_mut() {
            *v = (*v as f64 * inv) as f32;
        }
    }
}
