//! `mvtap bench --stream-frames T`: the workload's views, size and points
//! over T frames read from PNG folders, to measure the peak memory of the
//! streaming path. The folders hold a short `mvtap synth` clip played
//! forwards and backwards (ping-pong) until T frames; the clip is dropped
//! before tracking, so what stays resident is the tracker's own state.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use mvtap::io::frames;
use mvtap::synth::SynthScene;
use mvtap::tracker::{NoObserver, PointTracker};
use mvtap::{FrameSource, Scene, TrackOptions};

/// Frame `k` of the ping-pong sequence over a clip of `n` frames.
pub(super) fn ping_pong(k: usize, n: usize) -> usize {
    if n <= 1 {
        return 0;
    }
    let p = k % (2 * n - 2);
    if p < n {
        p
    } else {
        2 * n - 2 - p
    }
}

/// Writes `dir/cam<v>/<k>.png` for k < `frames` from `clip` and returns
/// the per-frame clip index.
fn write_folders(clip: &SynthScene, frames: usize, dir: &Path) -> Result<Vec<usize>, String> {
    let p = &clip.params;
    let index: Vec<usize> = (0..frames).map(|k| ping_pong(k, p.frames)).collect();
    for v in 0..p.views {
        let d = dir.join(format!("cam{v}"));
        std::fs::create_dir_all(&d).map_err(|e| format!("creating {}: {e}", d.display()))?;
        for (k, &f) in index.iter().enumerate() {
            let path = d.join(format!("{k}.png"));
            image::RgbImage::from_raw(p.width as u32, p.height as u32, clip.frame(v, f).to_vec())
                .ok_or("frame buffer size")?
                .save(&path)
                .map_err(|e| format!("writing {}: {e}", path.display()))?;
        }
    }
    Ok(index)
}

/// Per-frame arrays `[V][T_clip][k]` re-indexed to `[V][T][k]`.
fn reindex(a: &[f32], views: usize, clip_frames: usize, index: &[usize], k: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(views * index.len() * k);
    for v in 0..views {
        for &f in index {
            out.extend_from_slice(&a[(v * clip_frames + f) * k..][..k]);
        }
    }
    out
}

/// Writes the folders (into `dir`, or a temporary folder removed after),
/// tracks them streamed and prints time and peak RSS.
pub fn run(
    tracker: &dyn PointTracker,
    clip: SynthScene,
    frames: usize,
    dir: Option<PathBuf>,
    options: &TrackOptions,
    peak_rss: fn() -> Option<u64>,
) -> Result<(), String> {
    let (keep, dir) = match dir {
        Some(d) => (true, d),
        None => (
            false,
            std::env::temp_dir().join(format!("mvtap_bench_stream_{}", std::process::id())),
        ),
    };
    let start = Instant::now();
    let index = write_folders(&clip, frames, &dir)?;
    let p = clip.params.clone();
    let scene = clip.scene();
    let (v, tc) = (p.views, p.frames);
    let intrinsics = scene
        .intrinsics
        .as_ref()
        .map(|k| reindex(k, v, tc, &index, 9));
    let extrinsics = scene
        .extrinsics
        .as_ref()
        .map(|e| reindex(e, v, tc, &index, 16));
    let queries = scene.queries.clone();
    drop(scene);
    drop(clip);
    eprintln!(
        "wrote {v} x {frames} PNG frames to {} in {:.1} s",
        dir.display(),
        start.elapsed().as_secs_f64()
    );
    let rss_before = peak_rss();
    // Reset the high-water mark (Linux: 5 > clear_refs) so the peak below
    // is the tracking's, not the clip generator's.
    let reset = std::fs::write("/proc/self/clear_refs", "5").is_ok();
    let source: Arc<dyn FrameSource> =
        Arc::new(frames::open(std::slice::from_ref(&dir), None).map_err(|e| e.to_string())?);
    let streamed =
        Scene::streamed(source, queries, intrinsics, extrinsics).map_err(|e| e.to_string())?;
    let start = Instant::now();
    let result = tracker
        .track(&streamed, options, &mut NoObserver)
        .map_err(|e| e.to_string());
    let seconds = start.elapsed().as_secs_f64();
    if !keep {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let tracks = result?;
    let mb = |b: Option<u64>| b.map_or("unknown".into(), |b| format!("{:.0} MB", b as f64 / 1e6));
    println!(
        "mvtap bench --stream-frames {frames}: {}, V={v} T={frames} {}x{} N={} iters={}, frames streamed from PNG folders",
        if tracker.name() == "weight-free" {
            "klt (no weights)"
        } else {
            "MV-TAP released config, formula weights"
        },
        p.height,
        p.width,
        tracks.points,
        options.iters
    );
    println!(
        "  tracked in {seconds:.1} s; peak RSS while tracking {} ({}); the video in memory would be {:.0} MB",
        mb(peak_rss()),
        if reset {
            "high-water mark reset before tracking".to_string()
        } else {
            format!("could not reset the high-water mark; it was {} before tracking", mb(rss_before))
        },
        (v * frames * p.height * p.width * 3) as f64 / 1e6
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::ping_pong;

    #[test]
    fn ping_pong_bounces() {
        let seq: Vec<usize> = (0..9).map(|k| ping_pong(k, 4)).collect();
        assert_eq!(seq, vec![0, 1, 2, 3, 2, 1, 0, 1, 2]);
    }
}
