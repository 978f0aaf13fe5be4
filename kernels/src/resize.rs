//! Bilinear resizing with `align_corners=True` (PyTorch `F.interpolate`):
//! output index i samples input position i * (in - 1) / (out - 1).

/// Source index pair and weight of the upper one for each output position.
fn taps(n_in: usize, n_out: usize) -> Vec<(usize, usize, f32)> {
    let scale = if n_out > 1 {
        (n_in as f64 - 1.0) / (n_out as f64 - 1.0)
    } else {
        0.0
    };
    (0..n_out)
        .map(|i| {
            let src = scale * i as f64;
            let i0 = (src.floor() as usize).min(n_in - 1);
            let i1 = if i0 + 1 < n_in { i0 + 1 } else { i0 };
            (i0, i1, (src - i0 as f64) as f32)
        })
        .collect()
}

/// Resizes an HWC map (`[h][w][c]`) to `ho` x `wo`, writing pixel (y, x)'s
/// `c` values at `out[(y * wo + x) * ld + off..]` (so several maps can be
/// concatenated along channels in place).
#[allow(clippy::too_many_arguments)]
pub fn resize_bilinear_hwc(
    x: &[f32],
    h: usize,
    w: usize,
    c: usize,
    ho: usize,
    wo: usize,
    out: &mut [f32],
    ld: usize,
    off: usize,
) {
    assert_eq!(x.len(), h * w * c, "resize: input is not {h}x{w}x{c}");
    assert!(
        off + c <= ld,
        "resize: channels {off}..{} past the stride {ld}",
        off + c
    );
    assert_eq!(
        out.len(),
        ho * wo * ld,
        "resize: output is not {ho}x{wo}x{ld}"
    );
    if ho * wo == 0 || h * w == 0 {
        return;
    }
    let ty = taps(h, ho);
    let tx = taps(w, wo);
    crate::par::for_each_chunk(out, wo * ld, |oy, row| {
        let (y0, y1, ly) = ty[oy];
        for (ox, &(x0, x1, lx)) in tx.iter().enumerate() {
            let px = |y: usize, xx: usize| &x[(y * w + xx) * c..(y * w + xx + 1) * c];
            let (a, b, cc, d) = (px(y0, x0), px(y0, x1), px(y1, x0), px(y1, x1));
            let o = &mut row[ox * ld + off..ox * ld + off + c];
            for i in 0..c {
                let top = (1.0 - lx) * a[i] + lx * b[i];
                let bot = (1.0 - lx) * cc[i] + lx * d[i];
                o[i] = (1.0 - ly) * top + ly * bot;
            }
        }
    });
}

/// Resizes an 8-bit HWC image (`[h][w][c]`) to f32 `[ho][wo][c]` (values
/// stay in 0..=255), so a frame is resized before anything holds it as float.
pub fn resize_bilinear_u8_hwc(
    x: &[u8],
    h: usize,
    w: usize,
    c: usize,
    ho: usize,
    wo: usize,
    out: &mut [f32],
) {
    assert_eq!(x.len(), h * w * c, "resize: input is not {h}x{w}x{c}");
    assert_eq!(
        out.len(),
        ho * wo * c,
        "resize: output is not {ho}x{wo}x{c}"
    );
    if ho * wo == 0 || h * w == 0 {
        return;
    }
    let ty = taps(h, ho);
    let tx = taps(w, wo);
    crate::par::for_each_chunk(out, wo * c, |oy, row| {
        let (y0, y1, ly) = ty[oy];
        for (ox, &(x0, x1, lx)) in tx.iter().enumerate() {
            for ch in 0..c {
                let v = |y: usize, xx: usize| x[(y * w + xx) * c + ch] as f32;
                let top = (1.0 - lx) * v(y0, x0) + lx * v(y0, x1);
                let bot = (1.0 - lx) * v(y1, x0) + lx * v(y1, x1);
                row[ox * c + ch] = (1.0 - ly) * top + ly * bot;
            }
        }
    });
}
