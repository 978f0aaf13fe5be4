//! Pooling.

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
    for y in 0..ho {
        for xo in 0..wo {
            let o = &mut out[(y * wo + xo) * c..(y * wo + xo + 1) * c];
            avg_pool2x2_pixel(x, w, c, y, xo, o);
        }
    }
    (ho, wo)
}

/// Pixel (`y`, `xo`) of [`avg_pool2x2_hwc`] of `x` (`w` pixels per row of
/// `c` channels) into `out`: the one definition of a pooled value, shared
/// with the samplers that pool on the fly so that both give the same bits.
#[inline]
pub fn avg_pool2x2_pixel(x: &[f32], w: usize, c: usize, y: usize, xo: usize, out: &mut [f32]) {
    let p = |yy: usize, xx: usize| &x[(yy * w + xx) * c..(yy * w + xx + 1) * c];
    let (a, b, cc, d) = (
        p(2 * y, 2 * xo),
        p(2 * y, 2 * xo + 1),
        p(2 * y + 1, 2 * xo),
        p(2 * y + 1, 2 * xo + 1),
    );
    for (i, o) in out[..c].iter_mut().enumerate() {
        *o = (a[i] + b[i] + cc[i] + d[i]) * 0.25;
    }
}
