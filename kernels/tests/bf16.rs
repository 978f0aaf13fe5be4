//! The fast mode's bf16 GEMM against its scalar reference (bf16-rounded
//! operands, f64 sums), on shapes that straddle the 32x32 register blocks,
//! the 32-deep steps and the 96-row tasks. On a CPU without a bf16 unit the
//! tests say so and check that the fast mode computes exactly.

mod common;

use common::values;
use mvtap_kernels::activation::Activation;
use mvtap_kernels::conv::{conv2d_hwc_scalar, Conv2d, PackedConv};
use mvtap_kernels::gemm::bf16::{bf16_to_f32, gemm_bf16_scalar, round_bf16, to_bf16};
use mvtap_kernels::gemm::{
    fast_unit, gemm, gemm_on, Epilogue, FastUnit, PackedB, Precision, RowMajor,
};

#[test]
fn rounding_is_nearest_even() {
    // 1 + 2^-8 is halfway between 1 and 1 + 2^-7: ties go to the even one (1).
    assert_eq!(to_bf16(1.0 + 1.0 / 256.0), 0x3f80);
    // 1 + 3 * 2^-8 is halfway between 1 + 2^-7 and 1 + 2^-6: even is 1 + 2^-6.
    assert_eq!(to_bf16(1.0 + 3.0 / 256.0), 0x3f82);
    // Just above the tie rounds up.
    assert_eq!(to_bf16(f32::from_bits(0x3f80_8001)), 0x3f81);
    assert_eq!(to_bf16(-2.0), 0xc000);
    assert_eq!(to_bf16(f32::INFINITY), 0x7f80);
    assert_eq!(to_bf16(f32::NEG_INFINITY), 0xff80);
    assert_eq!(to_bf16(-0.0), 0x8000);
    // The largest finite f32 rounds to infinity, as IEEE rounding does.
    assert_eq!(to_bf16(f32::MAX), 0x7f80);
    assert!(bf16_to_f32(to_bf16(f32::NAN)).is_nan());
    for &x in &[0.1f32, -3.7, 1e-3, 12345.678] {
        let r = round_bf16(x);
        assert!((r - x).abs() <= x.abs() / 256.0, "{x} -> {r}");
    }
}

/// The units this CPU has, each announced.
fn units() -> Vec<FastUnit> {
    let all = [FastUnit::Amx, FastUnit::Avx512Bf16];
    let have: Vec<FastUnit> = all.into_iter().filter(|u| u.available()).collect();
    for u in all {
        if !have.contains(&u) {
            eprintln!("no {} on this CPU: its kernel was not run", u.name());
        }
    }
    have
}

fn report_unit() {
    match fast_unit() {
        Some(unit) => eprintln!("fast mode runs on {unit}"),
        None => eprintln!("no bf16 unit on this CPU: the fast mode ran the f32 path"),
    }
}

/// Max |fast - reference| / (sum_k |a b| + |bias| + 1e-3) over the output.
fn worst_relative(
    fast: &[f32],
    reference: &[f32],
    x: &[f32],
    w: &[f32],
    m: usize,
    k: usize,
    n: usize,
) -> f64 {
    let mut worst = 0f64;
    for i in 0..m {
        for j in 0..n {
            let scale: f64 = (0..k)
                .map(|p| (x[i * k + p] as f64 * w[j * k + p] as f64).abs())
                .sum::<f64>()
                + 1e-3;
            let d = (fast[i * n + j] as f64 - reference[i * n + j] as f64).abs() / scale;
            worst = worst.max(d);
        }
    }
    worst
}

