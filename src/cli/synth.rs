//! `mvtap synth`: write a synthetic multi-view scene with ground truth.

use std::path::{Path, PathBuf};

use mvtap::eval::quality::heldout_params;
use mvtap::synth::{generate, QueryMode, SynthParams, SynthScene};

/// Arguments of `mvtap synth`.
#[derive(clap::Args, Debug)]
pub struct SynthArgs {
    /// Seed of every random draw; the same arguments give byte-identical files.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of cameras.
    #[arg(long, default_value_t = 4)]
    pub views: usize,
    /// Number of frames.
    #[arg(long, default_value_t = 24)]
    pub frames: usize,
    /// Image size as HxW, e.g. 256x256.
    #[arg(long, default_value = "256x256")]
    pub size: String,
    /// Number of ground-truth points.
    #[arg(long, default_value_t = 256)]
    pub points: usize,
    /// Output npz; the scene's parameters go beside it as JSON (same stem).
    #[arg(long)]
    pub output: PathBuf,
    /// Also write every frame as PNG: DIR/view_VV/frame_TTTTT.png.
    #[arg(long)]
    pub frames_dir: Option<PathBuf>,
    /// Write a preview PNG: one row per view, four frames across, with the
    /// first 64 visible points drawn (one colour per point in every view).
    #[arg(long)]
    pub preview: Option<PathBuf>,
    /// Object count range as MIN-MAX.
    #[arg(long, default_value = "3-10")]
    pub objects: String,
    /// Angle between consecutive views in degrees, seen from the scene
    /// centre, as MIN-MAX (e.g. 25-110 for a rig around the scene);
    /// default 10-45.
    #[arg(long)]
    pub view_spacing: Option<String>,
    /// Camera elevation above the ground plane in degrees, as MIN-MAX;
    /// default 15-65.
    #[arg(long)]
    pub elevation: Option<String>,
    /// Multiplier of every object's spin over the clip (1: 0.3-3 radians;
    /// 0: no object turns).
    #[arg(long, default_value_t = 1.0)]
    pub spin_scale: f64,
    /// Let cameras orbit slowly about the vertical during the clip.
    #[arg(long)]
    pub moving_cameras: bool,
    /// Query frame per view: the first visible frame or a random visible one.
    #[arg(long, value_enum, default_value_t = QueryArg::First)]
    pub query_mode: QueryArg,
    /// Supersampling factor S (S x S samples per pixel).
    #[arg(long, default_value_t = 3)]
    pub supersample: usize,
    /// Sensor noise: standard deviation in grey levels at mid-grey (read
    /// plus shot noise, deterministic from the seed); 0: none.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// Objects cast shadows from the sun.
    #[arg(long)]
    pub shadows: bool,
    /// Strength in [0, 1] of each camera's own colour response (gain,
    /// white balance, vignetting, tone curve, exposure jitter); 0: none.
    #[arg(long, default_value_t = 0.0)]
    pub camera_response: f64,
    /// Share in [0, 1] of the surfaces (ground, objects) with a
    /// photograph-like texture: smooth regions, no fine grain; 0: none.
    #[arg(long, default_value_t = 0.0)]
    pub flat_textures: f64,
    /// Generator configuration: `default` (the flags above) or `heldout`
    /// (the held-out set of `mvtap quality --set heldout`; only --seed,
    /// --noise, --shadows, --camera-response, --flat-textures and the outputs
    /// are read).
    #[arg(long, value_enum, default_value_t = PresetArg::Default)]
    pub preset: PresetArg,
}

/// `--preset` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum PresetArg {
    Default,
    Heldout,
}

/// `--query-mode` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum QueryArg {
    First,
    Random,
}

fn parse_pair(text: &str, sep: char, what: &str) -> Result<(usize, usize), String> {
    let parse = |s: &str| s.trim().parse::<usize>().ok();
    match text.split_once(sep) {
        Some((a, b)) => match (parse(a), parse(b)) {
            (Some(a), Some(b)) => Ok((a, b)),
            _ => Err(format!(
                "{what} `{text}`: expected two whole numbers separated by `{sep}`"
            )),
        },
        None => Err(format!(
            "{what} `{text}`: expected two whole numbers separated by `{sep}`"
        )),
    }
}

/// A range of degrees `MIN-MAX` (decimals allowed).
fn parse_degrees(text: &str, what: &str) -> Result<[f64; 2], String> {
    let parse = |s: &str| s.trim().parse::<f64>().ok().filter(|x| x.is_finite());
    match text.split_once('-').map(|(a, b)| (parse(a), parse(b))) {
        Some((Some(a), Some(b))) => Ok([a, b]),
        _ => Err(format!(
            "{what} `{text}`: expected two numbers of degrees separated by `-`, e.g. 10-45"
        )),
    }
}

