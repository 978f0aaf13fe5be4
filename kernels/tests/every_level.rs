//! The dispatched kernels at every SIMD level this CPU has, against their
//! scalar references, on shapes that straddle the vector width and the GEMM
//! tiles (sizes from `mvtap_kernels::consts`: MR-row register tiles,
//! PANEL-column panels, K blocks of KC; `tile_edges.rs` walks every edge).

mod common;

use common::{assert_close, values};

use mvtap_kernels::activation::{activate, activate_scalar, Activation};
use mvtap_kernels::attention::{attention, attention_scalar, AttnArgs, Seqs};
use mvtap_kernels::consts::{KC, MC, MR, PANEL, WINOGRAD_GROUP};
use mvtap_kernels::conv::{conv2d_hwc_scalar, Conv2d};
use mvtap_kernels::gemm::{gemm, linear_scalar, Epilogue, PackedB, Precision, RowMajor};
use mvtap_kernels::norm::{
    instance_norm_hwc, instance_norm_hwc_scalar, layer_norm, layer_norm_scalar,
};
use mvtap_kernels::simd::{active, available, with_level, Level};
use mvtap_kernels::winograd::Winograd3x3;

/// Runs `f` at every level, saying which ran.
fn each_level(what: &str, f: impl Fn(Level)) {
    let levels = available();
    println!(
        "{what}: levels {:?}",
        levels.iter().map(|l| l.name()).collect::<Vec<_>>()
    );
    for l in levels {
        with_level(l, || f(l));
    }
}

#[test]
fn gemm_matches_reference_with_every_epilogue() {
    each_level("gemm", |level| {
        for m in [1, MR - 1, MR, MR + 1, MC + 1, 2 * MC + 8] {
            for k in [1, 3, KC, KC + 1, 2 * KC + 44] {
                for n in [1, 2, 17, PANEL, PANEL + 1, 2 * PANEL + 2] {
                    let x = values(m * k, 7);
                    let w = values(n * k, 8);
                    let b = values(n, 9);
                    let packed = PackedB::from_weight(&w, n, k);
                    let mut want = vec![0.0; m * n];
                    linear_scalar(&x, &w, Some(&b), &mut want, m, k, n);
                    for act in [Activation::None, Activation::GeluTanh, Activation::Relu] {
                        // Output rows wider than n: only the first n change.
                        let ldc = n + 3;
                        let mut out = vec![7.0; (m - 1) * ldc + n];
                        let epi = Epilogue {
                            bias: Some(&b),
                            act,
                            accumulate: false,
                        };
                        gemm(
                            &RowMajor::new(&x, m, k, k),
                            &packed,
                            &mut out,
                            ldc,
                            epi,
                            Precision::Exact,
                        );
                        let mut w2 = want.clone();
                        activate_scalar(&mut w2, act);
                        let got: Vec<f32> = (0..m * n).map(|i| out[i / n * ldc + i % n]).collect();
                        assert_close(
                            &format!("{level:?} gemm {m}x{k}x{n} {act:?}"),
                            &got,
                            &w2,
                            1e-4,
                        );
                        for i in 0..m.saturating_sub(1) {
                            assert!(out[i * ldc + n..(i + 1) * ldc].iter().all(|&v| v == 7.0));
                        }
                    }
                    // Accumulate: out = old + x w^T + b.
                    let old = values(m * n, 10);
                    let mut out = old.clone();
                    let epi = Epilogue {
                        bias: Some(&b),
                        act: Activation::None,
                        accumulate: true,
                    };
                    gemm(
                        &RowMajor::new(&x, m, k, k),
                        &packed,
                        &mut out,
                        n,
                        epi,
                        Precision::Exact,
                    );
                    let w3: Vec<f32> = want.iter().zip(&old).map(|(a, b)| a + b).collect();
                    assert_close(&format!("{level:?} gemm acc {m}x{k}x{n}"), &out, &w3, 1e-4);
                }
            }
        }
    });
}

#[test]
fn winograd_matches_the_direct_reference() {
    // Channels straddling the vector width; images with odd sides (a half
    // tile at the border), a single pixel, a tile row longer than a tile
    // group (WINOGRAD_GROUP + 1 tiles) and several bands.
    each_level("winograd", |level| {
        for &(ci, co) in &[(1usize, 1usize), (3, 5), (17, 9), (70, 66)] {
            for &(h, w) in &[
                (1usize, 1usize),
                (2, 2),
                (3, 5),
                (7, 1),
                (1, 9),
                (13, 29),
                (50, 7),
                (21, 2 * WINOGRAD_GROUP + 2),
            ] {
                let cfg = Conv2d {
                    in_channels: ci,
                    out_channels: co,
                    kernel: 3,
                    stride: 1,
                    padding: 1,
                };
                let x = values(ci * h * w, 21);
                let wt = values(co * ci * 9, 22);
                let b = values(co, 23);
                let mut want = vec![0.0; co * h * w];
                conv2d_hwc_scalar(&cfg, &x, h, w, &wt, Some(&b), &mut want);
                let mut got = vec![f32::NAN; co * h * w];
                Winograd3x3::new(ci, co, &wt).forward(
                    &x,
                    h,
                    w,
                    Some(&b),
                    &mut got,
                    Precision::Exact,
                );
                // The sums have 9 ci terms of magnitude < 1.
                let tol = 1e-6 * (9 * ci) as f32;
                assert_close(
                    &format!("{} winograd {ci}->{co} {h}x{w}", level.name()),
                    &got,
                    &want,
                    tol,
                );
                let mut unbiased = vec![f32::NAN; co * h * w];
                Winograd3x3::new(ci, co, &wt).forward(
                    &x,
                    h,
                    w,
                    None,
                    &mut unbiased,
                    Precision::Exact,
                );
                for (i, (u, g)) in unbiased.iter().zip(&got).enumerate() {
                    let d = (g - u - b[i % co]).abs();
                    assert!(d <= 1e-5 * (1.0 + g.abs()), "bias {ci}->{co} {h}x{w}[{i}]");
                }
            }
        }
    });
}

