//! The tiled kernels at the edges of their own tile and block sizes
//! (`mvtap_kernels::consts`): for each size X, shapes of 0, 1, X - 1, X,
//! X + 1 and 2X + 1 along the dimension it tiles, at every SIMD level this
//! CPU has, against the scalar references. Zero-sized products included:
//! they are special-cased in the GEMM and must leave the output alone (or,
//! with an empty depth, write the bias).

mod common;

use common::{assert_close, values};

use mvtap_kernels::activation::{activate_scalar, Activation};
use mvtap_kernels::consts::{edges, KC, MAX_LANES, MC, MR, NC, PANEL, WINOGRAD_GROUP};
use mvtap_kernels::conv::{conv2d_hwc_scalar, Conv2d};
use mvtap_kernels::gemm::{gemm, gemm_seq, linear_scalar, Epilogue, PackedB, Precision, RowMajor};
use mvtap_kernels::simd::{available, with_level, Level};
use mvtap_kernels::winograd::Winograd3x3;

/// What unwritten output holds.
const FILL: f32 = 7.0;

/// Values in an output of `m` rows of stride `ldc` holding `n` columns.
fn out_len(m: usize, n: usize, ldc: usize) -> usize {
    if m == 0 {
        0
    } else {
        (m - 1) * ldc + n
    }
}

fn union(sets: &[Vec<usize>]) -> Vec<usize> {
    let mut v: Vec<usize> = sets.concat();
    v.sort_unstable();
    v.dedup();
    v
}

/// One product `m x k x n` at `level`, every epilogue, against
/// [`linear_scalar`]; `gemm_seq` must give the same bits as `gemm`.
fn check_gemm(level: Level, m: usize, k: usize, n: usize) {
    check_gemm_strided(level, m, k, n, k);
}

/// [`check_gemm`] with A's rows `lda` apart (NaN between them, which no
/// output may see).
fn check_gemm_strided(level: Level, m: usize, k: usize, n: usize, lda: usize) {
    let x = values(m * k, 1 + (m * 31 + k) as u64);
    let w = values(n * k, 2 + (n * 17 + k) as u64);
    let bias = values(n, 3 + n as u64);
    let packed = PackedB::from_weight(&w, n, k);
    let mut strided = vec![f32::NAN; out_len(m, k, lda)];
    for (i, row) in x.chunks_exact(k.max(1)).take(m).enumerate() {
        strided[i * lda..i * lda + k].copy_from_slice(row);
    }
    let a = RowMajor::new(&strided, m, k, lda);
    // Output rows wider than n: the padding columns must stay untouched.
    let ldc = n + 3;
    for b in [None, Some(&bias[..])] {
        let mut want = vec![0.0; m * n];
        linear_scalar(&x, &w, b, &mut want, m, k, n);
        for act in [Activation::None, Activation::Relu, Activation::GeluTanh] {
            let name = format!(
                "{} gemm {m}x{k}x{n} bias={} {act:?}",
                level.name(),
                b.is_some()
            );
            let epi = Epilogue {
                bias: b,
                act,
                accumulate: false,
            };
            let mut out = vec![FILL; out_len(m, n, ldc)];
            gemm(&a, &packed, &mut out, ldc, epi, Precision::Exact);
            let mut seq = vec![FILL; out.len()];
            gemm_seq(&a, &packed, &mut seq, ldc, epi, Precision::Exact);
            assert!(
                out.iter()
                    .zip(&seq)
                    .all(|(p, q)| p.to_bits() == q.to_bits()),
                "{name}: gemm_seq differs from gemm"
            );
            let mut expect = want.clone();
            activate_scalar(&mut expect, act);
            let got: Vec<f32> = (0..m * n).map(|i| out[i / n * ldc + i % n]).collect();
            assert_close(&name, &got, &expect, 1e-4);
            for i in 0..m.saturating_sub(1) {
                assert!(
                    out[i * ldc + n..(i + 1) * ldc].iter().all(|&v| v == FILL),
                    "{name}: wrote past column {n} of row {i}"
                );
            }
        }
        // Accumulating: out = old + A B + bias.
        let old = values(out_len(m, n, n), 4 + m as u64);
        let mut out = old.clone();
        let epi = Epilogue {
            bias: b,
            act: Activation::None,
            accumulate: true,
        };
        gemm(&a, &packed, &mut out, n, epi, Precision::Exact);
        let expect: Vec<f32> = want.iter().zip(&old).map(|(p, q)| p + q).collect();
        assert_close(
            &format!("{} gemm acc {m}x{k}x{n} bias={}", level.name(), b.is_some()),
            &out,
            &expect,
            1e-4,
        );
    }
}

