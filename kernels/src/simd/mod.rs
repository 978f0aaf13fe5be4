//! Portable SIMD with one runtime dispatch point.
//!
//! Kernels are written once, generic over an [`Isa`] token, as a
//! [`SimdOp`]. [`dispatch`] picks the best instruction set the CPU has (once,
//! at first use) and runs the op inside a `#[target_feature]` trampoline, so
//! the generic code is compiled for AVX-512 or AVX2+FMA even in a default
//! build. A token can only be made where its CPU feature is present, which is
//! what makes the `unsafe` intrinsics inside the implementations sound.
//!
//! - x86_64: [`Level::Avx512`] (AVX-512F, 16 lanes), [`Level::Avx2`] (AVX2 +
//!   FMA, 8 lanes), [`Level::Portable`] otherwise.
//! - wasm32 and every other target: [`Level::Portable`], `wide::f32x8`,
//!   which uses `simd128` when the build enables it (compile time).
//!
//! The dispatch boundary is a whole loop (a GEMM, a batch of attention, a set
//! of rows): never a single vector op.

pub mod math;
#[cfg(not(target_arch = "wasm32"))]
pub mod peak;
mod portable;
#[cfg(target_arch = "x86_64")]
mod x86;

use std::cell::Cell;
use std::sync::OnceLock;

pub use portable::Portable;
#[cfg(target_arch = "x86_64")]
pub use x86::{Avx2, Avx512};

/// An instruction-set level, ordered from weakest to strongest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Level {
    /// `wide::f32x8` at the build's baseline (SSE2 on x86_64, simd128 on
    /// wasm32 when enabled at compile time).
    Portable = 0,
    /// AVX2 with FMA, 8 lanes.
    Avx2 = 1,
    /// AVX-512F (+VL), 16 lanes.
    Avx512 = 2,
}

impl Level {
    /// Lower-case name (`portable`, `avx2`, `avx512`).
    pub fn name(self) -> &'static str {
        match self {
            Level::Portable => "portable",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
        }
    }

    fn from_u8(v: u8) -> Self {
        match v {
            2 => Level::Avx512,
            1 => Level::Avx2,
            _ => Level::Portable,
        }
    }

    /// Parses a [`Level::name`].
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "portable" => Some(Level::Portable),
            "avx2" => Some(Level::Avx2),
            "avx512" => Some(Level::Avx512),
            _ => None,
        }
    }
}

/// The best level this CPU supports (detected once).
pub fn detected() -> Level {
    static DETECTED: OnceLock<Level> = OnceLock::new();
    *DETECTED.get_or_init(detect)
}

fn detect() -> Level {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
        {
            return Level::Avx512;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return Level::Avx2;
        }
    }
    Level::Portable
}

/// Every level this CPU can run, weakest first.
pub fn available() -> Vec<Level> {
    [Level::Portable, Level::Avx2, Level::Avx512]
        .into_iter()
        .filter(|&l| l <= detected())
        .collect()
}

/// The process's level: [`detected`], lowered by `MVTAP_SIMD` if set. Read
/// once: it is configuration of the process (the CPU and its environment),
/// fixed for its life, so it is global. Only the override of
/// [`with_level`] is scoped, to one thread and the kernels' parallel loops
/// it starts.
fn process_level() -> Level {
    static PROCESS: OnceLock<Level> = OnceLock::new();
    *PROCESS.get_or_init(|| {
        let level = detected();
        match std::env::var("MVTAP_SIMD")
            .ok()
            .and_then(|s| Level::parse(s.trim()))
        {
            Some(want) => level.min(want),
            None => level,
        }
    })
}

const UNSET: u8 = u8::MAX;

thread_local! {
    /// This thread's override of [`process_level`] (`UNSET`: none), set by
    /// [`with_level`] and, for the chunks of a parallel loop, by
    /// [`LevelScope::enter`].
    static SCOPED: Cell<u8> = const { Cell::new(UNSET) };
}

/// The level [`dispatch`] uses on this thread: the detected one, lowered by
/// the environment variable `MVTAP_SIMD=portable|avx2|avx512` if set, or
/// the one a surrounding [`with_level`] chose.
pub fn active() -> Level {
    match SCOPED.with(Cell::get) {
        UNSET => process_level(),
        v => Level::from_u8(v),
    }
}

