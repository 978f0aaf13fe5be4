//! A short probe of this CPU's fp32 FMA throughput: the ceiling that
//! benchmark figures are reported against.

use super::{dispatch, Isa, SimdOp};

struct FmaLoop(u64);

impl SimdOp for FmaLoop {
    type Output = f32;
    #[inline(always)]
    fn run<S: Isa>(self, s: S) -> f32 {
        // 24 independent accumulators hide the FMA latency (4 cycles x 2
        // ports x 3) the way a register-tiled GEMM does.
        let mut acc = [s.zero(); 24];
        let a = s.splat(0.999_999);
        let b = s.splat(1e-7);
        for _ in 0..self.0 {
            for x in acc.iter_mut() {
                *x = s.fma(*x, a, b);
            }
        }
        let mut t = s.zero();
        for x in acc {
            t = s.add(t, x);
        }
        s.reduce_add(t)
    }
}

/// FLOPs per iteration of [`FmaLoop`] for `lanes`-wide vectors.
fn flops_per_iter(lanes: usize) -> f64 {
    (24 * 2 * lanes) as f64
}

/// Measured fp32 GFLOP/s of one thread at the active level (about 20 ms).
pub fn single_thread_gflops() -> f64 {
    let lanes = match super::active() {
        super::Level::Avx512 => 16,
        _ => 8,
    };
    let mut iters = 1u64 << 16;
    loop {
        let t = std::time::Instant::now();
        let r = dispatch(FmaLoop(iters));
        let dt = t.elapsed().as_secs_f64();
        std::hint::black_box(r);
        if dt > 0.02 || iters > 1 << 30 {
            return flops_per_iter(lanes) * iters as f64 / dt / 1e9;
        }
        iters *= 4;
    }
}

/// Measured fp32 GFLOP/s with `threads` threads running the probe at once.
pub fn peak_gflops(threads: usize) -> f64 {
    let threads = threads.max(1);
    let per: Vec<f64> = std::thread::scope(|sc| {
        let hs: Vec<_> = (0..threads)
            .map(|_| sc.spawn(single_thread_gflops))
            .collect();
        hs.into_iter().map(|h| h.join().unwrap_or(0.0)).collect()
    });
    per.iter().sum()
}