#[test]
fn gemm_at_its_tile_edges() {
    // Columns: the panel and the vector widths (a strip of NV vectors, a
    // partial vector); rows: the register tile; depth: the K block.
    let lanes = [8, MAX_LANES];
    let ns = union(&[edges(PANEL), edges(lanes[0]), edges(lanes[1])]);
    for level in available() {
        with_level(level, || {
            for m in edges(MR) {
                for k in edges(KC) {
                    for &n in &ns {
                        check_gemm(level, m, k, n);
                    }
                }
            }
        });
    }
}

#[test]
fn gemm_at_its_task_edges() {
    // Rows around the task size (the unit of threading), with the depth
    // and the columns at a few of their own edges.
    for level in available() {
        with_level(level, || {
            for m in edges(MC) {
                for k in [0, 1, KC + 1] {
                    for n in [0, 1, PANEL + 1] {
                        check_gemm(level, m, k, n);
                    }
                }
            }
        });
    }
}

#[test]
fn gemm_at_its_column_group_edges() {
    // Columns around a column group (a group's panels run through every K
    // block before the next group's), over one and several K blocks; and
    // A's rows apart from each other, which packing must not read between.
    for level in available() {
        with_level(level, || {
            for m in [MR + 1, MC + MR + 1] {
                for k in [1, KC + 1, 3 * KC + 1] {
                    for n in [NC - 1, NC + 1, 2 * NC + 1] {
                        check_gemm(level, m, k, n);
                    }
                }
                for k in [1, KC - 1, KC, KC + 1] {
                    check_gemm_strided(level, m, k, PANEL + 1, k + 3);
                }
            }
        });
    }
}

#[test]
fn zero_sized_products_leave_the_output_alone() {
    // No rows or no columns: nothing is written, not even the bias.
    for level in available() {
        with_level(level, || {
            for (m, k, n) in [(0, 5, 3), (4, 5, 0), (0, 0, 0), (0, 3, 0)] {
                let packed = PackedB::from_weight(&values(n * k, 5), n, k);
                let x = values(m * k, 6);
                let bias = vec![1.0; n];
                let ldc = n + 2;
                let mut out = vec![FILL; m * ldc];
                let epi = Epilogue {
                    bias: Some(&bias),
                    act: Activation::Relu,
                    accumulate: false,
                };
                gemm(
                    &RowMajor::new(&x, m, k, k),
                    &packed,
                    &mut out,
                    ldc,
                    epi,
                    Precision::Fast,
                );
                assert!(out.iter().all(|&v| v == FILL), "{m}x{k}x{n} wrote");
            }
            // An empty depth: the output is the bias (plus the old value
            // when accumulating), through the activation.
            let (m, n) = (MR + 1, PANEL + 1);
            let packed = PackedB::from_weight(&[], n, 0);
            let bias: Vec<f32> = values(n, 7).iter().map(|v| v - 0.5).collect();
            for accumulate in [false, true] {
                let act = if accumulate {
                    Activation::None
                } else {
                    Activation::Relu
                };
                let mut out = vec![FILL; m * n];
                let epi = Epilogue {
                    bias: Some(&bias),
                    act,
                    accumulate,
                };
                gemm(
                    &RowMajor::new(&[], m, 0, 0),
                    &packed,
                    &mut out,
                    n,
                    epi,
                    Precision::Fast,
                );
                for (i, &o) in out.iter().enumerate() {
                    let b = bias[i % n];
                    let want = if accumulate { FILL + b } else { b.max(0.0) };
                    assert_eq!(o, want, "k = 0, accumulate={accumulate}, [{i}]");
                }
            }
        });
    }
}