#[test]
fn activations_match_reference() {
    let mut x: Vec<f32> = (0..4001).map(|i| (i as f32 - 2000.0) * 0.006).collect();
    x.extend([-30.0, -12.0, 0.0, -0.0, 1e-20, -1e-20, 15.0, 90.0]);
    each_level("activations", |level| {
        for act in [Activation::Relu, Activation::GeluErf, Activation::GeluTanh] {
            let mut a = x.clone();
            let mut b = x.clone();
            activate(&mut a, act);
            activate_scalar(&mut b, act);
            for (i, (p, q)) in a.iter().zip(&b).enumerate() {
                // Left tails are conditioned by e^(c x^2): see src/simd/math_tests.rs.
                let tol = if x[i] < -2.0 {
                    1e-5 * q.abs() + 1e-10
                } else {
                    8.0 * f32::EPSILON * q.abs()
                };
                assert!(
                    (p - q).abs() <= tol,
                    "{level:?} {act:?} at {}: {p} vs {q}",
                    x[i]
                );
            }
        }
    });
}

#[test]
fn norms_match_reference() {
    each_level("norms", |level| {
        for &cols in &[1usize, 7, 16, 33, 384] {
            let x: Vec<f32> = values(5 * cols, 3).iter().map(|v| v * 3.0 + 1.5).collect();
            let g = values(cols, 4);
            let b = values(cols, 5);
            for affine in [None, Some((&g[..], &b[..]))] {
                let mut o1 = vec![0.0; x.len()];
                let mut o2 = vec![0.0; x.len()];
                layer_norm(&x, &mut o1, cols, 1e-6, affine);
                layer_norm_scalar(&x, &mut o2, cols, 1e-6, affine);
                assert_close(&format!("{level:?} layer_norm {cols}"), &o1, &o2, 2e-6);
            }
        }
        for &hw in &[1usize, 9, 255, 257, 5000] {
            for &c in &[1usize, 3, 16, 67] {
                let x: Vec<f32> = values(c * hw, 6).iter().map(|v| v * 2.0 - 0.3).collect();
                for relu in [false, true] {
                    let mut a = x.clone();
                    let mut b = x.clone();
                    instance_norm_hwc(&mut a, hw, c, 1e-5, relu);
                    instance_norm_hwc_scalar(&mut b, hw, c, 1e-5, relu);
                    assert_close(&format!("{level:?} instance_norm {hw}x{c}"), &a, &b, 2e-6);
                }
            }
        }
    });
}

#[test]
fn attention_matches_reference_on_strided_sequences() {
    each_level("attention", |level| {
        for &(heads, dh) in &[(1usize, 8usize), (2, 7), (3, 48), (1, 17)] {
            let hd = heads * dh;
            // A [views=3][tokens=5][frames=4] token tensor; attend over time,
            // over views, and from one token subset to another.
            let (v_, t_, s_) = (3usize, 5usize, 4usize);
            let rows = v_ * t_ * s_;
            let q = values(rows * hd, 15);
            let kv = values(rows * 2 * hd, 16);
            let time = Seqs::contiguous(v_ * t_, s_);
            let view = Seqs {
                count: t_ * s_,
                len: v_,
                inner: t_ * s_,
                outer_stride: 0,
                inner_stride: 1,
                offset: 0,
                step: t_ * s_,
            };
            let space = |offset: usize, len: usize| Seqs {
                count: v_ * s_,
                len,
                inner: s_,
                outer_stride: t_ * s_,
                inner_stride: 1,
                offset,
                step: s_,
            };
            for (name, qs, ks) in [
                ("time", time, time),
                ("view", view, view),
                ("cross", space(3 * s_, 2), space(0, 3)),
            ] {
                let args = AttnArgs::fused_kv(&q, &kv, heads, dh, qs, ks);
                let mut o1 = vec![5.0; rows * hd];
                let mut o2 = vec![5.0; rows * hd];
                attention(&args, &mut o1, hd);
                attention_scalar(&args, &mut o2, hd);
                assert_close(
                    &format!("{level:?} attention {name} h{heads}x{dh}"),
                    &o1,
                    &o2,
                    1e-5,
                );
            }
        }
    });
}

