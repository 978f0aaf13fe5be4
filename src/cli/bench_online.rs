//! `mvtap bench --online`: the workload's rig pushed frame by frame into an
//! online session (MV-TAP released configuration, formula weights): the
//! latency from a frame's push to its being final, the compute per frame,
//! and the peak RSS after each checkpoint (default 100 and 2,000 frames),
//! which stays flat because a session holds one window's frames.
//!
//! Frames are a short synthetic clip played forwards and backwards
//! (ping-pong), generated once and held, so what grows, if anything, is the
//! session.

use std::time::Instant;

use mvtap::synth::SynthScene;
use mvtap::tracker::{FrameCameras, OnlineCameras, OnlineSetup, PointTracker};
use mvtap::TrackOptions;

use super::bench_stream::ping_pong;

/// Resident memory of this process now (VmRSS), in bytes: unlike the
/// peak it also shows memory given back.
fn rss_now() -> Option<u64> {
    super::bench::status_bytes("VmRSS")
}

/// Percentile `q` (0..=1) of sorted values (nearest rank).
fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Pushes frames up to the last of `checkpoints` and prints the figures.
pub fn run(
    tracker: &dyn PointTracker,
    clip: SynthScene,
    checkpoints: &[usize],
    options: &TrackOptions,
    peak_rss: fn() -> Option<u64>,
    cpu_seconds: fn() -> Option<f64>,
) -> Result<(), String> {
    let mut checkpoints = checkpoints.to_vec();
    checkpoints.sort_unstable();
    checkpoints.dedup();
    let Some(&total) = checkpoints.last() else {
        return Err("--online-frames needs at least one frame count".into());
    };
    if checkpoints[0] == 0 {
        return Err("--online-frames: counts must be at least 1".into());
    }
    let p = clip.params.clone();
    let scene = clip.scene();
    let (v, tc, n) = (p.views, p.frames, scene.points);
    // The queries on frame 0 of the clip (the generator's), every point.
    let mut queries = scene.queries.clone();
    for q in queries.chunks_exact_mut(3) {
        q[0] = 0.0;
    }
    let (k, e) = (
        scene.intrinsics.as_ref().ok_or("the clip has no cameras")?,
        scene.extrinsics.as_ref().ok_or("the clip has no cameras")?,
    );
    let fixed = FrameCameras {
        intrinsics: (0..v)
            .flat_map(|i| k[i * tc * 9..i * tc * 9 + 9].to_vec())
            .collect(),
        extrinsics: (0..v)
            .flat_map(|i| e[i * tc * 16..i * tc * 16 + 16].to_vec())
            .collect(),
        distortion: None,
    };
    let setup = OnlineSetup {
        views: v,
        height: p.height,
        width: p.width,
        points: n,
        queries,
        cameras: OnlineCameras::Fixed(fixed),
    };
    let mut session = tracker.online(setup, options).map_err(|e| e.to_string())?;
    println!(
        "mvtap bench --online: MV-TAP released config, formula weights, V={v} {}x{} N={n} iters={}, precision {} ({} threads), frames pushed one at a time",
        p.height,
        p.width,
        options.iters,
        options.precision.name(),
        rayon::current_num_threads()
    );
    let mb = |b: Option<u64>| b.map_or("unknown".into(), |b| format!("{:.1} MB", b as f64 / 1e6));
    println!(
        "  before the first push: peak RSS {}, RSS {}",
        mb(peak_rss()),
        mb(rss_now())
    );
    // Push time of every frame, and its latency once final.
    let mut pushed_at = Vec::with_capacity(total);
    let mut latency = Vec::with_capacity(total);
    let mut push_seconds = 0.0;
    let (start, cpu0) = (Instant::now(), cpu_seconds());
    let mut next_checkpoint = 0;
    let mut rss_at = Vec::new();
    for t in 0..total {
        let f = ping_pong(t, tc);
        let frames: Vec<&[u8]> = (0..v).map(|view| clip.frame(view, f)).collect();
        let t0 = Instant::now();
        pushed_at.push(t0);
        let finals = session.push(&frames, None).map_err(|e| e.to_string())?;
        let done = Instant::now();
        push_seconds += (done - t0).as_secs_f64();
        for fr in finals {
            latency.push((done - pushed_at[fr.frame]).as_secs_f64());
        }
        if t + 1 == checkpoints[next_checkpoint] {
            println!(
                "  after {:>5} frames: peak RSS {}, RSS {}, {:.1} s",
                t + 1,
                mb(peak_rss()),
                mb(rss_now()),
                start.elapsed().as_secs_f64()
            );
            rss_at.push(peak_rss());
            next_checkpoint += 1;
        }
    }
    let t0 = Instant::now();
    let rest = session.finish().map_err(|e| e.to_string())?;
    let finish_seconds = t0.elapsed().as_secs_f64();
    let wall = start.elapsed().as_secs_f64();
    let cpu = cpu_seconds().zip(cpu0).map(|(b, a)| b - a);
    latency.sort_by(f64::total_cmp);
    println!(
        "  latency push -> final over {} frames (the rest, {}, final at finish in {finish_seconds:.2} s): median {:.3} s, p95 {:.3} s, max {:.3} s",
        latency.len(),
        rest.len(),
        percentile(&latency, 0.5),
        percentile(&latency, 0.95),
        latency.last().copied().unwrap_or(f64::NAN)
    );
    println!(
        "  compute per frame: {:.3} s wall in push (whole run {wall:.1} s for {total} frames){}",
        push_seconds / total as f64,
        cpu.map_or(String::new(), |c| format!(
            ", {:.3} CPU s per frame over all threads",
            c / total as f64
        ))
    );
    if let (Some(Some(a)), Some(Some(b))) = (rss_at.first(), rss_at.last()) {
        println!(
            "  peak RSS after {} frames vs after {}: {:+.2}%",
            checkpoints[0],
            total,
            100.0 * (*b as f64 - *a as f64) / *a as f64
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{percentile, ping_pong};

    #[test]
    fn ping_pong_bounces_and_percentiles_pick_ranks() {
        let seq: Vec<usize> = (0..9).map(|k| ping_pong(k, 4)).collect();
        assert_eq!(seq, vec![0, 1, 2, 3, 2, 1, 0, 1, 2]);
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(percentile(&v, 0.5), 3.0);
        assert_eq!(percentile(&v, 1.0), 5.0);
        assert_eq!(percentile(&v, 0.0), 1.0);
    }
}