#[test]
fn fast_gemm_matches_the_bf16_reference() {
    report_unit();
    let shapes = [
        (1usize, 1usize, 1usize),
        (5, 31, 17),
        (31, 32, 32),
        (32, 33, 31),
        (33, 64, 64),
        (97, 147, 100),
        (200, 385, 70),
        (96, 1152, 33),
    ];
    let acts = [Activation::None, Activation::GeluTanh, Activation::GeluErf];
    for (si, &(m, k, n)) in shapes.iter().enumerate() {
        let x = values(m * k, 11 + si as u64);
        let w = values(n * k, 23 + si as u64);
        let bias = values(n, 37 + si as u64);
        let packed = PackedB::from_weight(&w, n, k);
        for (ai, &act) in acts.iter().enumerate() {
            for accumulate in [false, true] {
                if accumulate && act != Activation::None {
                    continue;
                }
                let with_bias = ai != 1;
                let b = with_bias.then_some(&bias[..]);
                let start = values(m * n, 53 + si as u64);
                let mut reference = start.clone();
                let epi = Epilogue {
                    bias: b,
                    act,
                    accumulate,
                };
                let mut fast = start.clone();
                gemm(
                    &RowMajor::new(&x, m, k, k),
                    &packed,
                    &mut fast,
                    n,
                    epi,
                    Precision::Fast,
                );
                let mut per_unit = Vec::new();
                for unit in units() {
                    let mut o = start.clone();
                    gemm_on(unit, &RowMajor::new(&x, m, k, k), &packed, &mut o, n, epi);
                    per_unit.push((unit.name(), o));
                }
                if fast_unit().is_some() {
                    gemm_bf16_scalar(
                        &x,
                        |p, j| w[j * k + p],
                        m,
                        k,
                        n,
                        b,
                        act,
                        accumulate,
                        &mut reference,
                    );
                    // f32 accumulation of exact bf16 products: a few ulps
                    // of the magnitude summed, growing with the depth.
                    let bound = 4.0 * (k as f64).sqrt().max(1.0) * f32::EPSILON as f64;
                    per_unit.push(("Precision::Fast", fast));
                    for (unit, out) in &per_unit {
                        let worst = worst_relative(out, &reference, &x, &w, m, k, n);
                        assert!(
                            worst <= bound,
                            "{unit} {m}x{k}x{n} {act:?} acc={accumulate}: {worst:e} > {bound:e}"
                        );
                    }
                } else {
                    gemm(
                        &RowMajor::new(&x, m, k, k),
                        &packed,
                        &mut reference,
                        n,
                        epi,
                        Precision::Exact,
                    );
                    assert_eq!(fast, reference, "{m}x{k}x{n}: fast without a unit");
                }
            }
        }
    }
}

#[test]
fn fast_gemm_differs_from_exact_by_bf16_rounding_only() {
    // A check that the fast path really rounds (and only by bf16's 2^-9):
    // against the f64 product of the unrounded operands.
    let (m, k, n) = (64, 256, 96);
    let x = values(m * k, 3);
    let w = values(n * k, 4);
    let packed = PackedB::from_weight(&w, n, k);
    let mut fast = vec![0f32; m * n];
    let epi = Epilogue {
        bias: None,
        act: Activation::None,
        accumulate: false,
    };
    gemm(
        &RowMajor::new(&x, m, k, k),
        &packed,
        &mut fast,
        n,
        epi,
        Precision::Fast,
    );
    let mut exact = vec![0f32; m * n];
    mvtap_kernels::gemm::linear_scalar(&x, &w, None, &mut exact, m, k, n);
    let worst = worst_relative(&fast, &exact, &x, &w, m, k, n);
    if fast_unit().is_some() {
        assert!(worst > 1e-6, "the fast path did not round ({worst:e})");
        assert!(worst < 2.0 / 256.0, "more than bf16 rounding ({worst:e})");
    } else {
        assert!(worst < 1e-5, "exact fallback ({worst:e})");
    }
}

