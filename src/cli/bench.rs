//! `mvtap bench`: per-stage wall time of the released MV-TAP configuration
//! with formula weights on a fixed synthetic workload.

use std::collections::BTreeMap;
use std::time::Instant;

use clap::Args;
use mvtap::config::ModelConfig;
use mvtap::eval::Agreement;
use mvtap::synth::{generate, SynthParams, SynthScene};
use mvtap::weights::formula::formula_store;
use mvtap::Observer;
use mvtap::{Precision, Resolution, TrackOptions, Tracker};

/// The fixed workloads of the speed goals.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Workload {
    /// 2 views, 16 frames, 192x256, 64 points.
    W1,
    /// 4 views, 24 frames, 384x512, 300 points.
    W2,
}

#[derive(Args)]
pub struct BenchArgs {
    /// Which workload (its sizes; the flags below override them).
    #[arg(long, value_enum, default_value = "w1")]
    pub workload: Workload,
    #[arg(long)]
    pub views: Option<usize>,
    #[arg(long)]
    pub frames: Option<usize>,
    /// Frame size HxW (run natively).
    #[arg(long)]
    pub size: Option<String>,
    #[arg(long)]
    pub points: Option<usize>,
    #[arg(long, default_value_t = 4)]
    pub iters: usize,
    /// exact (f32) or fast (bf16 matrix units with f32 accumulation).
    #[arg(long, default_value = "exact")]
    pub precision: Precision,
    /// Timed repetitions (after one warm-up run); the fastest is reported.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Also track this many `mvtap synth` scenes (seeds 1..=N, the
    /// workload's sizes) in both precisions and print how far the fast mode
    /// lands from the exact one.
    #[arg(long, default_value_t = 0)]
    pub accuracy_scenes: u64,
    /// Instead of timing stages, track this many frames streamed from PNG
    /// folders (a --frames-long synthetic clip played back and forth) and
    /// print the peak RSS: the memory of the streaming path.
    #[arg(long)]
    pub stream_frames: Option<usize>,
    /// Where --stream-frames writes its folders (kept) [default: a
    /// temporary folder, removed after].
    #[arg(long, requires = "stream_frames")]
    pub stream_dir: Option<std::path::PathBuf>,
    /// With --stream-frames: track with the weight-free tracker (what
    /// `mvtap track` runs without weights: KLT, triangulation, occlusion
    /// model) instead of MV-TAP.
    #[arg(long, requires = "stream_frames")]
    pub stream_klt: bool,
    /// Track N clips (synthetic, seeds 1..=N, the workload's sizes)
    /// through one loaded tracker and print the peak RSS after clip 10 and
    /// after clip N.
    #[arg(long)]
    pub soak: Option<usize>,
    /// Instead of timing stages, push frames one at a time into an online
    /// session and print the latency to final, the compute per frame and
    /// the peak RSS at each count of --online-frames.
    #[arg(long, conflicts_with = "stream_frames")]
    pub online: bool,
    /// With --online: the frame counts at which the peak RSS is printed
    /// (the last is the stream's length).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "100,2000",
        requires = "online"
    )]
    pub online_frames: Vec<usize>,
    /// Load the model from this weight file (a packed file from `mvtap
    /// convert --pack`, safetensors or a checkpoint) instead of generating
    /// the formula weights; the start-up line then times the real load.
    #[arg(long)]
    pub weights: Option<std::path::PathBuf>,
    /// Write the formula weights of the released configuration to this
    /// file as a prepacked file (what `mvtap convert --pack` writes) and
    /// stop; for timing `--weights` loads.
    #[arg(long, conflicts_with = "weights")]
    pub write_packed: Option<std::path::PathBuf>,
    /// Write the formula weights of the released configuration to this
    /// file as plain f32 safetensors and stop.
    #[arg(long, conflicts_with = "weights")]
    pub write_plain: Option<std::path::PathBuf>,
}

