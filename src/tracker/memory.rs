//! The memory a learned-model run will need, estimated before it starts,
//! and the memory the process may use: a scene that cannot fit is refused
//! at once with the figure and what to change, instead of the kernel
//! killing the run minutes later.
//!
//! The estimate adds what the model holds at its peak (see
//! [`MemoryEstimate`]); each term is an upper bound of the buffers the
//! forward pass allocates, so a run the check lets through may still use
//! less.

use crate::config::ModelConfig;
use crate::error::{Error, Result};

/// The dimensions of a run, as the check needs them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunShape {
    /// Views V.
    pub views: usize,
    /// Frames T per view.
    pub frames: usize,
    /// Query points N.
    pub points: usize,
    /// The scene's frame height and width.
    pub frame: (usize, usize),
    /// Whether the scene's video is in memory already (counted as held:
    /// it stays resident for the run).
    pub video_in_memory: bool,
    /// The resolution the model runs at (height, width).
    pub run: (usize, usize),
    /// Worker threads (each has its own encoder scratch).
    pub threads: usize,
}

/// Bytes the run holds at its peak, by what holds them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MemoryEstimate {
    /// The video (in memory) and the resized f32 frames of the windows.
    pub frames: u64,
    /// The feature maps of every frame and their correlation pyramids.
    pub pyramids: u64,
    /// Per (view, frame, point): track features, correlation samples and
    /// the transformer's activations.
    pub track_features: u64,
    /// The encoder's per-thread scratch at the run resolution.
    pub scratch: u64,
    /// The packed weight copies.
    pub weights: u64,
}

impl MemoryEstimate {
    /// The sum of the terms (saturating: an absurd scene gives `u64::MAX`,
    /// never an overflow).
    pub fn total(&self) -> u64 {
        [
            self.frames,
            self.pyramids,
            self.track_features,
            self.scratch,
            self.weights,
        ]
        .iter()
        .fold(0u64, |a, &b| a.saturating_add(b))
    }
}

/// Saturating product of sizes, as u64.
fn product(xs: &[usize]) -> u64 {
    xs.iter().fold(1u64, |a, &b| a.saturating_mul(b as u64))
}

/// The working set of a learned-model run of `shape` under `cfg`, with
/// `packed_weights` bytes of packed weights.
pub fn estimate_learned(
    cfg: &ModelConfig,
    packed_weights: usize,
    shape: &RunShape,
) -> MemoryEstimate {
    let (v, t, n) = (shape.views, shape.frames, shape.points);
    let (h, w) = shape.run;
    let s = cfg.stride.max(1);
    let (h4, w4) = (h.div_ceil(s), w.div_ceil(s));
    let c = cfg.latent_dim;
    let f32s = 4u64;
    let video = if shape.video_in_memory {
        product(&[v, t, shape.frame.0, shape.frame.1, 3])
    } else {
        0
    };
    // One resized f32 frame per view and window frame.
    let window = cfg.window_len.min(t.max(1));
    let resized = product(&[v, window, h, w, 3]).saturating_mul(f32s);
    // Level 0 plus the other even levels (the odd ones are pooled where
    // they are sampled, not stored; each level is a quarter of the one
    // before): under 1/15 of level 0 together.
    let fmaps = product(&[v, t, h4, w4, c]).saturating_mul(f32s);
    let pyramids = fmaps.saturating_add(fmaps / 15);
    // Correlation samples of every level, the track features and the
    // refiner's input/hidden activations (about 4 copies of its width).
    let corr = product(&[
        cfg.corr_levels,
        2 * cfg.corr_radius + 1,
        2 * cfg.corr_radius + 1,
    ]);
    let per_entry = (c as u64)
        .saturating_mul(2)
        .saturating_add(corr)
        .saturating_add((cfg.hidden_size as u64).saturating_mul(4));
    let track_features = product(&[v, window, n])
        .saturating_mul(per_entry)
        .saturating_mul(f32s);
    // The encoder's widest activation: half resolution, 2x the latent width,
    // input and output buffers.
    let scratch = product(&[shape.threads.max(1), h.div_ceil(2), w.div_ceil(2), 2 * c, 2])
        .saturating_mul(f32s);
    MemoryEstimate {
        frames: video.saturating_add(resized),
        pyramids,
        track_features,
        scratch,
        weights: packed_weights as u64,
    }
}

