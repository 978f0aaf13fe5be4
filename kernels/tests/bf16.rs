//! The fast mode's bf16 GEMM against its scalar reference (bf16-rounded
//! operands, f64 sums), on shapes that straddle the 32x32 register blocks,
//! the 32-deep steps and the 96-row tasks. On a CPU without a bf16 unit the
//! tests say so and check that the fast mode computes exactly.

mod common;

use common::values;
use mvtap_kernels::activation::Activation;
use mvtap_kernels::attention::{attention, attention_at, AttnArgs, Seqs};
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
    // (3x3 stride-1 shapes run as Winograd: the test below.)
    for &(ci, co, k, stride, h, w) in &[
        (3usize, 64usize, 7usize, 2usize, 19usize, 23usize),
        (20, 33, 3, 2, 9, 14),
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

/// The fast mode's Winograd F(2x2, 3x3) in f64 from bf16-rounded operands:
/// each tile's transformed input `V = B^T d B` and the transformed filters
/// `U = G g G^T` (f64, rounded to f32 as the kernel stores them) rounded to
/// bf16, their products summed over input channels and transformed back.
/// Returns the outputs and, per output, the same sums over |terms| (the
/// magnitude that bf16 rounding errors scale with).
// The transforms are written as the matrix products they are, by index.
#[allow(clippy::needless_range_loop)]
fn winograd_bf16_reference(
    x: &[f32],
    (h, w, ci, co): (usize, usize, usize, usize),
    wt: &[f32],
    bias: &[f32],
) -> (Vec<f64>, Vec<f64>) {
    const BT: [[f64; 4]; 4] = [
        [1.0, 0.0, -1.0, 0.0],
        [0.0, 1.0, 1.0, 0.0],
        [0.0, -1.0, 1.0, 0.0],
        [0.0, 1.0, 0.0, -1.0],
    ];
    const G: [[f64; 3]; 4] = [
        [1.0, 0.0, 0.0],
        [0.5, 0.5, 0.5],
        [0.5, -0.5, 0.5],
        [0.0, 0.0, 1.0],
    ];
    const AT: [[f64; 4]; 2] = [[1.0, 1.0, 1.0, 0.0], [0.0, 1.0, -1.0, -1.0]];
    let bf = |v: f64| round_bf16(v as f32) as f64;
    // u[o][c][i][j]
    let mut u = vec![[[0f64; 4]; 4]; co * ci];
    for (oc, uu) in u.iter_mut().enumerate() {
        let g = &wt[oc * 9..oc * 9 + 9];
        for (i, row) in uu.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                let mut s = 0.0;
                for ky in 0..3 {
                    for kx in 0..3 {
                        s += G[i][ky] * g[ky * 3 + kx] as f64 * G[j][kx];
                    }
                }
                *v = bf(s);
            }
        }
    }
    let (mut out, mut mag) = (vec![0f64; h * w * co], vec![0f64; h * w * co]);
    for ty in 0..h.div_ceil(2) {
        for tx in 0..w.div_ceil(2) {
            // v[c][i][j]
            let mut v = vec![[[0f64; 4]; 4]; ci];
            for (c, vc) in v.iter_mut().enumerate() {
                let d = |r: usize, q: usize| {
                    let (y, xx) = ((2 * ty + r) as isize - 1, (2 * tx + q) as isize - 1);
                    if y < 0 || xx < 0 || y as usize >= h || xx as usize >= w {
                        0.0
                    } else {
                        x[(y as usize * w + xx as usize) * ci + c] as f64
                    }
                };
                for (i, row) in vc.iter_mut().enumerate() {
                    for (j, val) in row.iter_mut().enumerate() {
                        let mut s = 0.0;
                        for r in 0..4 {
                            for q in 0..4 {
                                s += BT[i][r] * d(r, q) * BT[j][q];
                            }
                        }
                        *val = bf(s);
                    }
                }
            }
            for o in 0..co {
                let (mut m, mut ma) = ([[0f64; 4]; 4], [[0f64; 4]; 4]);
                for (c, vc) in v.iter().enumerate() {
                    let uu = &u[o * ci + c];
                    for i in 0..4 {
                        for j in 0..4 {
                            m[i][j] += uu[i][j] * vc[i][j];
                            ma[i][j] += (uu[i][j] * vc[i][j]).abs();
                        }
                    }
                }
                for a in 0..2 {
                    for b in 0..2 {
                        let (oy, ox) = (2 * ty + a, 2 * tx + b);
                        if oy >= h || ox >= w {
                            continue;
                        }
                        let (mut y, mut ya) = (bias[o] as f64, bias[o].abs() as f64);
                        for i in 0..4 {
                            for j in 0..4 {
                                y += AT[a][i] * m[i][j] * AT[b][j];
                                ya += (AT[a][i] * AT[b][j]).abs() * ma[i][j];
                            }
                        }
                        out[(oy * w + ox) * co + o] = y;
                        mag[(oy * w + ox) * co + o] = ya;
                    }
                }
            }
        }
    }
    (out, mag)
}