/// `--write-packed` / `--write-plain`: the released configuration's formula
/// weights as a file.
fn write_formula_file(
    cfg: &ModelConfig,
    path: &std::path::Path,
    packed: bool,
) -> Result<(), String> {
    let store = formula_store(cfg).map_err(|e| e.to_string())?;
    if packed {
        let s = mvtap::checkpoint::write_packed_store(&store, cfg, "formula weights", 0, path)
            .map_err(|e| e.to_string())?;
        println!(
            "wrote {}: {} packed matrices, {} plain tensors, {:.1} MB",
            path.display(),
            s.packed,
            s.plain,
            s.bytes as f64 / 1e6
        );
        return Ok(());
    }
    let owned: Vec<(String, Vec<usize>, Vec<u8>)> = store
        .names()
        .filter_map(|n| {
            let t = store.get(n)?;
            let bytes = t.data().iter().flat_map(|v| v.to_le_bytes()).collect();
            Some((n.to_string(), t.shape().to_vec(), bytes))
        })
        .collect();
    let tensors: Vec<mvtap::io::safetensors::Outgoing<'_>> = owned
        .iter()
        .map(|(n, shape, b)| {
            (
                n.as_str(),
                mvtap::io::safetensors::DType::F32,
                shape.clone(),
                &b[..],
            )
        })
        .collect();
    let json = serde_json::to_string(cfg).map_err(|e| e.to_string())?;
    let meta = std::collections::HashMap::from([("config".to_string(), json)]);
    mvtap::io::safetensors::write_file(path, &tensors, meta).map_err(|e| e.to_string())?;
    println!("wrote {}: {} tensors", path.display(), tensors.len());
    Ok(())
}

/// Notes when the first window of a run is done.
struct FirstWindow {
    start: Instant,
    at: Option<f64>,
}

impl Observer for FirstWindow {
    fn progress(&mut self, event: mvtap::tracker::Progress) {
        if let (mvtap::tracker::Progress::WindowDone { .. }, None) = (event, self.at) {
            self.at = Some(self.start.elapsed().as_secs_f64());
        }
    }
}

/// A `kB` field of /proc/self/status (`VmRSS`, `VmHWM`, `RssAnon`,
/// `RssFile`), in bytes.
pub(super) fn status_bytes(field: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status
        .lines()
        .find(|l| l.strip_prefix(field).is_some_and(|r| r.starts_with(':')))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[derive(Default)]
struct Timings {
    seconds: BTreeMap<&'static str, f64>,
    flops: BTreeMap<&'static str, f64>,
}

impl Observer for Timings {
    fn timing(&mut self, stage: &'static str, seconds: f64) {
        *self.seconds.entry(stage).or_default() += seconds;
    }
    fn work(&mut self, stage: &'static str, flops: f64) {
        *self.flops.entry(stage).or_default() += flops;
    }
}

/// Peak resident memory of this process so far (VmHWM), in bytes.
fn peak_rss() -> Option<u64> {
    status_bytes("VmHWM")
}

/// CPU time this process has used so far (user + system, all threads), in
/// seconds. On a machine shared with other work the wall time grows with
/// their load; this does not (much), so the two together tell them apart.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are the
    // 14th and 15th fields of the line, in USER_HZ ticks (100 per second on
    // Linux, fixed by its user-space ABI).
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(ticks as f64 / 100.0)
}

