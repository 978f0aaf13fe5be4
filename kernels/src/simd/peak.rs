//! A short probe of this CPU's fp32 FMA throughput: the ceiling that
//! benchmark figures are reported against. Its timing loop also runs the
//! bf16 probe ([`crate::gemm::bf16_peak_gflops`]).

use super::{dispatch, Isa, Level, SimdOp};

struct FmaLoop(u64);

impl SimdOp for FmaLoop {
    type Output = f32;
    #[inline(always)]
    fn run<S: Isa>(self, s: S) -> f32 {
        // Enough independent accumulators to cover the FMA latency on both
        // ports, few enough to stay in registers next to the two constants:
        // 24 of 32 zmm (AVX-512), 10 of 16 ymm (AVX2), 6 f32x8 (two xmm
        // each) on the portable level. 24 on AVX2 spilled to the stack and
        // read 34 GFLOP/s on a Zen 3 core whose GEMM reaches 88; 10 chains
        // read 93 there (12 and 14 read 67-69).
        if S::LANES == 16 {
            self.chains::<S, 24>(s)
        } else if S::LEVEL == Level::Portable {
            self.chains::<S, 6>(s)
        } else {
            self.chains::<S, 10>(s)
        }
    }
}

impl FmaLoop {
    /// `C` independent FMA chains of `self.0` steps each.
    #[inline(always)]
    fn chains<S: Isa, const C: usize>(self, s: S) -> f32 {
        let mut acc = [s.zero(); C];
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

/// FLOPs per iteration of [`FmaLoop`] at `level`.
fn flops_per_iter(level: Level) -> f64 {
    let (chains, lanes) = match level {
        Level::Avx512 => (24, 16),
        Level::Avx2 => (10, 8),
        Level::Portable => (6, 8),
    };
    (chains * 2 * lanes) as f64
}

/// Timed rounds of a probe; the best counts, because a round can only be
/// slowed (by other processes, a frequency ramp), never sped up.
const ROUNDS: usize = 5;

/// Measured fp32 GFLOP/s of one thread at the active level: the best of
/// `ROUNDS` rounds of about 20 ms.
pub fn single_thread_gflops() -> f64 {
    let level = super::active();
    best_gflops(flops_per_iter(level), |iters| {
        std::hint::black_box(dispatch(FmaLoop(iters)));
    })
}

/// Measured fp32 GFLOP/s with `threads` threads running the probe at once.
pub fn peak_gflops(threads: usize) -> f64 {
    on_threads(threads, single_thread_gflops)
}

/// The best GFLOP/s of `ROUNDS` timed rounds of `run(iters)`, which does
/// `flops_per_iter` FLOPs per iteration: `iters` grows until a round takes
/// about 20 ms.
pub(crate) fn best_gflops(flops_per_iter: f64, run: impl Fn(u64)) -> f64 {
    let mut iters = 1u64 << 16;
    let mut best = 0f64;
    let mut rounds = 0;
    while rounds < ROUNDS {
        let t = std::time::Instant::now();
        run(iters);
        let dt = t.elapsed().as_secs_f64();
        if dt > 0.02 || iters > 1 << 30 {
            best = best.max(flops_per_iter * iters as f64 / dt / 1e9);
            rounds += 1;
        } else {
            iters *= 4;
        }
    }
    best
}

/// The sum of `probe`'s GFLOP/s over `threads` threads running it at once.
pub(crate) fn on_threads(threads: usize, probe: fn() -> f64) -> f64 {
    let threads = threads.max(1);
    let per: Vec<f64> = std::thread::scope(|sc| {
        let hs: Vec<_> = (0..threads).map(|_| sc.spawn(probe)).collect();
        hs.into_iter().map(|h| h.join().unwrap_or(0.0)).collect()
    });
    per.iter().sum()
}
