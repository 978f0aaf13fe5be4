//! Every kernel against its scalar reference, on shapes that straddle the
//! vector width and the GEMM tiles (1, odd, non-multiples of 8).

mod common;

use common::{assert_close, values};

use mvtap_kernels::conv::{conv2d_hwc_scalar, Conv2d, PackedConv};
use mvtap_kernels::gemm::Precision;
use mvtap_kernels::sample::{bilinear_hwc, bilinear_hwc_scalar, Padding};
use mvtap_kernels::vec::{blend4, blend4_scalar};

const SIZES: [usize; 9] = [1, 2, 3, 7, 8, 9, 15, 17, 33];

#[test]
fn vector_ops() {
    for &n in &SIZES {
        let a = values(n, 1);
        let b = values(n, 2);
        let (c, d) = (values(n, 4), values(n, 5));
        let mut o1 = vec![0.0; n];
        let mut o2 = vec![0.0; n];
        blend4(&mut o1, &a, 0.1, &b, 0.2, &c, 0.3, &d, 0.4);
        blend4_scalar(&mut o2, &a, 0.1, &b, 0.2, &c, 0.3, &d, 0.4);
        assert_eq!(o1, o2);
    }
}

#[test]
fn convolutions() {
    for &(ci, co, k, s, p) in &[
        (3, 5, 7, 2, 3),
        (4, 3, 3, 1, 1),
        (5, 6, 3, 2, 1),
        (6, 4, 1, 2, 0),
        (7, 9, 1, 1, 0),
        (70, 66, 3, 1, 1),
    ] {
        for &(h, w) in &[(1, 1), (5, 7), (9, 4), (16, 13)] {
            let cfg = Conv2d {
                in_channels: ci,
                out_channels: co,
                kernel: k,
                stride: s,
                padding: p,
            };
            let (ho, wo) = cfg.output_size(h, w);
            let x = values(ci * h * w, 11);
            let wt = values(co * ci * k * k, 12);
            let b = values(co, 13);
            let mut o1 = vec![0.0; co * ho * wo];
            let mut o2 = vec![0.0; co * ho * wo];
            PackedConv::new(cfg, &wt).forward(&x, h, w, Some(&b), &mut o1, Precision::Exact);
            conv2d_hwc_scalar(&cfg, &x, h, w, &wt, Some(&b), &mut o2);
            assert_close(
                &format!("conv {ci}->{co} k{k} s{s} {h}x{w}"),
                &o1,
                &o2,
                1e-4,
            );
            // The direct implicit GEMM (what the 3x3 stride-1 shapes run
            // as Winograd) against the same reference.
            PackedConv::new_direct(cfg, &wt).forward(&x, h, w, Some(&b), &mut o1, Precision::Exact);
            assert_close(
                &format!("direct conv {ci}->{co} k{k} s{s} {h}x{w}"),
                &o1,
                &o2,
                1e-4,
            );
        }
    }
}

#[test]
fn bilinear_sampling() {
    let (h, w, c) = (5, 7, 9);
    let map = values(h * w * c, 14);
    for &(x, y) in &[
        (0.0, 0.0),
        (6.0, 4.0),
        (2.3, 1.7),
        (-1.5, 2.0),
        (7.9, -0.2),
        (3.0, 4.999),
    ] {
        for pad in [Padding::Border, Padding::Zeros] {
            let mut a = vec![0.0; c];
            let mut b = vec![0.0; c];
            bilinear_hwc(&map, h, w, c, x, y, pad, &mut a);
            bilinear_hwc_scalar(&map, h, w, c, x, y, pad, &mut b);
            assert_eq!(a, b);
        }
    }
    // Border padding at an exact corner reads that pixel.
    let mut a = vec![0.0; c];
    bilinear_hwc(&map, h, w, c, 100.0, 100.0, Padding::Border, &mut a);
    assert_eq!(a, &map[(h * w - 1) * c..]);
    // Zeros padding: a sample half a pixel past the edge is half the edge.
    bilinear_hwc(&map, h, w, c, 2.0, -0.5, Padding::Zeros, &mut a);
    let half: Vec<f32> = map[2 * c..3 * c].iter().map(|v| 0.5 * v).collect();
    assert_eq!(a, half);
}

