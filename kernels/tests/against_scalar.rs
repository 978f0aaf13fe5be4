//! Every kernel against its scalar reference, on shapes that straddle the
//! vector width and the GEMM tiles (1, odd, non-multiples of 8).

use mvtap_kernels::attention::{attention, attention_scalar, AttnInputs, AttnShape};
use mvtap_kernels::conv::{conv2d_scalar, Conv2d};
use mvtap_kernels::gemm::{linear, linear_scalar, matmul_rm, matmul_scalar};
use mvtap_kernels::sample::{bilinear_hwc, bilinear_hwc_scalar, Padding};
use mvtap_kernels::vec::{axpy, axpy_scalar, blend4, blend4_scalar, dot, dot_scalar};

/// Deterministic values in [-1, 1).
fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E3779B97F4A7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 23) as f32) - 1.0
        })
        .collect()
}

fn assert_close(name: &str, a: &[f32], b: &[f32], tol: f32) {
    assert_eq!(a.len(), b.len(), "{name}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * (1.0 + y.abs()),
            "{name}[{i}]: {x} vs {y}"
        );
    }
}

const SIZES: [usize; 9] = [1, 2, 3, 7, 8, 9, 15, 17, 33];

#[test]
fn vector_ops() {
    for &n in &SIZES {
        let a = values(n, 1);
        let b = values(n, 2);
        assert!((dot(&a, &b) - dot_scalar(&a, &b)).abs() < 1e-5);
        let mut y1 = values(n, 3);
        let mut y2 = y1.clone();
        axpy(0.7, &a, &mut y1);
        axpy_scalar(0.7, &a, &mut y2);
        assert_close("axpy", &y1, &y2, 1e-6);
        let (c, d) = (values(n, 4), values(n, 5));
        let mut o1 = vec![0.0; n];
        let mut o2 = vec![0.0; n];
        blend4(&mut o1, &a, 0.1, &b, 0.2, &c, 0.3, &d, 0.4);
        blend4_scalar(&mut o2, &a, 0.1, &b, 0.2, &c, 0.3, &d, 0.4);
        assert_eq!(o1, o2);
    }
}

#[test]
fn linear_and_matmul() {
    for &m in &[1usize, 3, 17, 64, 130] {
        for &k in &[1usize, 5, 16, 33, 300] {
            for &n in &[1usize, 2, 9, 48, 97] {
                let x = values(m * k, 7);
                let w = values(n * k, 8);
                let b = values(n, 9);
                let mut o1 = vec![0.0; m * n];
                let mut o2 = vec![0.0; m * n];
                linear(&x, &w, Some(&b), &mut o1, m, k, n);
                linear_scalar(&x, &w, Some(&b), &mut o2, m, k, n);
                assert_close(&format!("linear {m}x{k}x{n}"), &o1, &o2, 1e-4);
                let bm = values(k * n, 10);
                matmul_rm(&x, &bm, &mut o1, m, k, n, true);
                matmul_scalar(&x, &bm, &mut o2, m, k, n, true);
                assert_close(&format!("matmul {m}x{k}x{n}"), &o1, &o2, 1e-4);
            }
        }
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
            cfg.forward(&x, h, w, &wt, Some(&b), &mut o1);
            conv2d_scalar(&cfg, &x, h, w, &wt, Some(&b), &mut o2);
            assert_close(
                &format!("conv {ci}->{co} k{k} s{s} {h}x{w}"),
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
}

#[test]
fn attention_heads() {
    for &(lq, lk, heads, dh) in &[(1, 1, 1, 8), (3, 5, 2, 7), (16, 9, 3, 48), (8, 33, 1, 17)] {
        let hd = heads * dh;
        let q = values(lq * hd, 15);
        let kv = values(lk * 2 * hd, 16);
        let inp = AttnInputs {
            q: &q,
            q_stride: hd,
            k: &kv,
            v: &kv[hd..],
            kv_stride: 2 * hd,
        };
        let s = AttnShape {
            lq,
            lk,
            heads,
            head_dim: dh,
        };
        let mut o1 = vec![0.0; lq * hd];
        let mut o2 = vec![0.0; lq * hd];
        let mut scratch = Vec::new();
        attention(&inp, s, &mut o1, hd, &mut scratch);
        attention_scalar(&inp, s, &mut o2, hd);
        assert_close("attention", &o1, &o2, 1e-5);
    }
}
