//! Throughput of the kernels on the shapes the released models use.
//! `cargo bench -p mvtap-kernels` prints GFLOP/s (no assertions).

use std::time::Instant;

use mvtap_kernels::activation::Activation;
use mvtap_kernels::attention::{attention, attention_at, AttnArgs, Seqs};
use mvtap_kernels::conv::{Conv2d, PackedConv};
use mvtap_kernels::gemm::{
    bf16_peak_gflops, gemm, gemm_on, Epilogue, FastUnit, PackedB, Precision, RowMajor,
};
use mvtap_kernels::pool::avg_pool2x2_hwc;
use mvtap_kernels::sample::{bilinear_hwc_grid, bilinear_hwc_pooled, Padding};

fn time<F: FnMut()>(mut f: F) -> f64 {
    f();
    let reps = 3;
    let start = Instant::now();
    for _ in 0..reps {
        f();
    }
    start.elapsed().as_secs_f64() / reps as f64
}

/// faer's GEMM on the same row-major operands, for comparison.
fn matmul_faer(a: &[f32], b: &[f32], out: &mut [f32], m: usize, k: usize, n: usize) {
    use faer::{Accum, MatMut, MatRef, Par};
    let par = match rayon::current_num_threads() {
        1 => Par::Seq,
        t => Par::rayon(t),
    };
    faer::linalg::matmul::matmul(
        MatMut::from_row_major_slice_mut(out, m, n),
        Accum::Replace,
        MatRef::from_row_major_slice(a, m, k),
        MatRef::from_row_major_slice(b, k, n),
        1.0f32,
        par,
    );
}

/// 7x7 support grids sampled from a stored pooled level against the same
/// level pooled from the one below on the fly (the feature pyramids' odd
/// levels), one thread, alternated in one process.
fn pooled_sampling() {
    let (h, w, c) = (96usize, 128usize, 128usize);
    let map: Vec<f32> = (0..h * w * c).map(|i| (i % 97) as f32 / 97.0).collect();
    let mut pooled = Vec::new();
    let (ph, pw) = avg_pool2x2_hwc(&map, h, w, c, &mut pooled);
    let grids = 4096;
    let centres: Vec<[f32; 2]> = (0..grids)
        .map(|i| {
            let t = i as f32 * 0.618;
            [(t * 7.3) % pw as f32, (t * 3.1) % ph as f32]
        })
        .collect();
    let grid = |[x, y]: [f32; 2]| -> Vec<[f32; 2]> {
        (0..49)
            .map(|i| [x + ((i / 7) as f32 - 3.0), y + ((i % 7) as f32 - 3.0)])
            .collect()
    };
    let mut out = vec![0f32; 49 * c];
    let mut patch = Vec::new();
    let levels = mvtap_kernels::simd::available();
    let mut stored = vec![f64::MAX; levels.len()];
    let mut fly = vec![f64::MAX; levels.len()];
    for _ in 0..5 {
        for (i, &l) in levels.iter().enumerate() {
            mvtap_kernels::simd::with_level(l, || {
                stored[i] = stored[i].min(time(|| {
                    for &p in &centres {
                        let g = grid(p);
                        bilinear_hwc_grid(&pooled, ph, pw, c, &g, Padding::Border, &mut out);
                    }
                }));
                fly[i] = fly[i].min(time(|| {
                    for &p in &centres {
                        let g = grid(p);
                        bilinear_hwc_pooled(
                            &map,
                            h,
                            w,
                            c,
                            &g,
                            Padding::Border,
                            &mut patch,
                            &mut out,
                        );
                    }
                }));
            });
        }
    }
    for (i, l) in levels.iter().enumerate() {
        println!(
            "support grids 7x7 of {c} channels at {ph}x{pw} ({}): stored {:.2} us, pooled from {h}x{w} on the fly {:.2} us per grid",
            l.name(),
            stored[i] / grids as f64 * 1e6,
            fly[i] / grids as f64 * 1e6
        );
    }
}