/// The memory this process may still use: the smaller of the cgroup's
/// room (v2 `memory.max` - `memory.current`, or v1's limit - usage) and
/// `/proc/meminfo`'s MemAvailable; `None` where neither can be read (then
/// no check is made).
pub fn available_memory() -> Option<u64> {
    let read = |p: &str| std::fs::read_to_string(p).ok();
    let num = |s: Option<String>| s.and_then(|s| s.trim().parse::<u64>().ok());
    let cgroup = match (
        num(read("/sys/fs/cgroup/memory.max")),
        num(read("/sys/fs/cgroup/memory.current")),
    ) {
        (Some(max), Some(cur)) => Some(max.saturating_sub(cur)),
        _ => match (
            num(read("/sys/fs/cgroup/memory/memory.limit_in_bytes")),
            num(read("/sys/fs/cgroup/memory/memory.usage_in_bytes")),
        ) {
            // v1 writes a huge number for "no limit".
            (Some(max), Some(cur)) if max < 1 << 60 => Some(max.saturating_sub(cur)),
            _ => None,
        },
    };
    let meminfo = read("/proc/meminfo").and_then(|m| {
        m.lines()
            .find_map(|l| l.strip_prefix("MemAvailable:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .map(|kb| kb.saturating_mul(1024))
    });
    match (cgroup, meminfo) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

fn gib(b: u64) -> String {
    format!("{:.1} GiB", b as f64 / (1u64 << 30) as f64)
}

/// Refuses a run whose `estimate` exceeds `available` bytes, naming the
/// figures, the largest term and what to change. `None`: nothing known,
/// nothing refused.
pub fn check(estimate: &MemoryEstimate, available: Option<u64>, shape: &RunShape) -> Result<()> {
    let Some(available) = available else {
        return Ok(());
    };
    let need = estimate.total();
    if need <= available {
        return Ok(());
    }
    let terms = [
        ("frames", estimate.frames),
        ("feature pyramids", estimate.pyramids),
        ("track features", estimate.track_features),
        ("encoder scratch", estimate.scratch),
        ("packed weights", estimate.weights),
    ];
    let (what, most) = terms.iter().max_by_key(|t| t.1).copied().unwrap_or(("", 0));
    Err(Error::Input(format!(
        "this run needs about {} of memory ({what} {} the largest: V={} T={} N={} at {}x{}), {} is available: \
         lower the model's resolution (--resolution model or a smaller HxW), stream the frames (--video) \
         instead of an in-memory video, or track fewer views, frames or points",
        gib(need),
        gib(most),
        shape.views,
        shape.frames,
        shape.points,
        shape.run.1,
        shape.run.0,
        gib(available)
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(run: (usize, usize)) -> RunShape {
        RunShape {
            views: 4,
            frames: 24,
            points: 256,
            frame: (384, 512),
            video_in_memory: true,
            run,
            threads: 2,
        }
    }

    #[test]
    fn the_estimate_grows_with_the_scene_and_refuses_what_does_not_fit() {
        let cfg = ModelConfig::mvtap_released();
        let small = estimate_learned(&cfg, 30 << 20, &shape((384, 512)));
        let big = estimate_learned(&cfg, 30 << 20, &shape((768, 1024)));
        assert!(big.pyramids > 3 * small.pyramids && big.total() > small.total());
        assert!(small.total() > small.weights);
        assert!(check(&small, Some(64 << 30), &shape((384, 512))).is_ok());
        assert!(check(&small, None, &shape((384, 512))).is_ok());
        let huge = shape((65536, 65536));
        let e = check(
            &estimate_learned(&cfg, 30 << 20, &huge),
            Some(64 << 30),
            &huge,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("GiB") && e.contains("--resolution"), "{e}");
        // Absurd sizes saturate instead of overflowing.
        let absurd = RunShape {
            views: usize::MAX,
            ..huge
        };
        assert_eq!(estimate_learned(&cfg, 0, &absurd).total(), u64::MAX);
    }

    #[test]
    fn available_memory_is_read_on_linux() {
        if cfg!(target_os = "linux") {
            let a = available_memory().expect("/proc/meminfo");
            assert!(a > 1 << 20, "{a}");
        }
    }
}