#[test]
fn bilinear_sampling_size_one_axes() {
    // As grid_sample(align_corners=True) behind the reference's
    // 2 / max(size - 1, 1) normalisation: a size-1 axis reads its only
    // pixel at any coordinate, in both paddings; the other axis still pads.
    let (w, c) = (6, 9);
    let row = values(w * c, 17);
    for &y in &[0.0, 0.4, -0.7, 2.5, -3.0, 40.0] {
        for pad in [Padding::Border, Padding::Zeros] {
            // One row: bilinear along x only.
            let mut a = vec![0.0; c];
            let mut b = vec![0.0; c];
            bilinear_hwc(&row, 1, w, c, 2.25, y, pad, &mut a);
            bilinear_hwc_scalar(&row, 1, w, c, 2.25, y, pad, &mut b);
            assert_eq!(a, b, "y {y} {pad:?}");
            let want: Vec<f32> = (0..c)
                .map(|k| 0.75 * row[2 * c + k] + 0.25 * row[3 * c + k])
                .collect();
            assert_close(&format!("one row, y {y} {pad:?}"), &a, &want, 1e-6);
            // One column (the same values stored as a 6x1 map).
            bilinear_hwc(&row, w, 1, c, y, 2.25, pad, &mut b);
            assert_eq!(a, b, "one column, x {y} {pad:?}");
            // A 1x1 map reads its pixel everywhere.
            bilinear_hwc(&row[..c], 1, 1, c, y, -y, pad, &mut a);
            assert_eq!(a, &row[..c], "1x1, {y} {pad:?}");
        }
    }
    // Along the other axis zeros padding still applies.
    let mut a = vec![0.0; c];
    bilinear_hwc(&row, 1, w, c, -0.5, 3.0, Padding::Zeros, &mut a);
    let half: Vec<f32> = row[..c].iter().map(|v| 0.5 * v).collect();
    assert_eq!(a, half);
    bilinear_hwc(&row, 1, w, c, -1.0, 3.0, Padding::Zeros, &mut a);
    assert!(a.iter().all(|&v| v == 0.0));
}

mod lk {
    use super::{assert_close, values, SIZES};
    use mvtap_kernels::lk::*;