/// Runs `f` with [`dispatch`] at `level` (at most [`detected`]): on the
/// calling thread and in the parallel loops of [`crate::par`] that `f`
/// starts (each chunk carries the level of the thread that started the
/// loop), so tests running in parallel at different levels do not see
/// each other's. Threads `f` spawns itself, or rayon loops outside
/// [`crate::par`], run at the process level. For tests and benchmarks that
/// compare levels.
pub fn with_level<R>(level: Level, f: impl FnOnce() -> R) -> R {
    LevelScope(level.min(detected()) as u8).enter(f)
}

/// The calling thread's level override, to carry into the chunks of a
/// parallel loop (another thread may run them).
#[derive(Clone, Copy)]
pub(crate) struct LevelScope(u8);

impl LevelScope {
    /// The calling thread's override (or none).
    #[cfg_attr(not(feature = "threads"), allow(dead_code))]
    pub(crate) fn current() -> Self {
        Self(SCOPED.with(Cell::get))
    }

    /// Runs `f` with this override on the calling thread, restoring the
    /// thread's own afterwards (also when `f` panics): a rayon worker that
    /// runs a chunk of this loop next to chunks of another keeps them
    /// apart.
    pub(crate) fn enter<R>(self, f: impl FnOnce() -> R) -> R {
        struct Restore(u8);
        impl Drop for Restore {
            fn drop(&mut self) {
                SCOPED.with(|c| c.set(self.0));
            }
        }
        let _restore = Restore(SCOPED.with(|c| c.replace(self.0)));
        f()
    }
}

/// The most lanes an [`Isa`] may have (the scratch buffers of
/// [`Isa::load_partial`] and [`Isa::store_partial`] hold this many).
pub const MAX_LANES: usize = 16;

/// A vector instruction set: a token type whose values exist only where the
/// CPU supports it. All methods are `#[inline(always)]` so they compile with
/// the features of the trampoline they are inlined into.
///
/// # Safety
///
/// The kernels trust an implementation for raw-pointer bounds, so an
/// implementation must guarantee:
/// - a value of the type can only be constructed where the CPU supports the
///   instruction set its methods use (the methods call intrinsics of that
///   set without further checks);
/// - [`Isa::LANES`] is the exact number of f32 in [`Isa::F`], at least 1 and
///   at most [`MAX_LANES`]: [`Isa::loadu`] reads exactly `LANES`
///   consecutive f32 from its pointer and [`Isa::storeu`] writes exactly
///   `LANES`, never more (kernels size their bounds checks by `LANES`);
/// - [`Isa::LEVEL`] names the instruction set the methods use.
///
/// The tokens of this module ([`Portable`], [`Avx2`], [`Avx512`]) are the
/// implementations; another crate has no reason to add one.
pub unsafe trait Isa: Copy + Send + Sync + 'static {
    /// A vector of `LANES` f32.
    type F: Copy;
    /// f32 lanes per vector (the trait's safety contract: exact, in
    /// `1..=MAX_LANES`).
    const LANES: usize;
    /// Which level this is.
    const LEVEL: Level;

    fn splat(self, v: f32) -> Self::F;
    fn zero(self) -> Self::F {
        self.splat(0.0)
    }
    /// Loads `LANES` values from `p`.
    ///
    /// # Safety
    /// `p` must be valid for reading `LANES` f32 (no alignment needed).
    unsafe fn loadu(self, p: *const f32) -> Self::F;
    /// Stores `LANES` values to `p`.
    ///
    /// # Safety
    /// `p` must be valid for writing `LANES` f32 (no alignment needed).
    unsafe fn storeu(self, p: *mut f32, v: Self::F);
    fn add(self, a: Self::F, b: Self::F) -> Self::F;
    fn sub(self, a: Self::F, b: Self::F) -> Self::F;
    fn mul(self, a: Self::F, b: Self::F) -> Self::F;
    fn div(self, a: Self::F, b: Self::F) -> Self::F;
    /// `a * b + c`, fused where the ISA has FMA.
    fn fma(self, a: Self::F, b: Self::F, c: Self::F) -> Self::F;
    fn max(self, a: Self::F, b: Self::F) -> Self::F;
    fn min(self, a: Self::F, b: Self::F) -> Self::F;
    fn abs(self, a: Self::F) -> Self::F;
    fn sqrt(self, a: Self::F) -> Self::F;
    /// Round to nearest (ties to even).
    fn round(self, a: Self::F) -> Self::F;
    /// `2^n` for integer-valued `n` in [-126, 127].
    fn pow2i(self, n: Self::F) -> Self::F;
    /// Lane-wise `if a < b { x } else { y }`.
    fn select_lt(self, a: Self::F, b: Self::F, x: Self::F, y: Self::F) -> Self::F;
    /// `|mag|` with the sign of `sign`.
    fn copysign(self, mag: Self::F, sign: Self::F) -> Self::F;
    fn reduce_add(self, a: Self::F) -> f32;
    fn reduce_max(self, a: Self::F) -> f32;

    /// Loads `s[..LANES]`.
    #[inline(always)]
    fn load(self, s: &[f32]) -> Self::F {
        assert!(s.len() >= Self::LANES, "simd load past the end");
        // SAFETY: the assert guarantees LANES readable values, and `loadu`
        // reads exactly LANES (the trait's contract).
        unsafe { self.loadu(s.as_ptr()) }
    }
    /// Stores into `s[..LANES]`.
    #[inline(always)]
    fn store(self, s: &mut [f32], v: Self::F) {
        assert!(s.len() >= Self::LANES, "simd store past the end");
        // SAFETY: the assert guarantees LANES writable values, and `storeu`
        // writes exactly LANES (the trait's contract).
        unsafe { self.storeu(s.as_mut_ptr(), v) }
    }
    /// Loads `s` (fewer than `LANES` values), zero-filling the rest.
    #[inline(always)]
    fn load_partial(self, s: &[f32]) -> Self::F {
        let mut buf = [0f32; MAX_LANES];
        let n = s.len().min(Self::LANES);
        buf[..n].copy_from_slice(&s[..n]);
        self.load(&buf)
    }
    /// Stores the first `s.len()` (< `LANES`) lanes of `v`.
    #[inline(always)]
    fn store_partial(self, s: &mut [f32], v: Self::F) {
        let mut buf = [0f32; MAX_LANES];
        self.store(&mut buf, v);
        let n = s.len().min(Self::LANES);
        s[..n].copy_from_slice(&buf[..n]);
    }
    /// Loads `s[..n]` (`n <= LANES`), zero-filling the rest: a whole
    /// vector when `n == LANES`, for loops whose last step is partial.
    #[inline(always)]
    fn load_n(self, s: &[f32], n: usize) -> Self::F {
        if n == Self::LANES {
            self.load(s)
        } else {
            self.load_partial(&s[..n])
        }
    }
    /// Stores the first `n` (`<= LANES`) lanes of `v` into `s[..n]`.
    #[inline(always)]
    fn store_n(self, s: &mut [f32], n: usize, v: Self::F) {
        if n == Self::LANES {
            self.store(s, v)
        } else {
            self.store_partial(&mut s[..n], v)
        }
    }
}

