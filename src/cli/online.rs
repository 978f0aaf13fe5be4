//! `mvtap track --online`: follows frame folders that are still being
//! written, or sources that ffmpeg reads (URLs, devices, pipes, video files
//! read once), and prints each frame's CSV rows as soon as the frame is
//! final.
//!
//! A frame counts once every view's folder has it; only names with an image
//! extension count (writers write `x.png.part` and rename it), taken in
//! natural name order. The stream ends when no new frame has arrived for
//! `--idle-timeout` seconds or at Ctrl-C; the last windows then run and
//! their frames are written. The tracking itself is the library's
//! [`mvtap::tracker::OnlineSession`].

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use clap::Args;
use mvtap::io::cameras::{read_cameras, CameraRequest};
use mvtap::io::frames::ffmpeg::LiveVideo;
use mvtap::io::frames::folder;
use mvtap::io::grid::grid_queries;
use mvtap::io::queries::{read_queries, QueryRequest};
use mvtap::track_files::{is_visible, CSV_HEADER};
use mvtap::tracker::{self, FinalFrame, FrameCameras, OnlineCameras, OnlineSetup};
use mvtap::TrackOptions;

use super::track::TrackArgs;

/// The flags of the online mode (flattened into `mvtap track`'s).
#[derive(Args, Debug, Clone)]
pub struct OnlineArgs {
    /// Track frames as they arrive — in the --video folders (still being
    /// written), or from sources ffmpeg reads (URLs, devices, pipes, video
    /// files read once) — and write each frame's CSV rows as soon as it is
    /// final (--output FILE.csv, or - for stdout). The learned models give
    /// the offline rows bit for bit; the weight-free tracker runs causally.
    #[arg(long, requires = "video")]
    pub online: bool,
    /// With --online and folders: end the stream after this many seconds
    /// without a new frame (an ffmpeg source ends with its stream).
    #[arg(long, default_value_t = 10.0, requires = "online")]
    pub idle_timeout: f64,
    /// With --online and ffmpeg sources: ffmpeg's input format (`-f`), for
    /// sources it cannot recognise by itself (e.g. `v4l2` for a camera).
    #[arg(long, value_name = "FORMAT", requires = "online")]
    pub ffmpeg_format: Option<String>,
}

/// Stands in for "not queried" before the stream's length is known (the
/// session treats a query frame past the end as the offline marker T).
const UNBOUNDED_FRAMES: usize = 1 << 24;

/// How often the folders are listed while waiting.
const POLL: Duration = Duration::from_millis(50);

