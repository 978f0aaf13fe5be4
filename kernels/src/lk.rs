//! Inner loops of pyramidal Lucas-Kanade tracking on single-channel f32
//! images (`[h][w]` row-major, pixel centres at integer coordinates):
//! Scharr gradients, bilinear patch extraction, the 2x2 Gauss-Newton
//! Hessian, the steepest-descent residual and normalised cross-correlation.
//!
//! Each SIMD kernel (`wide::f32x8`) has a scalar reference (`*_scalar`) that
//! `tests/against_scalar.rs` compares against on awkward sizes.

use wide::f32x8;

const LANES: usize = 8;

#[inline(always)]
fn load(s: &[f32]) -> f32x8 {
    f32x8::from(<[f32; 8]>::try_from(&s[..LANES]).expect("8 lanes"))
}

/// Scharr derivative at (x, y) with replicated borders (scalar).
#[inline]
fn scharr_at(img: &[f32], h: usize, w: usize, x: usize, y: usize) -> (f32, f32) {
    let xm = x.saturating_sub(1);
    let xp = (x + 1).min(w - 1);
    let ym = y.saturating_sub(1);
    let yp = (y + 1).min(h - 1);
    let p = |xx: usize, yy: usize| img[yy * w + xx];
    let gx = (3.0 * (p(xp, ym) - p(xm, ym))
        + 10.0 * (p(xp, y) - p(xm, y))
        + 3.0 * (p(xp, yp) - p(xm, yp)))
        / 32.0;
    let gy = (3.0 * (p(xm, yp) - p(xm, ym))
        + 10.0 * (p(x, yp) - p(x, ym))
        + 3.0 * (p(xp, yp) - p(xp, ym)))
        / 32.0;
    (gx, gy)
}

/// Image gradients (d/dx, d/dy) of `img` (`[h][w]`) by the Scharr operator
/// (`[3 10 3] x [-1 0 1] / 32`, intensity units per pixel), borders
/// replicated. `gx` and `gy` have `h * w` elements.
pub fn gradients(img: &[f32], h: usize, w: usize, gx: &mut [f32], gy: &mut [f32]) {
    assert!(img.len() == h * w && gx.len() == h * w && gy.len() == h * w);
    let (c3, c10, inv) = (
        f32x8::splat(3.0),
        f32x8::splat(10.0),
        f32x8::splat(1.0 / 32.0),
    );
    for y in 0..h {
        let ym = y.saturating_sub(1) * w;
        let yc = y * w;
        let yp = (y + 1).min(h - 1) * w;
        // Interior columns 1..w-1 in blocks of 8, the rest scalar.
        let mut x = 1;
        while w >= 2 && x + LANES < w {
            let l = |row: usize, dx: isize| load(&img[(row as isize + x as isize + dx) as usize..]);
            let dxm = l(ym, 1) - l(ym, -1);
            let dxc = l(yc, 1) - l(yc, -1);
            let dxp = l(yp, 1) - l(yp, -1);
            let vx = (c3 * dxm + c10 * dxc + c3 * dxp) * inv;
            let dym = l(yp, -1) - l(ym, -1);
            let dyc = l(yp, 0) - l(ym, 0);
            let dyp = l(yp, 1) - l(ym, 1);
            let vy = (c3 * dym + c10 * dyc + c3 * dyp) * inv;
            gx[yc + x..yc + x + LANES].copy_from_slice(&vx.to_array());
            gy[yc + x..yc + x + LANES].copy_from_slice(&vy.to_array());
            x += LANES;
        }
        let done = x;
        for xx in (0..w).filter(|&xx| xx == 0 || xx >= done) {
            let (a, b) = scharr_at(img, h, w, xx, y);
            gx[yc + xx] = a;
            gy[yc + xx] = b;
        }
    }
}

/// Scalar reference for [`gradients`].
pub fn gradients_scalar(img: &[f32], h: usize, w: usize, gx: &mut [f32], gy: &mut [f32]) {
    for y in 0..h {
        for x in 0..w {
            let (a, b) = scharr_at(img, h, w, x, y);
            gx[y * w + x] = a;
            gy[y * w + x] = b;
        }
    }
}

