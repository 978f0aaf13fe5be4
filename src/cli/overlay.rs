//! Tracks drawn over the frames (`mvtap demo`, `mvtap track --overlay`):
//! each point's trail over the last [`TRAIL`] frames and a marker, filled
//! when visible and hollow when occluded, in a distinct colour per point.
//! Written as one MP4 per view through ffmpeg when it is on PATH, else as
//! numbered PNGs.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use mvtap::{Scene, Tracks};

/// Frames of trail drawn behind each marker.
pub const TRAIL: usize = 8;

/// Frame rate of the overlay videos.
pub const FPS: u32 = 25;

/// A distinct colour per point (golden-angle hues).
fn colour(p: usize) -> [u8; 3] {
    let h = (p as f64 * 137.508) % 360.0 / 60.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as usize {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    [(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8]
}

#[allow(clippy::too_many_arguments)]
fn disc(img: &mut [u8], h: usize, w: usize, x: f32, y: f32, r: f32, hollow: bool, c: [u8; 3]) {
    if !(x.is_finite() && y.is_finite()) {
        return;
    }
    let ri = r.ceil() as i64 + 1;
    let (cx, cy) = (x.round() as i64, y.round() as i64);
    for yy in cy - ri..=cy + ri {
        for xx in cx - ri..=cx + ri {
            if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                continue;
            }
            let d = ((xx as f32 - x).powi(2) + (yy as f32 - y).powi(2)).sqrt();
            let on = if hollow { (d - r).abs() <= 0.7 } else { d <= r };
            if on {
                let o = (yy as usize * w + xx as usize) * 3;
                img[o..o + 3].copy_from_slice(&c);
            }
        }
    }
}

/// Draws frame `f` of `view`'s tracks into `img` (`[h][w][3]` RGB): trails
/// and markers; a point is visible when visibility x confidence >
/// `threshold`.
#[allow(clippy::too_many_arguments)]
pub fn draw_frame(
    img: &mut [u8],
    h: usize,
    w: usize,
    tr: &Tracks,
    view: usize,
    f: usize,
    threshold: f32,
) {
    let (t, n) = (tr.frames, tr.points);
    for p in 0..n {
        let c = colour(p);
        for g in f.saturating_sub(TRAIL)..f {
            let i = (view * t + g) * n + p;
            disc(
                img,
                h,
                w,
                tr.tracks[2 * i],
                tr.tracks[2 * i + 1],
                0.8,
                false,
                c,
            );
        }
        let i = (view * t + f) * n + p;
        let visible = tr.visibility[i] * tr.confidence[i] > threshold;
        disc(
            img,
            h,
            w,
            tr.tracks[2 * i],
            tr.tracks[2 * i + 1],
            3.0,
            !visible,
            c,
        );
    }
}

/// Frame `f` of `view` with the tracks drawn.
fn drawn(
    scene: &Scene,
    tr: &Tracks,
    view: usize,
    f: usize,
    threshold: f32,
) -> Result<Vec<u8>, String> {
    let mut img = scene
        .frame(view, f)
        .map_err(|e| {
            format!(
                "overlay: reading frame {f} of view {}: {e}",
                scene.view_name(view)
            )
        })?
        .into_owned();
    draw_frame(&mut img, scene.height, scene.width, tr, view, f, threshold);
    Ok(img)
}

/// One PNG per view and frame at `path_of(view, frame)` (folders created).
pub fn write_pngs(
    scene: &Scene,
    tr: &Tracks,
    threshold: f32,
    path_of: impl Fn(usize, usize) -> PathBuf,
) -> Result<(), String> {
    for view in 0..tr.views {
        for f in 0..tr.frames {
            let path = path_of(view, f);
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir)
                    .map_err(|e| format!("creating {}: {e}", dir.display()))?;
            }
            let img = drawn(scene, tr, view, f, threshold)?;
            image::RgbImage::from_raw(scene.width as u32, scene.height as u32, img)
                .ok_or("overlay buffer size")?
                .save(&path)
                .map_err(|e| format!("writing {}: {e}", path.display()))?;
        }
    }
    Ok(())
}