pub fn run(args: &TrackArgs) -> Result<(), String> {
    let timeout = args.online.idle_timeout;
    if !(timeout.is_finite() && timeout > 0.0) {
        return Err(format!(
            "--idle-timeout must be a positive number of seconds, got {timeout}"
        ));
    }
    if args.inputs.backward || args.inputs.support_grid > 0 || args.inputs.lift {
        return Err("--online does not take --backward, --support-grid or --lift".into());
    }
    if args.out.overlay.is_some() {
        return Err("--online does not draw --overlay videos".into());
    }
    let to_stdout = args.output == Path::new("-");
    if !to_stdout && args.output.extension().and_then(|e| e.to_str()) != Some("csv") {
        return Err(format!(
            "--online writes CSV rows: --output must be a .csv file or - (stdout), got {}",
            args.output.display()
        ));
    }
    let threshold = args.out.threshold;
    if !threshold.is_finite() {
        return Err(format!(
            "--threshold must be a finite number, got {threshold}"
        ));
    }
    let mut feed = Feed::open(
        &args.frames.video,
        args.frames.views.as_deref(),
        args.online.ffmpeg_format.as_deref(),
    )?;
    let idle = Duration::from_secs_f64(timeout);
    // The first frame of every view fixes the size.
    let Some(first) = feed.next(0, idle)? else {
        return Err(match feed {
            Feed::Folders(_) => {
                format!("--online: no frame arrived in every view within {timeout} s")
            }
            Feed::Live { .. } => "--online: the ffmpeg source ended before its first frame".into(),
        });
    };
    let (height, width) = (first.height, first.width);
    let names = feed.names().to_vec();
    let views = names.len();
    let (queries, points) = queries(args, &names, height, width)?;
    let cameras = match &args.inputs.cameras {
        None => OnlineCameras::None,
        Some(path) => {
            let request = CameraRequest {
                views: &names,
                frame_files: &[],
                frames: 1,
                image_size: Some((width, height)),
            };
            let c = read_cameras(path, &request).map_err(|e| e.to_string())?;
            OnlineCameras::Fixed(FrameCameras {
                intrinsics: c.intrinsics,
                extrinsics: c.extrinsics,
                distortion: c.distortion,
            })
        }
    };
    let has_cameras = !matches!(cameras, OnlineCameras::None);
    let spec = super::track::spec(args, has_cameras)?;
    let tracker = tracker::open(&spec, has_cameras).map_err(|e| match &args.weights {
        Some(w) => format!("loading weights {}: {e}", w.display()),
        None => e.to_string(),
    })?;
    let options = TrackOptions {
        iters: args.iters,
        resolution: args.resolution,
        precision: args.precision,
    };
    super::note_precision(args.precision);
    let setup = OnlineSetup {
        views,
        height,
        width,
        points,
        queries,
        cameras,
    };
    let mut session = tracker
        .online(setup, &options)
        .map_err(|e| format!("--online: {e}"))?;
    // Ctrl-C ends the stream like the idle timeout: the frames so far are
    // finished and written (a second one ends the process; rows are
    // written whole either way).
    super::interrupt::end_streams_on_signal();
    let mut out: Box<dyn Write> = if to_stdout {
        Box::new(std::io::stdout().lock())
    } else {
        let f = std::fs::File::create(&args.output)
            .map_err(|e| format!("--output {}: {e}", args.output.display()))?;
        Box::new(std::io::BufWriter::new(f))
    };
    let write_err = |e: std::io::Error| format!("writing {}: {e}", args.output.display());
    writeln!(out, "{CSV_HEADER}").map_err(write_err)?;
    let mut frame = Some(first);
    let mut t = 0;
    loop {
        let f = match frame.take() {
            Some(f) => f,
            None => match feed.next(t, idle)? {
                Some(f) => f,
                None => break,
            },
        };
        if (f.height, f.width) != (height, width) {
            return Err(format!(
                "--online: frame {t} is {}x{}, the stream's first frame {width}x{height} ({})",
                f.width,
                f.height,
                f.path.display()
            ));
        }
        let refs: Vec<&[u8]> = f.views.iter().map(Vec::as_slice).collect();
        let finals = session
            .push(&refs, None)
            .map_err(|e| format!("--online: {}: {e}", f.path.display()))?;
        super::interrupt::writing(|| write_rows(&mut out, &finals, threshold))
            .map_err(write_err)?;
        t += 1;
    }
    let finals = session.finish().map_err(|e| format!("--online: {e}"))?;
    super::interrupt::writing(|| write_rows(&mut out, &finals, threshold)).map_err(write_err)?;
    out.flush().map_err(write_err)?;
    eprintln!("online: {t} frames of {views} views tracked");
    Ok(())
}

/// The queries of --queries or --grid, `[V][N][3]`, and N.
fn queries(
    args: &TrackArgs,
    names: &[String],
    height: usize,
    width: usize,
) -> Result<(Vec<f32>, usize), String> {
    if let Some(path) = &args.inputs.queries {
        let request = QueryRequest {
            views: names,
            frames: UNBOUNDED_FRAMES,
            width,
            height,
        };
        let q = read_queries(path, &request).map_err(|e| e.to_string())?;
        return Ok((q.queries, q.points));
    }
    match args.inputs.grid {
        Some(0) => Err("--grid must be at least 1".into()),
        Some(n) => {
            let q = grid_queries(n, names.len(), UNBOUNDED_FRAMES, 0, height, width)
                .map_err(|e| format!("--grid {n}: {e}"))?;
            let points = q.len() / (3 * names.len());
            Ok((q, points))
        }
        None => Err("--online needs --queries FILE or --grid N".into()),
    }
}