/// Bilinear value at (x, y) with coordinates clamped to the image (scalar).
#[inline]
pub fn bilinear_clamped(img: &[f32], h: usize, w: usize, x: f32, y: f32) -> f32 {
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    let x0 = (x.floor() as usize).min(w - 1);
    let y0 = (y.floor() as usize).min(h - 1);
    let x1 = (x0 + 1).min(w - 1);
    let y1 = (y0 + 1).min(h - 1);
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let p = |xx: usize, yy: usize| img[yy * w + xx];
    (p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx) * (1.0 - fy)
        + (p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx) * fy
}

/// Samples the `(2r+1) x (2r+1)` patch of `img` (`[h][w]`) centred at
/// (cx, cy) pixels: `out[(dy+r)*(2r+1) + dx+r] = img(cx+dx, cy+dy)`,
/// bilinear, coordinates clamped to the image. Returns whether the whole
/// patch (and its bilinear support) lies inside the image; non-finite
/// centres give `false` and a zero patch.
pub fn sample_patch(
    img: &[f32],
    h: usize,
    w: usize,
    cx: f32,
    cy: f32,
    r: usize,
    out: &mut [f32],
) -> bool {
    let s = 2 * r + 1;
    assert!(img.len() == h * w && out.len() == s * s);
    if !(cx.is_finite() && cy.is_finite()) {
        out.fill(0.0);
        return false;
    }
    let x0 = cx.floor();
    let y0 = cy.floor();
    let inside = x0 - r as f32 >= 0.0
        && x0 + r as f32 + 1.0 <= (w - 1) as f32
        && y0 - r as f32 >= 0.0
        && y0 + r as f32 + 1.0 <= (h - 1) as f32;
    if !inside {
        sample_patch_scalar(img, h, w, cx, cy, r, out);
        return false;
    }
    let (fx, fy) = (cx - x0, cy - y0);
    let (wa, wb, wc, wd) = (
        (1.0 - fx) * (1.0 - fy),
        fx * (1.0 - fy),
        (1.0 - fx) * fy,
        fx * fy,
    );
    let (xs, ys) = (x0 as usize - r, y0 as usize - r);
    for dy in 0..s {
        let top = (ys + dy) * w + xs;
        let bot = top + w;
        crate::vec::blend4(
            &mut out[dy * s..(dy + 1) * s],
            &img[top..top + s],
            wa,
            &img[top + 1..top + 1 + s],
            wb,
            &img[bot..bot + s],
            wc,
            &img[bot + 1..bot + 1 + s],
            wd,
        );
    }
    true
}

/// Scalar reference for [`sample_patch`] (always the clamped path; returns
/// the same inside flag).
pub fn sample_patch_scalar(
    img: &[f32],
    h: usize,
    w: usize,
    cx: f32,
    cy: f32,
    r: usize,
    out: &mut [f32],
) -> bool {
    let s = 2 * r + 1;
    if !(cx.is_finite() && cy.is_finite()) {
        out.fill(0.0);
        return false;
    }
    for dy in 0..s {
        for dx in 0..s {
            out[dy * s + dx] = bilinear_clamped(
                img,
                h,
                w,
                cx + dx as f32 - r as f32,
                cy + dy as f32 - r as f32,
            );
        }
    }
    let (x0, y0) = (cx.floor(), cy.floor());
    x0 - r as f32 >= 0.0
        && x0 + r as f32 + 1.0 <= (w - 1) as f32
        && y0 - r as f32 >= 0.0
        && y0 + r as f32 + 1.0 <= (h - 1) as f32
}

