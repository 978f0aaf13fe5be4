//! The bilinear blend of four f32 slices (`wide::f32x8`) with its scalar reference.

use wide::f32x8;

const LANES: usize = 8;

#[inline(always)]
fn load(s: &[f32]) -> f32x8 {
    f32x8::from(<[f32; 8]>::try_from(&s[..LANES]).expect("8 lanes"))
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