#[test]
fn fast_gemm_is_the_same_for_any_thread_count() {
    let (m, k, n) = (500, 200, 130);
    let x = values(m * k, 5);
    let w = values(n * k, 6);
    let packed = PackedB::from_weight(&w, n, k);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut out = vec![0f32; m * n];
        let epi = Epilogue {
            bias: None,
            act: Activation::None,
            accumulate: false,
        };
        pool.install(|| {
            gemm(
                &RowMajor::new(&x, m, k, k),
                &packed,
                &mut out,
                n,
                epi,
                Precision::Fast,
            )
        });
        out
    };
    assert_eq!(run(1), run(2));
    assert_eq!(run(1), run(3));
}

#[test]
fn fast_conv_matches_a_bf16_rounded_reference() {
    report_unit();
    for &(ci, co, k, stride, h, w) in &[
        (3usize, 64usize, 7usize, 2usize, 19usize, 23usize),
        (20, 33, 3, 1, 9, 14),
        (64, 32, 1, 1, 5, 7),
    ] {
        let cfg = Conv2d {
            in_channels: ci,
            out_channels: co,
            kernel: k,
            stride,
            padding: k / 2,
        };
        let (ho, wo) = cfg.output_size(h, w);
        let x = values(h * w * ci, 7);
        let wt = values(co * ci * k * k, 8);
        let bias = values(co, 9);
        let mut fast = vec![0f32; ho * wo * co];
        PackedConv::new(cfg, &wt).forward(&x, h, w, Some(&bias), &mut fast, Precision::Fast);
        let (xr, wr): (Vec<f32>, Vec<f32>) = if fast_unit().is_some() {
            (
                x.iter().map(|&v| round_bf16(v)).collect(),
                wt.iter().map(|&v| round_bf16(v)).collect(),
            )
        } else {
            (x.clone(), wt.clone())
        };
        let mut reference = vec![0f32; ho * wo * co];
        conv2d_hwc_scalar(&cfg, &xr, h, w, &wr, Some(&bias), &mut reference);
        let depth = (ci * k * k) as f32;
        for (i, (a, b)) in fast.iter().zip(&reference).enumerate() {
            // |x|, |w| < 1: the summed magnitude is at most the depth.
            let tol = 4.0 * depth.sqrt() * f32::EPSILON * depth;
            assert!(
                (a - b).abs() <= tol,
                "conv {ci}->{co} k{k}: [{i}] {a} vs {b}"
            );
        }
    }
}

#[test]
fn slice_rounding_matches_the_scalar_rounding() {
    use mvtap_kernels::gemm::bf16::to_bf16_slice;
    for len in [0usize, 1, 15, 16, 17, 31, 32, 33, 100] {
        let src: Vec<f32> = values(len, len as u64 + 1)
            .iter()
            .map(|v| v * 1000.0)
            .collect();
        let mut got = vec![0xffffu16; len];
        to_bf16_slice(&src, &mut got);
        let want: Vec<u16> = src.iter().map(|&v| to_bf16(v)).collect();
        assert_eq!(got, want, "length {len}");
    }
}

#[test]
fn fast_gemm_reads_strided_rows() {
    // Rows of A with a stride longer than the depth (the model's views of
    // wider tensors): the same product as the packed contiguous copy.
    let (m, k, n, ld) = (45, 70, 40, 77);
    let wide = values(m * ld, 21);
    let tight: Vec<f32> = (0..m)
        .flat_map(|r| wide[r * ld..r * ld + k].to_vec())
        .collect();
    let w = values(n * k, 22);
    let packed = PackedB::from_weight(&w, n, k);
    let epi = Epilogue {
        bias: None,
        act: Activation::None,
        accumulate: false,
    };
    let mut a = vec![0f32; m * n];
    let mut b = vec![0f32; m * n];
    gemm(
        &RowMajor::new(&wide, m, k, ld),
        &packed,
        &mut a,
        n,
        epi,
        Precision::Fast,
    );
    gemm(
        &RowMajor::new(&tight, m, k, k),
        &packed,
        &mut b,
        n,
        epi,
        Precision::Fast,
    );
    assert_eq!(a, b);
}