/// The Gauss-Newton Hessian of a translation warp: `[sum gx^2, sum gx gy,
/// sum gy^2]` over equal-length gradient patches.
pub fn hessian(gx: &[f32], gy: &[f32]) -> [f32; 3] {
    assert_eq!(gx.len(), gy.len());
    let n = gx.len() / LANES * LANES;
    let (mut a, mut b, mut c) = (f32x8::ZERO, f32x8::ZERO, f32x8::ZERO);
    let mut i = 0;
    while i < n {
        let (x, y) = (load(&gx[i..]), load(&gy[i..]));
        a = x.mul_add(x, a);
        b = x.mul_add(y, b);
        c = y.mul_add(y, c);
        i += LANES;
    }
    let mut s = [a.reduce_add(), b.reduce_add(), c.reduce_add()];
    for j in n..gx.len() {
        s[0] += gx[j] * gx[j];
        s[1] += gx[j] * gy[j];
        s[2] += gy[j] * gy[j];
    }
    s
}

/// Scalar reference for [`hessian`].
pub fn hessian_scalar(gx: &[f32], gy: &[f32]) -> [f32; 3] {
    let mut s = [0.0f32; 3];
    for (x, y) in gx.iter().zip(gy) {
        s[0] += x * x;
        s[1] += x * y;
        s[2] += y * y;
    }
    s
}

/// The steepest-descent residual of inverse-compositional LK:
/// `[sum gx e, sum gy e, sum e^2, sum e]` with `e = warped - template`,
/// over equal-length patches (`gx`, `gy` the template's gradients).
pub fn residual(gx: &[f32], gy: &[f32], template: &[f32], warped: &[f32]) -> [f32; 4] {
    let len = gx.len();
    assert!(gy.len() == len && template.len() == len && warped.len() == len);
    let n = len / LANES * LANES;
    let (mut a, mut b, mut c, mut d) = (f32x8::ZERO, f32x8::ZERO, f32x8::ZERO, f32x8::ZERO);
    let mut i = 0;
    while i < n {
        let e = load(&warped[i..]) - load(&template[i..]);
        a = load(&gx[i..]).mul_add(e, a);
        b = load(&gy[i..]).mul_add(e, b);
        c = e.mul_add(e, c);
        d += e;
        i += LANES;
    }
    let mut s = [
        a.reduce_add(),
        b.reduce_add(),
        c.reduce_add(),
        d.reduce_add(),
    ];
    for j in n..len {
        let e = warped[j] - template[j];
        s[0] += gx[j] * e;
        s[1] += gy[j] * e;
        s[2] += e * e;
        s[3] += e;
    }
    s
}

/// Scalar reference for [`residual`].
pub fn residual_scalar(gx: &[f32], gy: &[f32], template: &[f32], warped: &[f32]) -> [f32; 4] {
    let mut s = [0.0f32; 4];
    for j in 0..gx.len() {
        let e = warped[j] - template[j];
        s[0] += gx[j] * e;
        s[1] += gy[j] * e;
        s[2] += e * e;
        s[3] += e;
    }
    s
}

/// Weighted normal equations of one robust (iteratively reweighted)
/// Gauss-Newton step, with Tukey's biweight `w = (1 - u^2)^2` for `|u| < 1`
/// and 0 beyond, `u = (e - centre) / scale`, over equal-length patches
/// (`gx`, `gy` the template's gradients, `e` the residual). Returns
/// `[sum w, sum w gx, sum w gy, sum w e, sum w gx^2, sum w gx gy,
/// sum w gy^2, sum w gx e, sum w gy e]`. `scale` must be positive.
pub fn tukey_normal_equations(
    gx: &[f32],
    gy: &[f32],
    e: &[f32],
    centre: f32,
    scale: f32,
) -> [f32; 9] {
    let len = gx.len();
    assert!(gy.len() == len && e.len() == len && scale > 0.0);
    let n = len / LANES * LANES;
    let mut acc = [f32x8::ZERO; 9];
    let (c, inv, one) = (
        f32x8::splat(centre),
        f32x8::splat(1.0 / scale),
        f32x8::splat(1.0),
    );
    let mut i = 0;
    while i < n {
        let (x, y, r) = (load(&gx[i..]), load(&gy[i..]), load(&e[i..]));
        let u = (r - c) * inv;
        let t = (one - u * u).max(f32x8::ZERO);
        let w = t * t;
        let (wx, wy) = (w * x, w * y);
        acc[0] += w;
        acc[1] += wx;
        acc[2] += wy;
        acc[3] = w.mul_add(r, acc[3]);
        acc[4] = wx.mul_add(x, acc[4]);
        acc[5] = wx.mul_add(y, acc[5]);
        acc[6] = wy.mul_add(y, acc[6]);
        acc[7] = wx.mul_add(r, acc[7]);
        acc[8] = wy.mul_add(r, acc[8]);
        i += LANES;
    }
    let mut s = acc.map(|a| a.reduce_add());
    tukey_accumulate(&gx[n..], &gy[n..], &e[n..], centre, scale, &mut s);
    s
}