fn main() {
    println!("threads: {}", rayon::current_num_threads());
    pooled_sampling();
    println!(
        "fp32 FMA peak: {:.1} GFLOP/s one thread, {:.1} GFLOP/s two",
        mvtap_kernels::simd::peak::single_thread_gflops(),
        mvtap_kernels::simd::peak::peak_gflops(2)
    );
    let bf16_peaks: Vec<(FastUnit, f64)> = [FastUnit::Amx, FastUnit::Avx512Bf16]
        .into_iter()
        .filter(|u| u.available())
        .map(|u| (u, bf16_peak_gflops(u, 2)))
        .collect();
    for &(unit, peak) in &bf16_peaks {
        println!(
            "bf16 peak on {}: {peak:.1} GFLOP/s two threads",
            unit.name()
        );
    }
    for &(m, k, n) in &[
        (96usize, 128usize, 64usize),
        (96, 128, 512),
        (960, 384, 384),
    ] {
        let x = vec![0.5f32; m * k];
        let w = vec![0.25f32; n * k];
        let packed = PackedB::from_weight(&w, n, k);
        let mut out = vec![0f32; m * n];
        let epi = Epilogue {
            bias: None,
            act: Activation::None,
            accumulate: false,
        };
        let reps = (2e9 / (2 * m * k * n) as f64) as usize + 1;
        let s = time(|| {
            for _ in 0..reps {
                gemm(
                    &RowMajor::new(&x, m, k, k),
                    &packed,
                    &mut out,
                    n,
                    epi,
                    Precision::Exact,
                )
            }
        });
        println!(
            "gemm {m}x{k}x{n} x{reps}: {:.1} GFLOP/s",
            2.0 * (m * k * n * reps) as f64 / s / 1e9
        );
    }
    for &(m, k, n, act, what) in &[
        (
            4096usize,
            384usize,
            384usize,
            Activation::None,
            "refiner q/out (V=2,N=64,S=16)",
        ),
        (
            4096,
            384,
            1536,
            Activation::GeluTanh,
            "refiner mlp.fc1 + GELU",
        ),
        (4096, 1536, 384, Activation::None, "refiner mlp.fc2"),
        (2048, 2401, 384, Activation::GeluErf, "corr_mlp.fc1 + GELU"),
    ] {
        let x = vec![0.5f32; m * k];
        let w = vec![0.25f32; n * k];
        let b = vec![0.0f32; n];
        let mut out = vec![0f32; m * n];
        let packed = PackedB::from_weight(&w, n, k);
        let epi = Epilogue {
            bias: Some(&b),
            act,
            accumulate: false,
        };
        let s = time(|| {
            gemm(
                &RowMajor::new(&x, m, k, k),
                &packed,
                &mut out,
                n,
                epi,
                Precision::Exact,
            )
        });
        let wt: Vec<f32> = (0..k * n).map(|i| w[(i % n) * k + i / n]).collect();
        let sf = time(|| matmul_faer(&x, &wt, &mut out, m, k, n));
        let fast = Precision::Fast;
        let sb = time(|| gemm(&RowMajor::new(&x, m, k, k), &packed, &mut out, n, epi, fast));
        println!(
            "gemm {m}x{k}x{n} ({what}): {:.1} GFLOP/s (faer {:.1}), level {}; fast {:.1} GFLOP/s on {}",
            2.0 * (m * k * n) as f64 / s / 1e9,
            2.0 * (m * k * n) as f64 / sf / 1e9,
            mvtap_kernels::simd::active().name(),
            2.0 * (m * k * n) as f64 / sb / 1e9,
            mvtap_kernels::gemm::fast_unit().unwrap_or("f32 (no bf16 unit)")
        );
        for &(unit, peak) in &bf16_peaks {
            let su = time(|| gemm_on(unit, &RowMajor::new(&x, m, k, k), &packed, &mut out, n, epi));
            let rate = 2.0 * (m * k * n) as f64 / su / 1e9;
            println!(
                "  bf16 on {}: {rate:.1} GFLOP/s ({:.0}% of its probe)",
                unit.name(),
                100.0 * rate / peak
            );
        }
    }
    for &(lq, lk, batch, what) in &[
        (16usize, 16usize, 256usize, "time"),
        (2, 2, 2048, "views"),
        (64, 64, 32, "space virtual"),
        (64, 1024, 32, "space, 1024 points"),
    ] {
        let (heads, dh) = (8, 48);
        let hd = heads * dh;
        let q = vec![0.01f32; batch * lq * hd];
        let kv = vec![0.02f32; batch * lk * 2 * hd];
        let mut out = vec![0f32; batch * lq * hd];
        let args = AttnArgs::fused_kv(
            &q,
            &kv,
            heads,
            dh,
            Seqs::contiguous(batch, lq),
            Seqs::contiguous(batch, lk),
        );
        let s = time(|| attention(&args, &mut out, hd));
        let sf = time(|| attention_at(&args, &mut out, hd, Precision::Fast));
        let flops = 4.0 * (batch * heads * lq * lk * dh) as f64;
        println!(
            "attention {what} {batch}x{lq}x{lk}: {:.2} ms, {:.1} GFLOP/s; fast {:.2} ms, {:.1} GFLOP/s",
            s * 1e3,
            flops / s / 1e9,
            sf * 1e3,
            flops / sf / 1e9
        );
    }
    for &(ci, co, k, st, h, w, what) in &[
        (
            3usize,
            64usize,
            7usize,
            2usize,
            384usize,
            512usize,
            "fnet.conv1 at 384x512",
        ),
        (64, 64, 3, 1, 192, 256, "fnet.layer1 conv"),
        (96, 128, 3, 2, 96, 128, "fnet.layer3.0.conv1"),
        (448, 256, 3, 1, 96, 128, "fnet.conv2"),
    ] {
        let cfg = Conv2d {
            in_channels: ci,
            out_channels: co,
            kernel: k,
            stride: st,
            padding: k / 2,
        };
        let (ho, wo) = cfg.output_size(h, w);
        let x = vec![0.5f32; ci * h * w];
        let wt = vec![0.1f32; co * ci * k * k];
        let mut out = vec![0f32; co * ho * wo];
        let conv = PackedConv::new(cfg, &wt);
        let s = time(|| conv.forward(&x, h, w, None, &mut out, Precision::Exact));
        let sb = time(|| conv.forward(&x, h, w, None, &mut out, Precision::Fast));
        let flops = 2.0 * (co * ci * k * k * ho * wo) as f64;
        println!(
            "conv {ci}->{co} k{k}/{st} {h}x{w} ({what}): fast {:.1} GFLOP/s",
            flops / sb / 1e9
        );
        println!(
            "conv {ci}->{co} k{k}/{st} {h}x{w} ({what}): {:.1} GFLOP/s (direct-convolution FLOPs)",
            flops / s / 1e9
        );
        if k == 3 && st == 1 {
            // The exact mode runs these as Winograd F(2x2, 3x3); the
            // direct implicit GEMM alongside, for comparison.
            let direct = PackedConv::new_direct(cfg, &wt);
            let sd = time(|| direct.forward(&x, h, w, None, &mut out, Precision::Exact));
            println!(
                "  direct implicit GEMM: {:.1} GFLOP/s (Winograd {:.2}x faster)",
                flops / sd / 1e9,
                sd / s
            );
        }
    }
}