pub fn run(args: BenchArgs) -> Result<(), String> {
    let (dv, dt, ds, dn) = match args.workload {
        Workload::W1 => (2, 16, "192x256", 64),
        Workload::W2 => (4, 24, "384x512", 300),
    };
    let views = args.views.unwrap_or(dv);
    let frames = args.frames.unwrap_or(dt);
    let points = args.points.unwrap_or(dn);
    let size = args.size.clone().unwrap_or_else(|| ds.to_string());
    let (h, w) = size
        .split_once('x')
        .and_then(|(h, w)| Some((h.parse::<usize>().ok()?, w.parse::<usize>().ok()?)))
        .ok_or_else(|| format!("--size `{size}` is not HxW"))?;
    let threads = rayon::current_num_threads();
    let peak = kernels::simd::peak::peak_gflops(threads);
    // The fast mode's figures also against its own unit's ceiling.
    let bf16_peak = match (args.precision, kernels::gemm::fast_unit_kind()) {
        (Precision::Fast, Some(unit)) => {
            Some((unit, kernels::gemm::bf16_peak_gflops(unit, threads)))
        }
        _ => None,
    };
    let synth = synthetic_scene(1, (views, frames, h, w, points))?;
    let opts = TrackOptions {
        iters: args.iters,
        resolution: Resolution::Native,
        precision: args.precision,
    };
    if let (Some(stream_frames), true) = (args.stream_frames, args.stream_klt) {
        // What `mvtap track` runs without weights: KLT, triangulated, with
        // the occlusion model (the scene has cameras).
        let klt = mvtap::tracker::WeightFree::default();
        let dir = args.stream_dir.clone();
        return super::bench_stream::run(&klt, synth, stream_frames, dir, &opts, peak_rss);
    }
    let cfg = ModelConfig::mvtap_released();
    if let Some(path) = &args.write_packed {
        return write_formula_file(&cfg, path, true);
    }
    if let Some(path) = &args.write_plain {
        return write_formula_file(&cfg, path, false);
    }
    let load_start = Instant::now();
    // The store goes once the model is built: the model keeps packed copies
    // of the matrices and views of the small tensors, as it does when
    // `Tracker::from_file` loads a checkpoint.
    let (tracker, source) = match &args.weights {
        Some(path) => {
            let store = mvtap::checkpoint::load_any(path).map_err(|e| e.to_string())?;
            let kind = if store.packed_info().is_some() {
                "packed file"
            } else {
                "plain weights, packed at load"
            };
            let t = Tracker::new(&store).map_err(|e| e.to_string())?;
            (t, format!("{} ({kind})", path.display()))
        }
        None => (
            Tracker::new(&formula_store(&cfg).map_err(|e| e.to_string())?)
                .map_err(|e| e.to_string())?,
            "formula weights (generated, then packed)".to_string(),
        ),
    };
    let load_s = load_start.elapsed().as_secs_f64();
    super::note_precision(args.precision);
    if args.online {
        return super::bench_online::run(
            &tracker,
            synth,
            &args.online_frames,
            &opts,
            peak_rss,
            cpu_seconds,
        );
    }
    if let Some(clips) = args.soak {
        let clip = |seed| synthetic_scene(seed, (views, frames, h, w, points));
        return super::bench_soak::run(&tracker, clips, &opts, clip, peak_rss);
    }
    if let Some(stream_frames) = args.stream_frames {
        let dir = args.stream_dir.clone();
        return super::bench_stream::run(&tracker, synth, stream_frames, dir, &opts, peak_rss);
    }
    let scene = synth.scene();
    // The cold run: first use of every buffer (and of the weights' pages).
    let mut first = FirstWindow {
        start: load_start,
        at: None,
    };
    let cold_start = Instant::now();
    tracker
        .track_with_observer(&scene, &opts, &mut first)
        .map_err(|e| e.to_string())?;
    let cold_s = cold_start.elapsed().as_secs_f64();
    let mut best: Option<(f64, Option<f64>, Timings)> = None;
    let mut digest = None;
    for _ in 0..args.repeat.max(1) {
        let mut t = Timings::default();
        let (start, cpu0) = (Instant::now(), cpu_seconds());
        let tracks = tracker
            .track_with_observer(&scene, &opts, &mut t)
            .map_err(|e| e.to_string())?;
        let total = start.elapsed().as_secs_f64();
        digest = Some(output_digest(&tracks));
        let cpu = cpu_seconds().zip(cpu0).map(|(b, a)| b - a);
        if best.as_ref().is_none_or(|(b, _, _)| total < *b) {
            best = Some((total, cpu, t));
        }
    }
    let (total, cpu, t) = best.expect("at least one run");
    println!(
        "mvtap bench {:?}: MV-TAP released config, formula weights, V={views} T={frames} {h}x{w} N={points} iters={} ({threads} threads, simd {}, precision {}{})",
        args.workload,
        args.iters,
        kernels::simd::active().name(),
        args.precision.name(),
        match (args.precision, mvtap::fast_unit()) {
            (Precision::Fast, Some(unit)) => format!(" on {unit}"),
            (Precision::Fast, None) => " (no bf16 unit: ran exact)".to_string(),
            _ => String::new(),
        }
    );
    println!("  measured fp32 FMA peak: {peak:.0} GFLOP/s ({threads} threads)");
    if let Some((unit, bf16)) = bf16_peak {
        println!(
            "  measured bf16 peak: {bf16:.0} GFLOP/s on {} ({threads} threads)",
            unit.name()
        );
    }
    let of_bf16 = |rate: Option<f64>| match (bf16_peak, rate) {
        (None, _) => String::new(),
        (Some((_, p)), Some(r)) => format!(" {:>8}", format!("{:.0}%", 100.0 * r / p)),
        (Some(_), None) => format!(" {:>8}", "-"),
    };
    println!(
        "  {:<12} {:>9} {:>6} {:>11} {:>8}{}",
        "stage",
        "seconds",
        "share",
        "GFLOP/s",
        "of peak",
        if bf16_peak.is_some() { "  of bf16" } else { "" }
    );
    let mut all_flops = 0.0;
    for stage in ["encoder", "correlation", "camera", "refiner"] {
        let s = t.seconds.get(stage).copied().unwrap_or(0.0);
        let f = t.flops.get(stage).copied().unwrap_or(0.0);
        all_flops += f;
        let r = (f > 0.0 && s > 0.0).then(|| f / s / 1e9);
        let (rate, frac) = match r {
            Some(r) => (format!("{r:.1}"), format!("{:.0}%", 100.0 * r / peak)),
            None => ("-".into(), "-".into()),
        };
        println!(
            "  {stage:<12} {s:>9.3} {:>5.1}% {rate:>11} {frac:>8}{}",
            100.0 * s / total,
            of_bf16(r)
        );
    }
    let rate = all_flops / total / 1e9;
    println!(
        "  {:<12} {total:>9.3} {:>6} {rate:>11.1} {:>7.0}%{}",
        "total",
        "",
        100.0 * rate / peak,
        of_bf16(Some(rate))
    );
    // FLOPs are the direct algorithms' (a Winograd convolution counts as the
    // direct one it replaces), so rates compare across versions and with
    // PyTorch; the floor is that work at the probe's peak.
    println!(
        "  work {:.0} GFLOP (direct-algorithm count; the exact mode's Winograd convolutions do fewer): {:.2} s at the measured peak",
        all_flops / 1e9,
        all_flops / 1e9 / peak
    );
    if let Some(cpu) = cpu {
        println!(
            "  CPU time {cpu:.2} s over all threads ({:.2} s per thread; well below the wall time means other processes had the cores)",
            cpu / threads as f64
        );
    }
    if let Some(d) = digest {
        println!("  output digest {d:016x} (FNV-1a of the tracks, visibility and confidence bits: equal digests, identical results)");
    }
    let mb = |b: Option<u64>| b.map_or("unknown".into(), |b| format!("{:.0} MB", b as f64 / 1e6));
    println!(
        "  peak RSS {} (now {}: {} anonymous, {} file-backed, shared with other processes mapping the file); packed weight copies on the heap {:.1} MB",
        mb(peak_rss()),
        mb(status_bytes("VmRSS")),
        mb(status_bytes("RssAnon")),
        mb(status_bytes("RssFile")),
        tracker.packed_bytes() as f64 / 1e6
    );
    println!(
        "  start-up: weights {source} loaded in {:.1} ms; load to first window {}; cold run {cold_s:.3} s (best warm run {total:.3} s)",
        1e3 * load_s,
        first
            .at
            .map_or("-".into(), |t| format!("{:.3} s", t)),
    );
    if args.accuracy_scenes > 0 {
        let sizes = (views, frames, h, w, points);
        accuracy(&tracker, sizes, args.iters, args.accuracy_scenes)?;
    }
    Ok(())
}