#[test]
fn fast_mode_is_exact_below_avx512() {
    // The bf16 units need the AVX-512 level: lowered (MVTAP_SIMD=avx2), the
    // fast mode computes exactly.
    let (m, k, n) = (40, 70, 50);
    let x = values(m * k, 12);
    let w = values(n * k, 13);
    let packed = PackedB::from_weight(&w, n, k);
    let epi = Epilogue {
        bias: None,
        act: Activation::None,
        accumulate: false,
    };
    let run = |p| {
        let mut out = vec![0f32; m * n];
        gemm(&RowMajor::new(&x, m, k, k), &packed, &mut out, n, epi, p);
        out
    };
    // (The lowered level is this thread's: tests running beside this one
    // keep theirs.)
    with_level(Level::Avx2, || {
        assert_eq!(mvtap_kernels::gemm::fast_unit(), None);
        assert_eq!(run(Precision::Fast), run(Precision::Exact));
    });
}

#[test]
fn with_level_is_scoped_to_the_thread_and_its_parallel_loops() {
    let process = active();
    with_level(Level::Portable, || {
        assert_eq!(active(), Level::Portable);
        // Another thread keeps the process level ...
        let other = std::thread::spawn(active).join().unwrap();
        assert_eq!(other, process);
        // ... but the chunks of a parallel loop started here run at this
        // thread's level, whichever worker takes them.
        let mut seen = vec![None; 256];
        mvtap_kernels::par::for_each_chunk(&mut seen, 1, |_, c| c[0] = Some(active()));
        assert!(seen.iter().all(|&l| l == Some(Level::Portable)), "{seen:?}");
        let mut seen = vec![None; 256];
        let cells: Vec<_> = seen.iter_mut().map(std::sync::Mutex::new).collect();
        mvtap_kernels::par::for_each_index(cells.len(), |i| {
            **cells[i].lock().unwrap() = Some(active());
        });
        drop(cells);
        assert!(seen.iter().all(|&l| l == Some(Level::Portable)), "{seen:?}");
    });
    assert_eq!(active(), process);
    // Workers that ran those chunks are back at the process level.
    let mut after = vec![None; 256];
    mvtap_kernels::par::for_each_chunk(&mut after, 1, |_, c| c[0] = Some(active()));
    assert!(after.iter().all(|&l| l == Some(process)), "{after:?}");
}

#[test]
fn pooling_and_sampling_match_their_references_bit_for_bit() {
    use mvtap_kernels::consts::{edges, MAX_LANES};
    use mvtap_kernels::pool::{avg_pool2x2_hwc, avg_pool2x2_hwc_scalar};
    use mvtap_kernels::sample::{
        bilinear_hwc, bilinear_hwc_grid, bilinear_hwc_pooled, bilinear_hwc_scalar, Padding,
    };
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    each_level("pool, sample", |level| {
        for c in edges(MAX_LANES) {
            for &(h, w) in &[(2, 2), (5, 4), (9, 14)] {
                // Full mantissas of mixed magnitude, so that sums in another
                // order round differently.
                let map: Vec<f32> = values(h * w * c, (h * w + c) as u64)
                    .iter()
                    .enumerate()
                    .map(|(i, v)| v * (1.0 + (i % 13) as f32 * 0.7311))
                    .collect();
                let want = avg_pool2x2_hwc_scalar(&map, h, w, c);
                let mut pooled = Vec::new();
                let (ph, pw) = avg_pool2x2_hwc(&map, h, w, c, &mut pooled);
                assert_eq!(bits(&pooled), bits(&want), "pool {h}x{w}x{c} at {level:?}");
                let points: Vec<[f32; 2]> = (0..23)
                    .map(|i| [i as f32 * 0.37 - 1.5, (i % 5) as f32 * 1.3 - 0.6])
                    .collect();
                for pad in [Padding::Border, Padding::Zeros] {
                    let mut grid = vec![0f32; points.len() * c];
                    bilinear_hwc_grid(&pooled, ph, pw, c, &points, pad, &mut grid);
                    let mut fly = vec![0f32; points.len() * c];
                    bilinear_hwc_pooled(&map, h, w, c, &points, pad, &mut Vec::new(), &mut fly);
                    for (i, p) in points.iter().enumerate() {
                        let mut one = vec![0f32; c];
                        bilinear_hwc_scalar(&pooled, ph, pw, c, p[0], p[1], pad, &mut one);
                        let at = format!("{p:?} of {ph}x{pw}x{c} ({pad:?}) at {level:?}");
                        assert_eq!(bits(&grid[i * c..(i + 1) * c]), bits(&one), "grid {at}");
                        assert_eq!(bits(&fly[i * c..(i + 1) * c]), bits(&one), "pooled {at}");
                        let mut single = vec![0f32; c];
                        bilinear_hwc(&pooled, ph, pw, c, p[0], p[1], pad, &mut single);
                        assert_eq!(bits(&single), bits(&one), "single {at}");
                    }
                }
            }
        }
    });
}