/// Whether `ffmpeg` runs.
pub fn ffmpeg_available() -> bool {
    Command::new("ffmpeg")
        .arg("-version")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// An overlay drawn in full beside its target, put into place by
/// [`StagedOverlay::commit`]; dropped uncommitted, it leaves nothing
/// behind and the target folder as it was.
pub struct StagedOverlay {
    /// (finished temporary path, final path) per view.
    moves: Vec<(PathBuf, PathBuf)>,
    /// Holds the temporary files (removed on drop).
    stage: tempfile::TempDir,
}

impl StagedOverlay {
    /// Moves every view's overlay into place (an older one of the same name
    /// is replaced); returns what was written.
    pub fn commit(self) -> Result<Vec<PathBuf>, String> {
        let mut written = Vec::new();
        for (from, to) in &self.moves {
            if to.is_dir() {
                // An older PNG folder: set aside inside the stage (removed
                // with it), so that the new one can take its name.
                let old = self.stage.path().join(format!("old-{}", written.len()));
                std::fs::rename(to, &old)
                    .map_err(|e| format!("replacing {}: {e}", to.display()))?;
            }
            std::fs::rename(from, to).map_err(|e| format!("writing {}: {e}", to.display()))?;
            written.push(to.clone());
        }
        Ok(written)
    }
}

/// The overlay of `mvtap track --overlay DIR`: `DIR/<view name>.mp4`
/// (H.264, [`FPS`] frames per second) when ffmpeg is on PATH, else
/// `DIR/<view name>/frame_00000.png`, ... Everything is drawn into a
/// hidden folder in DIR first ([`StagedOverlay`]); view names become file
/// names by [`mvtap::io::output::join_view_name`] only.
pub fn stage_overlay(
    scene: &Scene,
    tr: &Tracks,
    threshold: f32,
    dir: &Path,
) -> Result<StagedOverlay, String> {
    use mvtap::io::output::join_view_name;
    std::fs::create_dir_all(dir).map_err(|e| format!("creating {}: {e}", dir.display()))?;
    let stage = tempfile::Builder::new()
        .prefix(".mvtap-overlay.")
        .tempdir_in(dir)
        .map_err(|e| format!("creating a temporary folder in {}: {e}", dir.display()))?;
    let names: Vec<String> = (0..tr.views).map(|v| scene.view_name(v)).collect();
    let video = ffmpeg_available();
    let mut moves = Vec::new();
    for (v, name) in names.iter().enumerate() {
        let ext = if video { "mp4" } else { "" };
        let target = join_view_name(dir, name, ext).map_err(|e| format!("--overlay: {e}"))?;
        let staged = stage
            .path()
            .join(format!("view-{v}{}", if video { ".mp4" } else { "" }));
        moves.push((staged, target));
    }
    if video {
        for (view, (staged, target)) in moves.iter().enumerate() {
            encode_view(scene, tr, view, threshold, staged, target)?;
        }
    } else {
        write_pngs(scene, tr, threshold, |v, f| {
            moves[v].0.join(format!("frame_{f:05}.png"))
        })?;
    }
    Ok(StagedOverlay { moves, stage })
}

/// Pipes one view's drawn frames into `ffmpeg` (rawvideo rgb24 in, H.264
/// yuv420p out, padded to even sides as yuv420p needs).
/// (`path` is written; `shown` is what messages name.)
fn encode_view(
    scene: &Scene,
    tr: &Tracks,
    view: usize,
    threshold: f32,
    path: &Path,
    shown: &Path,
) -> Result<(), String> {
    let mut child = Command::new("ffmpeg")
        .args([
            "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s",
        ])
        .arg(format!("{}x{}", scene.width, scene.height))
        .args(["-r", &FPS.to_string(), "-i", "-"])
        .args([
            "-vf",
            "pad=ceil(iw/2)*2:ceil(ih/2)*2",
            "-c:v",
            "libx264",
            "-pix_fmt",
            "yuv420p",
        ])
        .arg(path)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("starting ffmpeg for {}: {e}", shown.display()))?;
    let mut stdin = child.stdin.take().ok_or("ffmpeg gave no input pipe")?;
    let mut result = Ok(());
    for f in 0..tr.frames {
        let img = drawn(scene, tr, view, f, threshold)?;
        if let Err(e) = stdin.write_all(&img) {
            result = Err(format!("ffmpeg writing {}: {e}", shown.display()));
            break;
        }
    }
    drop(stdin);
    let mut err = String::new();
    if let Some(mut s) = child.stderr.take() {
        let _ = s.read_to_string(&mut err);
    }
    let status = child
        .wait()
        .map_err(|e| format!("ffmpeg writing {}: {e}", shown.display()))?;
    if !status.success() {
        return Err(format!(
            "ffmpeg writing {} failed: {}",
            shown.display(),
            err.trim()
        ));
    }
    result
}
