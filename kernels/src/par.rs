//! The threading switch: rayon with the `threads` feature, sequential without.

#[cfg(feature = "threads")]
use crate::simd::LevelScope;

/// Calls `f(index, chunk)` for each `chunk`-sized piece of `data` (the last
/// may be shorter), in parallel when threads are enabled.
pub fn for_each_chunk<T: Send>(
    data: &mut [T],
    chunk: usize,
    f: impl Fn(usize, &mut [T]) + Sync + Send,
) {
    for_each_chunk_with(data, chunk, || (), |_, i, c| f(i, c));
}

/// [`for_each_chunk`] with per-worker scratch: `f(&mut scratch, index,
/// chunk)`, where `scratch` comes from `init` once per run of chunks a
/// worker takes (not once per chunk), so buffers are reused.
pub fn for_each_chunk_with<T: Send, S>(
    data: &mut [T],
    chunk: usize,
    init: impl Fn() -> S + Sync + Send,
    f: impl Fn(&mut S, usize, &mut [T]) + Sync + Send,
) {
    let chunk = chunk.max(1);
    #[cfg(feature = "threads")]
    {
        use rayon::prelude::*;
        // Each chunk runs at the SIMD level of the thread that started the
        // loop (see `simd::with_level`).
        let level = LevelScope::current();
        data.par_chunks_mut(chunk)
            .enumerate()
            .for_each_init(init, |s, (i, c)| level.enter(|| f(s, i, c)));
    }
    #[cfg(not(feature = "threads"))]
    {
        let mut s = init();
        data.chunks_mut(chunk)
            .enumerate()
            .for_each(|(i, c)| f(&mut s, i, c));
    }
}

/// Calls `f(i)` for `i` in `0..n`, in parallel when threads are enabled.
pub fn for_each_index(n: usize, f: impl Fn(usize) + Sync + Send) {
    #[cfg(feature = "threads")]
    {
        use rayon::prelude::*;
        let level = LevelScope::current();
        (0..n).into_par_iter().for_each(|i| level.enter(|| f(i)));
    }
    #[cfg(not(feature = "threads"))]
    {
        (0..n).for_each(f);
    }
}

/// Threads the parallel loops run on (1 without the `threads` feature).
pub fn threads() -> usize {
    #[cfg(feature = "threads")]
    {
        rayon::current_num_threads()
    }
    #[cfg(not(feature = "threads"))]
    {
        1
    }
}