/// A lane-wise vector function. A trait rather than a closure: closures
/// cannot be forced inline, and one that is not inlined into the trampoline
/// runs without its target features (intrinsics become calls).
pub trait Lanewise: Copy {
    fn apply<S: Isa>(self, s: S, v: S::F) -> S::F;
}

/// Applies `f` to every element of `x` (the tail zero-padded).
#[inline(always)]
pub fn map_in_place<S: Isa, F: Lanewise>(s: S, x: &mut [f32], f: F) {
    let mut chunks = x.chunks_exact_mut(S::LANES);
    for c in &mut chunks {
        let v = f.apply(s, s.load(c));
        s.store(c, v);
    }
    let tail = chunks.into_remainder();
    if !tail.is_empty() {
        let v = f.apply(s, s.load_partial(tail));
        s.store_partial(tail, v);
    }
}

/// A kernel generic over the instruction set.
pub trait SimdOp {
    type Output;
    /// Runs the kernel with `isa`. Implementations should be
    /// `#[inline(always)]` so they inherit the trampoline's features.
    fn run<S: Isa>(self, isa: S) -> Self::Output;
}

/// Runs `op` with the [`active`] level.
#[inline]
pub fn dispatch<O: SimdOp>(op: O) -> O::Output {
    match active() {
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => {
            // SAFETY: `active` never exceeds `detected`, so the CPU has
            // AVX-512F/VL, AVX2 and FMA.
            unsafe { x86::run_avx512(op) }
        }
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => {
            // SAFETY: as above, the CPU has AVX2 and FMA.
            unsafe { x86::run_avx2(op) }
        }
        _ => op.run(Portable::new()),
    }
}