#[test]
fn winograd_at_its_group_edges() {
    // Tiles (2x2 output pixels) are transformed and multiplied in groups
    // of WINOGRAD_GROUP: rows of X - 1 .. 2X + 1 tiles (an odd width ends
    // in a half tile), columns of as many tiles, and empty images.
    let mut shapes = vec![(0usize, 5usize), (5, 0), (0, 0)];
    for t in edges(WINOGRAD_GROUP).into_iter().filter(|&t| t > 0) {
        shapes.extend([(1, 2 * t), (2, 2 * t - 1), (2 * t, 2), (2 * t - 1, 3)]);
    }
    for level in available() {
        with_level(level, || {
            for &(ci, co) in &[(1usize, 1usize), (3, 17)] {
                let wt = values(co * ci * 9, 8);
                let b = values(co, 9);
                let conv = Winograd3x3::new(ci, co, &wt);
                let cfg = Conv2d {
                    in_channels: ci,
                    out_channels: co,
                    kernel: 3,
                    stride: 1,
                    padding: 1,
                };
                for &(h, w) in &shapes {
                    let x = values(h * w * ci, 10 + (h * w) as u64);
                    let mut got = vec![f32::NAN; h * w * co];
                    conv.forward(&x, h, w, Some(&b), &mut got, Precision::Exact);
                    if h * w == 0 {
                        // Nothing to convolve (the direct reference needs
                        // at least one pixel: `Conv2d::output_size`).
                        assert!(got.is_empty());
                        continue;
                    }
                    let mut want = vec![0.0; h * w * co];
                    conv2d_hwc_scalar(&cfg, &x, h, w, &wt, Some(&b), &mut want);
                    let tol = 1e-6 * (9 * ci) as f32;
                    let name = format!("{} winograd {ci}->{co} {h}x{w}", level.name());
                    assert_close(&name, &got, &want, tol);
                }
            }
        });
    }
}

