//! Every `unsafe` path of the kernels on shapes small enough for Miri
//! (`.ci/run` runs this file under `cargo +nightly miri test` with
//! `MVTAP_SIMD=portable`): the GEMM's whole tiles, edge strips and
//! partial row tiles, two K blocks, an empty depth; attention's shared
//! output pointer; the Winograd and implicit-GEMM convolutions; the
//! partial vector loads and stores of the norms, activations and sampling.
//! Each against its scalar reference (at every level the CPU has, which
//! under Miri is the portable one).

mod common;

use common::{assert_close, values};

use mvtap_kernels::activation::{activate, activate_scalar, Activation};
use mvtap_kernels::attention::{attention, attention_scalar, AttnArgs, Seqs};
use mvtap_kernels::consts::{KC, MR, PANEL};
use mvtap_kernels::conv::{conv2d_hwc_scalar, Conv2d, PackedConv};
use mvtap_kernels::gemm::{gemm, gemm_seq, linear_scalar, Epilogue, PackedB, Precision, RowMajor};
use mvtap_kernels::norm::{layer_norm, layer_norm_scalar};
use mvtap_kernels::sample::{bilinear_hwc, bilinear_hwc_scalar, Padding};
use mvtap_kernels::simd::{available, with_level};

#[test]
fn gemm_small() {
    // Whole tile in place; a partial row tile with edge strips of 1, 2 and
    // 3 vectors and a partial vector; two K blocks; an empty depth.
    let shapes = [
        (MR, 2, PANEL),
        (MR + 1, 3, PANEL + 25),
        (2, KC + 1, 3),
        (MR, 0, 9),
    ];
    for level in available() {
        with_level(level, || {
            for &(m, k, n) in &shapes {
                let x = values(m * k, 1);
                let w = values(n * k, 2);
                let bias = values(n, 3);
                let packed = PackedB::from_weight(&w, n, k);
                let mut want = vec![0.0; m * n];
                linear_scalar(&x, &w, Some(&bias), &mut want, m, k, n);
                activate_scalar(&mut want, Activation::Relu);
                let epi = Epilogue {
                    bias: Some(&bias),
                    act: Activation::Relu,
                    accumulate: false,
                };
                let a = RowMajor::new(&x, m, k, k);
                let ldc = n + 1;
                let mut out = vec![0.0; (m - 1) * ldc + n];
                gemm(&a, &packed, &mut out, ldc, epi, Precision::Exact);
                let got: Vec<f32> = (0..m * n).map(|i| out[i / n * ldc + i % n]).collect();
                assert_close(&format!("gemm {m}x{k}x{n}"), &got, &want, 1e-4);
                let mut seq = vec![0.0; out.len()];
                gemm_seq(&a, &packed, &mut seq, ldc, epi, Precision::Exact);
                assert_eq!(seq, out, "gemm_seq {m}x{k}x{n}");
            }
        });
    }
}

#[test]
fn attention_small() {
    for level in available() {
        with_level(level, || {
            let (heads, dh, count, len) = (2, 9, 3, 4);
            let hd = heads * dh;
            let rows = count * len;
            let q = values(rows * hd, 4);
            let kv = values(rows * 2 * hd, 5);
            let seqs = Seqs::contiguous(count, len);
            let args = AttnArgs::fused_kv(&q, &kv, heads, dh, seqs, seqs);
            let mut got = vec![0.0; rows * hd];
            let mut want = vec![0.0; rows * hd];
            attention(&args, &mut got, hd);
            attention_scalar(&args, &mut want, hd);
            assert_close("attention", &got, &want, 1e-5);
        });
    }
}

#[test]
fn convolutions_small() {
    for level in available() {
        with_level(level, || {
            // 3x3 stride 1 (Winograd) and 3x3 stride 2 (implicit GEMM).
            for (stride, ci, co, h, w) in [(1, 3, 9, 3, 5), (2, 2, 5, 5, 4)] {
                let cfg = Conv2d {
                    in_channels: ci,
                    out_channels: co,
                    kernel: 3,
                    stride,
                    padding: 1,
                };
                let x = values(h * w * ci, 6);
                let wt = values(co * ci * 9, 7);
                let b = values(co, 8);
                let (ho, wo) = cfg.output_size(h, w);
                let mut want = vec![0.0; ho * wo * co];
                conv2d_hwc_scalar(&cfg, &x, h, w, &wt, Some(&b), &mut want);
                let mut got = vec![0.0; ho * wo * co];
                PackedConv::new(cfg, &wt).forward(&x, h, w, Some(&b), &mut got, Precision::Exact);
                assert_close(&format!("conv stride {stride}"), &got, &want, 1e-5);
            }
        });
    }
}

#[test]
fn vector_tails_small() {
    for level in available() {
        with_level(level, || {
            let x = values(13, 9);
            let (mut a, mut b) = (x.clone(), x.clone());
            activate(&mut a, Activation::GeluTanh);
            activate_scalar(&mut b, Activation::GeluTanh);
            assert_close("gelu", &a, &b, 1e-5);
            let (mut o1, mut o2) = (vec![0.0; 18], vec![0.0; 18]);
            layer_norm(&values(18, 10), &mut o1, 9, 1e-6, None);
            layer_norm_scalar(&values(18, 10), &mut o2, 9, 1e-6, None);
            assert_close("layer_norm", &o1, &o2, 2e-6);
            let map = values(2 * 3 * 11, 11);
            let (mut s1, mut s2) = (vec![0.0; 11], vec![0.0; 11]);
            bilinear_hwc(&map, 2, 3, 11, 1.3, 0.4, Padding::Zeros, &mut s1);
            bilinear_hwc_scalar(&map, 2, 3, 11, 1.3, 0.4, Padding::Zeros, &mut s2);
            assert_close("bilinear", &s1, &s2, 1e-6);
        });
    }
}