/// Scalar reference for [`tukey_normal_equations`].
pub fn tukey_normal_equations_scalar(
    gx: &[f32],
    gy: &[f32],
    e: &[f32],
    centre: f32,
    scale: f32,
) -> [f32; 9] {
    let mut s = [0.0f32; 9];
    tukey_accumulate(gx, gy, e, centre, scale, &mut s);
    s
}

/// Adds the scalar terms of [`tukey_normal_equations`] to `s`.
fn tukey_accumulate(gx: &[f32], gy: &[f32], e: &[f32], centre: f32, scale: f32, s: &mut [f32; 9]) {
    for j in 0..gx.len() {
        let u = (e[j] - centre) / scale;
        let t = (1.0 - u * u).max(0.0);
        let w = t * t;
        let (x, y, r) = (gx[j], gy[j], e[j]);
        for (acc, v) in s.iter_mut().zip([
            w,
            w * x,
            w * y,
            w * r,
            w * x * x,
            w * x * y,
            w * y * y,
            w * x * r,
            w * y * r,
        ]) {
            *acc += v;
        }
    }
}

/// Normalised cross-correlation of two equal-length patches, in [-1, 1];
/// 0 when either patch is flat (zero variance) or empty.
pub fn ncc(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    let len = a.len();
    let n = len / LANES * LANES;
    let (mut sa, mut sb, mut saa, mut sbb, mut sab) = (
        f32x8::ZERO,
        f32x8::ZERO,
        f32x8::ZERO,
        f32x8::ZERO,
        f32x8::ZERO,
    );
    let mut i = 0;
    while i < n {
        let (x, y) = (load(&a[i..]), load(&b[i..]));
        sa += x;
        sb += y;
        saa = x.mul_add(x, saa);
        sbb = y.mul_add(y, sbb);
        sab = x.mul_add(y, sab);
        i += LANES;
    }
    let mut s = [
        sa.reduce_add() as f64,
        sb.reduce_add() as f64,
        saa.reduce_add() as f64,
        sbb.reduce_add() as f64,
        sab.reduce_add() as f64,
    ];
    for j in n..len {
        let (x, y) = (a[j] as f64, b[j] as f64);
        s[0] += x;
        s[1] += y;
        s[2] += x * x;
        s[3] += y * y;
        s[4] += x * y;
    }
    ncc_from_sums(len, s)
}

fn ncc_from_sums(len: usize, s: [f64; 5]) -> f32 {
    if len == 0 {
        return 0.0;
    }
    let n = len as f64;
    let va = s[2] - s[0] * s[0] / n;
    let vb = s[3] - s[1] * s[1] / n;
    let cov = s[4] - s[0] * s[1] / n;
    // Relative floor: patches whose variance is rounding noise are flat.
    let floor = 1e-6 * (s[2] + s[3]).max(1e-12);
    if va <= floor || vb <= floor {
        return 0.0;
    }
    (cov / (va * vb).sqrt()).clamp(-1.0, 1.0) as f32
}

/// Scalar reference for [`ncc`].
pub fn ncc_scalar(a: &[f32], b: &[f32]) -> f32 {
    let mut s = [0.0f64; 5];
    for (&x, &y) in a.iter().zip(b) {
        let (x, y) = (x as f64, y as f64);
        s[0] += x;
        s[1] += y;
        s[2] += x * x;
        s[3] += y * y;
        s[4] += x * y;
    }
    ncc_from_sums(a.len(), s)
}