    #[test]
    fn gradients_match_scalar() {
        for &h in &[1usize, 2, 3, 9] {
            for &w in &SIZES {
                let img: Vec<f32> = values(h * w, 11).iter().map(|v| v * 100.0).collect();
                let (mut a, mut b) = (vec![0.0; h * w], vec![0.0; h * w]);
                let (mut c, mut d) = (vec![1.0; h * w], vec![1.0; h * w]);
                gradients(&img, h, w, &mut a, &mut b);
                gradients_scalar(&img, h, w, &mut c, &mut d);
                assert_close("gx", &a, &c, 1e-5);
                assert_close("gy", &b, &d, 1e-5);
            }
        }
        // A ramp 2x + 3y has gradient (2, 3) away from the borders.
        let (h, w) = (5, 19);
        let img: Vec<f32> = (0..h * w)
            .map(|i| 2.0 * (i % w) as f32 + 3.0 * (i / w) as f32)
            .collect();
        let (mut gx, mut gy) = (vec![0.0; h * w], vec![0.0; h * w]);
        gradients(&img, h, w, &mut gx, &mut gy);
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                assert!((gx[y * w + x] - 2.0).abs() < 1e-5 && (gy[y * w + x] - 3.0).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn patches_match_scalar() {
        let (h, w) = (23, 29);
        let img = values(h * w, 12);
        for &r in &[0usize, 1, 2, 3, 4, 7] {
            let s = 2 * r + 1;
            for &(cx, cy) in &[
                (11.3f32, 10.7f32),
                (14.0, 11.0),
                (0.2, 5.5),
                (28.9, 22.1),
                (-3.0, 40.0),
                (8.99, 8.01),
            ] {
                let (mut a, mut b) = (vec![0.0; s * s], vec![0.0; s * s]);
                let ia = sample_patch(&img, h, w, cx, cy, r, &mut a);
                let ib = sample_patch_scalar(&img, h, w, cx, cy, r, &mut b);
                assert_eq!(ia, ib, "inside flag r={r} at ({cx},{cy})");
                assert_close("patch", &a, &b, 1e-5);
            }
        }
        // Integer centre reads the pixels themselves.
        let mut p = vec![0.0; 9];
        assert!(sample_patch(&img, h, w, 5.0, 6.0, 1, &mut p));
        assert_eq!(p[4], img[6 * w + 5]);
        assert_eq!(p[0], img[5 * w + 4]);
        assert!(!sample_patch(&img, h, w, f32::NAN, 6.0, 1, &mut p));
    }

    #[test]
    fn sums_match_scalar() {
        for &n in &SIZES {
            let (a, b, c, d) = (values(n, 21), values(n, 22), values(n, 23), values(n, 24));
            let h1 = hessian(&a, &b);
            let h2 = hessian_scalar(&a, &b);
            assert_close("hessian", &h1, &h2, 1e-5);
            let r1 = residual(&a, &b, &c, &d);
            let r2 = residual_scalar(&a, &b, &c, &d);
            assert_close("residual", &r1, &r2, 1e-5);
            for (centre, scale) in [(0.0, 0.5), (0.3, 0.05), (-1.0, 2.0)] {
                let t1 = tukey_normal_equations(&a, &b, &c, centre, scale);
                let t2 = tukey_normal_equations_scalar(&a, &b, &c, centre, scale);
                assert_close("tukey", &t1, &t2, 1e-5);
            }
            let n1 = ncc(&a, &c);
            let n2 = ncc_scalar(&a, &c);
            assert!((n1 - n2).abs() < 1e-4, "ncc n={n}: {n1} vs {n2}");
        }
        let a = values(50, 31);
        let b: Vec<f32> = a.iter().map(|v| 3.0 * v + 7.0).collect();
        assert!(
            (ncc(&a, &b) - 1.0).abs() < 1e-5,
            "affine copies correlate fully"
        );
        let neg: Vec<f32> = a.iter().map(|v| -v).collect();
        assert!((ncc(&a, &neg) + 1.0).abs() < 1e-5);
        assert_eq!(ncc(&a, &[4.0; 50]), 0.0, "a flat patch has no correlation");
        assert_eq!(ncc(&[], &[]), 0.0);
        // Tukey weights: 1 at the centre, (1 - 0.25)^2 at half the scale,
        // nothing at or beyond the scale.
        let (gx, gy) = ([1.0, 1.0, 1.0, 1.0], [0.0, 2.0, 0.0, 0.0]);
        let t = tukey_normal_equations_scalar(&gx, &gy, &[0.1, 0.6, 1.1, 5.0], 0.1, 1.0);
        assert_close("tukey weights", &t[..3], &[1.5625, 1.5625, 1.125], 1e-6);
    }
}

/// Bits of a sample, so that NaN equals NaN and -0 differs from +0.
fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn pooled_sampling_is_pooling_then_sampling_bit_for_bit() {
    use mvtap_kernels::pool::avg_pool2x2_hwc;
    use mvtap_kernels::sample::bilinear_hwc_pooled;
    let mut patch = Vec::new();
    for &(h, w) in &[(2, 2), (3, 2), (2, 5), (7, 9), (16, 13), (24, 32)] {
        for &c in &[1, 7, 8, 9, 33] {
            let mut map = values(h * w * c, (h * 31 + w * 7 + c) as u64);
            // Signed zeros and a large value: their sums must round alike.
            map[0] = -0.0;
            let big = c.min(map.len() - 1);
            map[big] = 3.0e38;
            let mut pooled = Vec::new();
            let (ph, pw) = avg_pool2x2_hwc(&map, h, w, c, &mut pooled);
            // Support grids (7x7, unit spacing) around centres inside, on
            // the edges, far outside, and at non-finite coordinates.
            let centres = [
                (0.0, 0.0),
                (1.3, 0.6),
                (pw as f32 - 1.0, ph as f32 - 1.0),
                (pw as f32 * 0.5 + 0.25, -2.75),
                (-40.0, 3.5),
                (1e9, 1e9),
                (f32::NAN, 1.0),
                (2.0, f32::INFINITY),
                (f32::NEG_INFINITY, f32::NEG_INFINITY),
            ];
            for &(cx, cy) in &centres {
                let points: Vec<[f32; 2]> = (0..49)
                    .map(|i| [cx + (i / 7) as f32 - 3.0, cy + (i % 7) as f32 - 3.0])
                    .collect();
                for pad in [Padding::Border, Padding::Zeros] {
                    let mut got = vec![0.0; points.len() * c];
                    bilinear_hwc_pooled(&map, h, w, c, &points, pad, &mut patch, &mut got);
                    for (p, g) in points.iter().zip(got.chunks_exact(c)) {
                        let mut want = vec![0.0; c];
                        bilinear_hwc(&pooled, ph, pw, c, p[0], p[1], pad, &mut want);
                        assert_eq!(bits(g), bits(&want), "{h}x{w}x{c} at {p:?} ({pad:?})");
                    }
                }
            }
        }
    }
    // No points: nothing written, nothing read.
    let mut none: [f32; 0] = [];
    bilinear_hwc_pooled(
        &[0.0; 8],
        2,
        2,
        2,
        &[],
        Padding::Border,
        &mut patch,
        &mut none,
    );
}