/// Appends each final frame's rows (the columns of the track CSV) and
/// flushes, so a reader sees a frame as soon as it is final.
fn write_rows(out: &mut dyn Write, finals: &[FinalFrame], threshold: f32) -> std::io::Result<()> {
    for f in finals {
        for v in 0..f.views {
            for p in 0..f.points {
                let i = v * f.points + p;
                let visible = is_visible(f.visibility[i], f.confidence[i], threshold);
                writeln!(
                    out,
                    "{v},{},{p},{},{},{},{},{}",
                    f.frame,
                    f.tracks[2 * i],
                    f.tracks[2 * i + 1],
                    u8::from(visible),
                    f.visibility[i],
                    f.confidence[i]
                )?;
            }
        }
    }
    out.flush()
}

/// One frame of every view, decoded.
struct Frame {
    views: Vec<Vec<u8>>,
    height: usize,
    width: usize,
    /// The first view's file (for messages).
    path: PathBuf,
}

/// Where the frames come from: folders being written, or ffmpeg sources.
enum Feed {
    Folders(Folders),
    Live {
        names: Vec<String>,
        sources: Vec<LiveVideo>,
    },
}

impl Feed {
    /// Folders when every --video path is a folder, ffmpeg sources when
    /// none is.
    fn open(
        paths: &[PathBuf],
        select: Option<&[String]>,
        format: Option<&str>,
    ) -> Result<Self, String> {
        let folders = paths.iter().filter(|p| p.is_dir()).count();
        if folders == paths.len() {
            return Folders::new(paths, select).map(Feed::Folders);
        }
        if folders > 0 {
            return Err(
                "--online: --video takes either frame folders or ffmpeg sources, not both".into(),
            );
        }
        let mut names = live_names(paths);
        let mut chosen: Vec<&PathBuf> = paths.iter().collect();
        if let Some(select) = select {
            let mut keep = Vec::new();
            for s in select {
                let i = names.iter().position(|n| n == s).ok_or_else(|| {
                    format!(
                        "--views: no source named {s} (there are: {})",
                        names.join(", ")
                    )
                })?;
                keep.push(i);
            }
            chosen = keep.iter().map(|&i| &paths[i]).collect();
            names = keep.iter().map(|&i| names[i].clone()).collect();
        }
        let sources = chosen
            .iter()
            .map(|p| {
                let source = p.to_string_lossy();
                LiveVideo::open(&source, format).map_err(|e| format!("--video {source}: {e}"))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let size = sources[0].size();
        if let Some(other) = sources.iter().find(|s| s.size() != size) {
            return Err(format!(
                "--online: {} is {}x{}, {} is {}x{}: every view must have one size",
                other.source(),
                other.size().1,
                other.size().0,
                sources[0].source(),
                size.1,
                size.0
            ));
        }
        Ok(Feed::Live { names, sources })
    }

    fn names(&self) -> &[String] {
        match self {
            Feed::Folders(f) => &f.names,
            Feed::Live { names, .. } => names,
        }
    }

    /// Frame `t` of every view (the next one), or `None` once the stream
    /// has ended (folders: nothing new for `idle`, or Ctrl-C).
    fn next(&mut self, t: usize, idle: Duration) -> Result<Option<Frame>, String> {
        match self {
            Feed::Folders(f) => {
                if f.wait_for(t, idle)? {
                    f.read(t).map(Some)
                } else {
                    Ok(None)
                }
            }
            Feed::Live { sources, .. } => {
                let (height, width) = sources[0].size();
                let mut views = Vec::with_capacity(sources.len());
                for s in sources.iter_mut() {
                    let mut buf = vec![0u8; height * width * 3];
                    if !s
                        .next_frame(&mut buf)
                        .map_err(|e| format!("--video {}: frame {t}: {e}", s.source()))?
                    {
                        // One view ended: the stream has (a frame only
                        // some views have is not a frame of the rig).
                        return Ok(None);
                    }
                    views.push(buf);
                }
                Ok(Some(Frame {
                    views,
                    height,
                    width,
                    path: PathBuf::from(sources[0].source()),
                }))
            }
        }
    }
}

/// View names of ffmpeg sources: each source's last path segment without
/// its extension (`rtsp://host/cam0` -> `cam0`, `/data/left.mp4` ->
/// `left`), or `view_0`, `view_1`, ... when those are empty or repeat.
fn live_names(paths: &[PathBuf]) -> Vec<String> {
    let names: Vec<String> = paths
        .iter()
        .map(|p| {
            let s = p.to_string_lossy();
            let last = s.rsplit(['/', '\\']).next().unwrap_or("");
            let stem = last.split(['?', '#']).next().unwrap_or("");
            match stem.rsplit_once('.') {
                Some((base, _)) if !base.is_empty() => base.to_string(),
                _ => stem.to_string(),
            }
        })
        .collect();
    let unique = names
        .iter()
        .enumerate()
        .all(|(i, n)| !n.is_empty() && !names[..i].contains(n));
    if unique {
        names
    } else {
        (0..paths.len()).map(|i| format!("view_{i}")).collect()
    }
}

/// The views' folders and the image files seen in each so far.
struct Folders {
    names: Vec<String>,
    dirs: Vec<PathBuf>,
    files: Vec<Vec<PathBuf>>,
}

impl Folders {
    /// One folder per --video path, or the subfolders of a single one.
    fn new(paths: &[PathBuf], select: Option<&[String]>) -> Result<Self, String> {
        let mut dirs: Vec<PathBuf> = match paths {
            [one] if subfolders(one)?.is_empty() => vec![one.clone()],
            [one] => subfolders(one)?,
            many => many.to_vec(),
        };
        for d in &dirs {
            if !d.is_dir() {
                return Err(format!(
                    "--online follows frame folders: {} is not a folder",
                    d.display()
                ));
            }
        }
        let name = |d: &PathBuf| {
            d.file_name().map_or_else(
                || d.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            )
        };
        if let Some(select) = select {
            let mut chosen = Vec::new();
            for s in select {
                let d = dirs.iter().find(|d| name(d) == *s).ok_or_else(|| {
                    format!(
                        "--views: no view folder named {s} (there are: {})",
                        dirs.iter().map(name).collect::<Vec<_>>().join(", ")
                    )
                })?;
                chosen.push(d.clone());
            }
            dirs = chosen;
        }
        Ok(Self {
            names: dirs.iter().map(name).collect(),
            files: vec![Vec::new(); dirs.len()],
            dirs,
        })
    }

    /// Lists the folders again (image names only, natural order).
    fn refresh(&mut self) -> Result<(), String> {
        for (dir, files) in self.dirs.iter().zip(&mut self.files) {
            *files = folder::sorted_entries(dir)
                .map_err(|e| e.to_string())?
                .into_iter()
                .filter(|p| folder::is_image(p) && p.is_file())
                .collect();
        }
        Ok(())
    }

    /// Waits until every view has frame `t`; false after `idle` without it.
    fn wait_for(&mut self, t: usize, idle: Duration) -> Result<bool, String> {
        let start = Instant::now();
        loop {
            if self.files.iter().all(|f| f.len() > t) {
                return Ok(true);
            }
            self.refresh()?;
            if self.files.iter().all(|f| f.len() > t) {
                return Ok(true);
            }
            if start.elapsed() >= idle || super::interrupt::requested() {
                return Ok(false);
            }
            std::thread::sleep(POLL);
        }
    }

    /// Decodes frame `t` of every view.
    fn read(&self, t: usize) -> Result<Frame, String> {
        let mut views = Vec::with_capacity(self.dirs.len());
        let mut size = None;
        for files in &self.files {
            let path = &files[t];
            let img = image::open(path)
                .map_err(|e| format!("--online: reading {}: {e}", path.display()))?
                .to_rgb8();
            let s = (img.height() as usize, img.width() as usize);
            if *size.get_or_insert(s) != s {
                return Err(format!(
                    "--online: frame {t} has different sizes across views ({} is {}x{})",
                    path.display(),
                    s.1,
                    s.0
                ));
            }
            views.push(img.into_raw());
        }
        let (height, width) = size.unwrap_or((0, 0));
        Ok(Frame {
            views,
            height,
            width,
            path: self.files[0][t].clone(),
        })
    }
}

/// The subfolders of `dir`, natural order.
fn subfolders(dir: &Path) -> Result<Vec<PathBuf>, String> {
    if !dir.is_dir() {
        return Ok(Vec::new());
    }
    Ok(folder::sorted_entries(dir)
        .map_err(|e| format!("--video: {e}"))?
        .into_iter()
        .filter(|p| p.is_dir())
        .collect())
}