/// The fast mode's 3x3 stride-1 convolutions (Winograd with bf16 products)
/// against [`winograd_bf16_reference`], on images of 0, 1, X - 1, X, X + 1
/// and 2X + 1 tiles per row for X = the fast group, and channel counts
/// around the bf16 block depth; on a CPU without a bf16 unit, against the
/// exact mode.
#[test]
fn fast_winograd_matches_a_bf16_rounded_reference() {
    use mvtap_kernels::consts::{edges, BF16_DEPTH, WINOGRAD_FAST_GROUP};
    report_unit();
    let mut shapes = vec![(0usize, 4usize), (3, 0)];
    for t in edges(WINOGRAD_FAST_GROUP).into_iter().filter(|&t| t > 0) {
        shapes.extend([(2, 2 * t), (3, 2 * t - 1), (2 * t + 1, 2)]);
    }
    for &(ci, co) in &[(1usize, 1usize), (BF16_DEPTH + 1, 33), (2 * BF16_DEPTH, 16)] {
        let cfg = Conv2d {
            in_channels: ci,
            out_channels: co,
            kernel: 3,
            stride: 1,
            padding: 1,
        };
        let wt = values(co * ci * 9, 21 + ci as u64);
        let bias = values(co, 22);
        let conv = PackedConv::new(cfg, &wt);
        for &(h, w) in &shapes {
            let x = values(h * w * ci, 23 + (h * w) as u64);
            let mut fast = vec![f32::NAN; h * w * co];
            conv.forward(&x, h, w, Some(&bias), &mut fast, Precision::Fast);
            if fast_unit().is_none() {
                let mut exact = vec![f32::NAN; h * w * co];
                conv.forward(&x, h, w, Some(&bias), &mut exact, Precision::Exact);
                assert!(fast
                    .iter()
                    .zip(&exact)
                    .all(|(a, b)| a.to_bits() == b.to_bits()));
                continue;
            }
            let (want, mag) = winograd_bf16_reference(&x, (h, w, ci, co), &wt, &bias);
            for (i, ((&got, &want), &mag)) in fast.iter().zip(&want).zip(&mag).enumerate() {
                // The kernel's f32 transforms may round a value to the
                // other side of a bf16 rounding boundary than f64 does (one
                // bf16 ulp, 2^-8 relative, on that term), plus f32 sums.
                let tol = mag / 128.0 + 1e-6;
                assert!(
                    (got as f64 - want).abs() <= tol,
                    "fast winograd {ci}->{co} {h}x{w}: [{i}] {got} vs {want} (tolerance {tol:e})"
                );
            }
        }
    }
}

/// [`attention_at`]'s fast mode from bf16-rounded queries, keys and values,
/// in f64, with each probability's numerator rounded to bf16 as the kernel
/// rounds it: (outputs, sum_j p_j |v_j| per output, the tolerance's scale).
fn attention_bf16_reference(
    args: &AttnArgs,
    out_len: usize,
    out_ld: usize,
) -> (Vec<f64>, Vec<f64>) {
    let (lq, lk, dh) = (args.q_seqs.len, args.kv_seqs.len, args.head_dim);
    let scale = 1.0 / (dh as f64).sqrt();
    let r = |x: f32| round_bf16(x) as f64;
    let mut want = vec![0f64; out_len];
    let mut mag = vec![0f64; out_len];
    for b in 0..args.q_seqs.count {
        for h in 0..args.heads {
            let col = h * dh;
            let kv = |j: usize, c: usize, d: usize| {
                r(args.kv[args.kv_seqs.row(b, j) * args.kv_ld + c + col + d])
            };
            for i in 0..lq {
                let qr = args.q_seqs.row(b, i) * args.q_ld + col;
                let sc: Vec<f64> = (0..lk)
                    .map(|j| {
                        scale
                            * (0..dh)
                                .map(|d| r(args.q[qr + d]) * kv(j, args.k_col, d))
                                .sum::<f64>()
                    })
                    .collect();
                let max = sc.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = sc.iter().map(|s| (s - max).exp()).collect();
                let sum: f64 = e.iter().sum();
                let o = args.q_seqs.row(b, i) * out_ld + col;
                for d in 0..dh {
                    let v = |j: usize| kv(j, args.v_col, d);
                    want[o + d] = (0..lk)
                        .map(|j| round_bf16(e[j] as f32) as f64 * v(j))
                        .sum::<f64>()
                        / sum;
                    mag[o + d] = (0..lk).map(|j| e[j] * v(j).abs()).sum::<f64>() / sum;
                }
            }
        }
    }
    (want, mag)
}

