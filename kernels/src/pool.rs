//! Pooling.

use crate::simd::{dispatch, Isa, SimdOp};

/// 2x2 average pooling with stride 2 of an HWC map (odd last row/column
/// dropped, as PyTorch's `avg_pool2d(2, 2)`). Returns the new (h, w).
pub fn avg_pool2x2_hwc(
    x: &[f32],
    h: usize,
    w: usize,
    c: usize,
    out: &mut Vec<f32>,
) -> (usize, usize) {
    assert_eq!(x.len(), h * w * c, "avg_pool: input is not {h}x{w}x{c}");
    let (ho, wo) = (h / 2, w / 2);
    out.clear();
    out.resize(ho * wo * c, 0.0);
    dispatch(Pool { x, w, c, wo, out });
    (ho, wo)
}

/// Scalar reference for [`avg_pool2x2_hwc`].
pub fn avg_pool2x2_hwc_scalar(x: &[f32], h: usize, w: usize, c: usize) -> Vec<f32> {
    let (ho, wo) = (h / 2, w / 2);
    let mut out = vec![0f32; ho * wo * c];
    let p = |yy: usize, xx: usize, i: usize| x[(yy * w + xx) * c + i];
    for y in 0..ho {
        for xo in 0..wo {
            for i in 0..c {
                out[(y * wo + xo) * c + i] = (p(2 * y, 2 * xo, i)
                    + p(2 * y, 2 * xo + 1, i)
                    + p(2 * y + 1, 2 * xo, i)
                    + p(2 * y + 1, 2 * xo + 1, i))
                    * 0.25;
            }
        }
    }
    out
}

struct Pool<'a> {
    x: &'a [f32],
    w: usize,
    c: usize,
    wo: usize,
    out: &'a mut [f32],
}

impl SimdOp for Pool<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Isa>(self, s: S) {
        let Pool { x, w, c, wo, out } = self;
        if c == 0 || wo == 0 {
            return;
        }
        for (i, o) in out.chunks_exact_mut(c).enumerate() {
            pool_pixel(s, x, w, c, i / wo, i % wo, o);
        }
    }
}

/// Pixel (`y`, `xo`) of [`avg_pool2x2_hwc`] of `x` (`w` pixels per row of
/// `c` channels) into `out`: `((a + b) + c + d) * 0.25`, the one definition
/// of a pooled value, shared with the sampler that pools on the fly so
/// that both give the same bits.
#[inline(always)]
pub(crate) fn pool_pixel<S: Isa>(
    s: S,
    x: &[f32],
    w: usize,
    c: usize,
    y: usize,
    xo: usize,
    out: &mut [f32],
) {
    let at = |yy: usize, xx: usize| (yy * w + xx) * c;
    let px = [
        at(2 * y, 2 * xo),
        at(2 * y, 2 * xo + 1),
        at(2 * y + 1, 2 * xo),
        at(2 * y + 1, 2 * xo + 1),
    ];
    let quarter = s.splat(0.25);
    let mut i = 0;
    while i < c {
        let lanes = S::LANES.min(c - i);
        let ld = |o: usize| s.load_n(&x[o + i..], lanes);
        let sum = s.add(s.add(s.add(ld(px[0]), ld(px[1])), ld(px[2])), ld(px[3]));
        let v = s.mul(sum, quarter);
        s.store_n(&mut out[i..], lanes, v);
        i += lanes;
    }
}