/// Runs `mvtap synth`.
pub fn run(args: SynthArgs) -> Result<(), String> {
    let (height, width) = parse_pair(&args.size.to_lowercase(), 'x', "--size")?;
    let (min_objects, max_objects) = parse_pair(&args.objects, '-', "--objects")?;
    let defaults = SynthParams::default();
    let view_spacing_deg = match &args.view_spacing {
        Some(text) => parse_degrees(text, "--view-spacing")?,
        None => defaults.view_spacing_deg,
    };
    let elevation_deg = match &args.elevation {
        Some(text) => parse_degrees(text, "--elevation")?,
        None => defaults.elevation_deg,
    };
    let params = SynthParams {
        seed: args.seed,
        views: args.views,
        frames: args.frames,
        height,
        width,
        points: args.points,
        min_objects,
        max_objects,
        view_spacing_deg,
        elevation_deg,
        moving_cameras: args.moving_cameras,
        supersample: args.supersample,
        noise: args.noise,
        shadows: args.shadows,
        camera_response: args.camera_response,
        flat_textures: args.flat_textures,
        spin_scale: args.spin_scale,
        query_mode: match args.query_mode {
            QueryArg::First => QueryMode::First,
            QueryArg::Random => QueryMode::Random,
        },
        ..defaults
    };
    let params = match args.preset {
        PresetArg::Default => params,
        PresetArg::Heldout => SynthParams {
            noise: args.noise,
            shadows: args.shadows,
            camera_response: args.camera_response,
            flat_textures: args.flat_textures,
            ..heldout_params(args.seed)
        },
    };
    let (height, width) = (params.height, params.width);
    let start = std::time::Instant::now();
    let scene = generate(&params).map_err(|e| e.to_string())?;
    let secs = start.elapsed().as_secs_f64();
    super::interrupt::writing(|| scene.write_npz(&args.output)).map_err(|e| e.to_string())?;
    let json = args.output.with_extension("json");
    scene.write_json(&json).map_err(|e| e.to_string())?;
    if let Some(dir) = &args.frames_dir {
        write_frames(&scene, dir)?;
    }
    if let Some(path) = &args.preview {
        write_preview(&scene, path)?;
    }
    let info = scene.info();
    eprintln!(
        "mvtap synth: {} views x {} frames at {}x{}, {} objects, {} points ({:.0}% of samples \
         visible) in {:.2} s -> {} and {}",
        params.views,
        params.frames,
        height,
        width,
        scene.objects.len(),
        params.points,
        100.0 * info.visible_fraction,
        secs,
        args.output.display(),
        json.display()
    );
    Ok(())
}

fn save_png(path: &Path, width: usize, height: usize, rgb: Vec<u8>) -> Result<(), String> {
    let img = image::RgbImage::from_raw(width as u32, height as u32, rgb)
        .ok_or_else(|| format!("{}: image buffer has the wrong size", path.display()))?;
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| format!("{}: {e}", path.display()))
}

fn write_frames(scene: &SynthScene, dir: &Path) -> Result<(), String> {
    let p = &scene.params;
    for v in 0..p.views {
        let sub = dir.join(format!("view_{v:02}"));
        std::fs::create_dir_all(&sub).map_err(|e| format!("{}: {e}", sub.display()))?;
        for t in 0..p.frames {
            let path = sub.join(format!("frame_{t:05}.png"));
            save_png(&path, p.width, p.height, scene.frame(v, t).to_vec())?;
        }
    }
    Ok(())
}

/// A distinct bright colour per point index (golden-ratio hue steps).
fn point_colour(i: usize) -> [u8; 3] {
    let h = (i as f64 * 0.618_034).fract() * 6.0;
    let x = (1.0 - ((h % 2.0) - 1.0).abs()) * 255.0;
    let (r, g, b) = match h as u32 {
        0 => (255.0, x, 0.0),
        1 => (x, 255.0, 0.0),
        2 => (0.0, 255.0, x),
        3 => (0.0, x, 255.0),
        4 => (x, 0.0, 255.0),
        _ => (255.0, 0.0, x),
    };
    [r as u8, g as u8, b as u8]
}

fn write_preview(scene: &SynthScene, path: &Path) -> Result<(), String> {
    let p = &scene.params;
    let (h, w) = (p.height, p.width);
    let cols = p.frames.min(4);
    let frames: Vec<usize> = (0..cols)
        .map(|c| {
            if cols > 1 {
                c * (p.frames - 1) / (cols - 1)
            } else {
                0
            }
        })
        .collect();
    let gap = 2;
    let (gw, gh) = (
        cols * w + (cols - 1) * gap,
        p.views * h + (p.views - 1) * gap,
    );
    let mut grid = vec![255u8; gw * gh * 3];
    let shown = p.points.min(64);
    for v in 0..p.views {
        for (c, &t) in frames.iter().enumerate() {
            let (ox, oy) = (c * (w + gap), v * (h + gap));
            let img = scene.frame(v, t);
            for y in 0..h {
                let row = ((oy + y) * gw + ox) * 3;
                grid[row..row + w * 3].copy_from_slice(&img[y * w * 3..(y + 1) * w * 3]);
            }
            for i in 0..shown {
                let s = (v * p.frames + t) * p.points + i;
                if !scene.gt_visibility[s] {
                    continue;
                }
                let (x, y) = (scene.gt_tracks[2 * s], scene.gt_tracks[2 * s + 1]);
                let (cx, cy) = (x.round() as i64, y.round() as i64);
                let col = point_colour(i);
                for dy in -1..=1i64 {
                    for dx in -1..=1i64 {
                        let (px, py) = (cx + dx, cy + dy);
                        if px < 0 || py < 0 || px >= w as i64 || py >= h as i64 {
                            continue;
                        }
                        let o = ((oy + py as usize) * gw + ox + px as usize) * 3;
                        grid[o..o + 3].copy_from_slice(&col);
                    }
                }
            }
        }
    }
    save_png(path, gw, gh, grid)
}
