//! Vector primitives on f32 slices: SIMD (`wide::f32x8`) with scalar references.

use wide::f32x8;

const LANES: usize = 8;

#[inline(always)]
fn load(s: &[f32]) -> f32x8 {
    f32x8::from(<[f32; 8]>::try_from(&s[..LANES]).expect("8 lanes"))
}

/// Dot product of two equal-length slices.
#[inline]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "dot: length mismatch");
    let n = a.len() / LANES * LANES;
    let mut acc0 = f32x8::ZERO;
    let mut acc1 = f32x8::ZERO;
    let mut i = 0;
    while i + 2 * LANES <= n {
        acc0 = load(&a[i..]).mul_add(load(&b[i..]), acc0);
        acc1 = load(&a[i + LANES..]).mul_add(load(&b[i + LANES..]), acc1);
        i += 2 * LANES;
    }
    if i < n {
        acc0 = load(&a[i..]).mul_add(load(&b[i..]), acc0);
    }
    let mut s = (acc0 + acc1).reduce_add();
    for j in n..a.len() {
        s += a[j] * b[j];
    }
    s
}

/// Scalar reference for [`dot`].
pub fn dot_scalar(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `y += alpha * x`.
#[inline]
pub fn axpy(alpha: f32, x: &[f32], y: &mut [f32]) {
    assert_eq!(x.len(), y.len(), "axpy: length mismatch");
    let n = x.len() / LANES * LANES;
    let a = f32x8::splat(alpha);
    let mut i = 0;
    while i < n {
        let r = load(&x[i..]).mul_add(a, load(&y[i..]));
        y[i..i + LANES].copy_from_slice(&r.to_array());
        i += LANES;
    }
    for j in n..x.len() {
        y[j] += alpha * x[j];
    }
}

/// Scalar reference for [`axpy`].
pub fn axpy_scalar(alpha: f32, x: &[f32], y: &mut [f32]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

/// `y = a * wa + b * wb + c * wc + d * wd`, element-wise (bilinear blends).
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn blend4(
    y: &mut [f32],
    a: &[f32],
    wa: f32,
    b: &[f32],
    wb: f32,
    c: &[f32],
    wc: f32,
    d: &[f32],
    wd: f32,
) {
    let len = y.len();
    assert!(a.len() == len && b.len() == len && c.len() == len && d.len() == len);
    let n = len / LANES * LANES;
    let (va, vb, vc, vd) = (
        f32x8::splat(wa),
        f32x8::splat(wb),
        f32x8::splat(wc),
        f32x8::splat(wd),
    );
    let mut i = 0;
    while i < n {
        let r = load(&a[i..]) * va + load(&b[i..]) * vb + load(&c[i..]) * vc + load(&d[i..]) * vd;
        y[i..i + LANES].copy_from_slice(&r.to_array());
        i += LANES;
    }
    for j in n..len {
        y[j] = a[j] * wa + b[j] * wb + c[j] * wc + d[j] * wd;
    }
}

/// Scalar reference for [`blend4`].
#[allow(clippy::too_many_arguments)]
pub fn blend4_scalar(
    y: &mut [f32],
    a: &[f32],
    wa: f32,
    b: &[f32],
    wb: f32,
    c: &[f32],
    wc: f32,
    d: &[f32],
    wd: f32,
) {
    for j in 0..y.len() {
        y[j] = a[j] * wa + b[j] * wb + c[j] * wc + d[j] * wd;
    }
}

/// `y += x`, element-wise.
pub fn add_assign(y: &mut [f32], x: &[f32]) {
    axpy(1.0, x, y);
}