/// FNV-1a (64-bit) of the bits of every output value, in order: a short
/// fingerprint for checking that a change leaves the results bit-identical.
fn output_digest(t: &mvtap::Tracks) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for x in t.tracks.iter().chain(&t.visibility).chain(&t.confidence) {
        for b in x.to_bits().to_le_bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// Fast against exact on `scenes` synthetic scenes of the given sizes.
fn accuracy(tracker: &Tracker, sizes: Sizes, iters: usize, scenes: u64) -> Result<(), String> {
    println!(
        "  fast ({}) vs exact on {scenes} `mvtap synth` scenes (seeds 1..={scenes}):",
        mvtap::fast_unit().unwrap_or("no bf16 unit: exact")
    );
    let (mut worst_median, mut worst_p95, mut worst_same) = (0f64, 0f64, 1f64);
    for seed in 1..=scenes {
        let synth = synthetic_scene(seed, sizes)?;
        let scene = synth.scene();
        let run = |precision| {
            let options = TrackOptions {
                iters,
                resolution: Resolution::Native,
                precision,
            };
            tracker.track(&scene, &options).map_err(|e| e.to_string())
        };
        let (exact, fast) = (run(Precision::Exact)?, run(Precision::Fast)?);
        let a = Agreement::between(&exact, &fast).ok_or("tracks of different shapes")?;
        println!("    seed {seed}: {a}");
        worst_median = worst_median.max(a.median_px);
        worst_p95 = worst_p95.max(a.p95_px);
        worst_same = worst_same.min(a.same_visible);
    }
    println!(
        "    worst: median {worst_median:.4} px, p95 {worst_p95:.4} px, same visible decision {:.2}%",
        100.0 * worst_same
    );
    Ok(())
}

/// Views, frames, height, width, points.
type Sizes = (usize, usize, usize, usize, usize);

/// A workload scene: `mvtap synth`'s generator (the timed scene is seed 1).
fn synthetic_scene(
    seed: u64,
    (views, frames, height, width, points): Sizes,
) -> Result<SynthScene, String> {
    generate(&SynthParams {
        seed,
        views,
        frames,
        height,
        width,
        points,
        ..SynthParams::default()
    })
    .map_err(|e| format!("synth seed {seed}: {e}"))
}