/// The bf16 GEMM (the fast mode) around its register block (rows), its
/// panel (columns), its depth step and the task size, on every bf16 unit
/// this CPU has, against the bf16 reference; on a CPU with none, the fast
/// mode must compute exactly.
#[cfg(target_arch = "x86_64")]
#[test]
fn bf16_gemm_at_its_block_edges() {
    use mvtap_kernels::consts::{BF16_BLOCK_ROWS, BF16_DEPTH, BF16_PANEL};
    use mvtap_kernels::gemm::bf16::gemm_bf16_scalar;
    use mvtap_kernels::gemm::{fast_unit, gemm_on, FastUnit};

    let units: Vec<FastUnit> = [FastUnit::Amx, FastUnit::Avx512Bf16]
        .into_iter()
        .filter(|u| u.available())
        .collect();
    if units.is_empty() {
        eprintln!("no bf16 unit on this CPU: checking that the fast mode is exact");
    }
    let mut shapes = Vec::new();
    for m in union(&[edges(BF16_BLOCK_ROWS), vec![MC - 1, MC, MC + 1]]) {
        for k in edges(BF16_DEPTH) {
            for n in edges(BF16_PANEL) {
                shapes.push((m, k, n));
            }
        }
    }
    for (m, k, n) in shapes {
        let x = values(m * k, 11 + m as u64);
        let w = values(n * k, 12 + k as u64);
        let bias = values(n, 13);
        let packed = PackedB::from_weight(&w, n, k);
        let a = RowMajor::new(&x, m, k, k);
        let start = values(m * n, 14);
        for (act, accumulate) in [
            (Activation::None, false),
            (Activation::GeluTanh, false),
            (Activation::None, true),
        ] {
            let name = format!("bf16 {m}x{k}x{n} {act:?} acc={accumulate}");
            let epi = Epilogue {
                bias: Some(&bias),
                act,
                accumulate,
            };
            let mut fast = start.clone();
            gemm(&a, &packed, &mut fast, n, epi, Precision::Fast);
            if fast_unit().is_none() {
                let mut exact = start.clone();
                gemm(&a, &packed, &mut exact, n, epi, Precision::Exact);
                assert_eq!(fast, exact, "{name}: fast without a unit");
                continue;
            }
            let mut want = start.clone();
            let at = |p: usize, j: usize| w[j * k + p];
            gemm_bf16_scalar(&x, at, m, k, n, Some(&bias), act, accumulate, &mut want);
            // f32 sums of exact bf16 products: a few ulps of the magnitude
            // summed, growing with the depth.
            let scale = |i: usize| {
                let (r, j) = (i / n.max(1), i % n.max(1));
                (0..k)
                    .map(|p| (x[r * k + p] * w[j * k + p]).abs())
                    .sum::<f32>()
                    + bias[j].abs()
                    + start[i].abs()
                    + 1e-3
            };
            let bound = 4.0 * (k as f32).sqrt().max(1.0) * f32::EPSILON;
            let mut outs = vec![("Precision::Fast".to_string(), fast)];
            for &u in &units {
                let mut o = start.clone();
                gemm_on(u, &a, &packed, &mut o, n, epi);
                outs.push((u.name().to_string(), o));
            }
            for (unit, out) in &outs {
                for (i, (g, e)) in out.iter().zip(&want).enumerate() {
                    let d = (g - e).abs() / scale(i);
                    assert!(d <= bound, "{name} on {unit} [{i}]: {g} vs {e}");
                }
            }
        }
    }
}

/// Attention around its query block (queries) and its strips (keys, and
/// channels per head), at every level, against the f64 reference: 0, 1,
/// X - 1, X, X + 1 and 2X + 1 queries for X = the query block, keys for X
/// = one strip of the widest level (and one vector), head widths with and
/// without a channel tail.
#[test]
fn attention_at_its_block_edges() {
    use mvtap_kernels::attention::{attention, attention_scalar, AttnArgs, Seqs};
    use mvtap_kernels::consts::{ATTENTION_FEW_KEYS, ATTENTION_QUERY_BLOCK, ATTENTION_STRIP};
    let keys = union(&[
        edges(ATTENTION_FEW_KEYS),
        edges(MAX_LANES),
        edges(ATTENTION_STRIP * MAX_LANES),
    ]);
    for level in available() {
        with_level(level, || {
            for lq in edges(ATTENTION_QUERY_BLOCK) {
                for &lk in keys.iter().filter(|&&k| k > 0) {
                    for (heads, dh) in [(2usize, 48usize), (1, MAX_LANES + 3)] {
                        let hd = heads * dh;
                        let count = 3;
                        let q = values(count * lq * hd, (lq * 7 + lk) as u64);
                        let kv = values(count * lk * 2 * hd, (lk * 5 + dh) as u64);
                        let args = AttnArgs::fused_kv(
                            &q,
                            &kv,
                            heads,
                            dh,
                            Seqs::contiguous(count, lq),
                            Seqs::contiguous(count, lk),
                        );
                        let mut got = vec![FILL; count * lq * hd];
                        let mut want = vec![FILL; count * lq * hd];
                        attention(&args, &mut got, hd);
                        attention_scalar(&args, &mut want, hd);
                        let name = format!("{} attention {lq}x{lk} h{heads}x{dh}", level.name());
                        assert_close(&name, &got, &want, 1e-5);
                    }
                }
            }
        });
    }
}