/// The fast mode's attention (bf16 products, f32 softmax) against
/// [`attention_bf16_reference`]: query counts around the query block, key
/// counts past the few-keys path and around the 16-lane vector and the
/// 4-vector strip (odd ones leave half a value pair), head widths odd and
/// around a vector, contiguous and strided sequences. Where the exact mode
/// runs instead (no bf16 unit; at most `ATTENTION_FEW_KEYS` keys), against
/// it, bit for bit.
#[test]
fn fast_attention_matches_a_bf16_rounded_reference() {
    use mvtap_kernels::consts::{
        edges, ATTENTION_FEW_KEYS, ATTENTION_QUERY_BLOCK, ATTENTION_STRIP, MAX_LANES,
    };
    report_unit();
    // Key counts past the few-keys path (which stays f32), around a vector
    // and a strip.
    let mut keys = vec![ATTENTION_FEW_KEYS + 1];
    keys.extend(edges(MAX_LANES));
    keys.extend(edges(ATTENTION_STRIP * MAX_LANES));
    keys.retain(|&k| k > 0);
    keys.extend([ATTENTION_FEW_KEYS - 1, ATTENTION_FEW_KEYS]);
    for lq in edges(ATTENTION_QUERY_BLOCK) {
        for &lk in &keys {
            for &(heads, dh) in &[(1usize, 1usize), (2, 15), (1, 16), (2, 17), (1, 48)] {
                for strided in [false, true] {
                    let count = 3;
                    let hd = heads * dh;
                    // Strided: sequence b's rows interleave (row i * count + b),
                    // as attention over views reads the token tensor.
                    let seqs = |len: usize| match strided {
                        false => Seqs::contiguous(count, len),
                        true => Seqs {
                            count,
                            len,
                            inner: count,
                            outer_stride: 0,
                            inner_stride: 1,
                            offset: 0,
                            step: count,
                        },
                    };
                    let q = values(count * lq * hd, 31 + lq as u64);
                    let kv = values(count * lk * 2 * hd, 32 + lk as u64);
                    let args = AttnArgs::fused_kv(&q, &kv, heads, dh, seqs(lq), seqs(lk));
                    let mut fast = vec![f32::NAN; count * lq * hd];
                    attention_at(&args, &mut fast, hd, Precision::Fast);
                    let what = format!("{lq}x{lk} h{heads}x{dh} strided {strided}");
                    if fast_unit().is_none() || lk <= ATTENTION_FEW_KEYS {
                        let mut exact = vec![f32::NAN; fast.len()];
                        attention(&args, &mut exact, hd);
                        let same = fast
                            .iter()
                            .zip(&exact)
                            .all(|(a, b)| a.to_bits() == b.to_bits());
                        assert!(same, "fast attention {what} differs from exact");
                        continue;
                    }
                    let (want, mag) = attention_bf16_reference(&args, fast.len(), hd);
                    for (i, ((&got, &want), &mag)) in fast.iter().zip(&want).zip(&mag).enumerate() {
                        // A probability's f32 numerator may round to the other
                        // side of a bf16 boundary than the f64 one (2^-8 of
                        // that term), plus f32 sums and exp.
                        let tol = mag / 128.0 + 1e-6;
                        assert!(
                            (got as f64 - want).abs() <= tol,
                            "fast attention {what}: [{i}] {got} vs {want} (tolerance {tol:e})"
                        );
                    }
                }
            }
        }
    }
}
