//! Video files decoded by an `ffmpeg` subprocess: `ffprobe` gives the size
//! and frame count, `ffmpeg` writes raw `rgb24` frames to a pipe that is
//! read in order. Reading an earlier frame restarts the decoder; the last
//! [`CACHED_FRAMES`] decoded frames are kept, so a backward pass restarts
//! once per that many frames rather than once per frame.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::Mutex;

use super::{FrameError, ViewFrames};

/// Extensions read as video files (compared without case).
pub const VIDEO_EXTENSIONS: [&str; 6] = ["mp4", "mov", "avi", "mkv", "webm", "m4v"];

/// Decoded frames kept per video (each H * W * 3 bytes).
pub const CACHED_FRAMES: usize = 16;

/// Whether `path` has a video extension of [`VIDEO_EXTENSIONS`].
pub fn is_video(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| VIDEO_EXTENSIONS.iter().any(|x| e.eq_ignore_ascii_case(x)))
}

/// One view's frames: a video file.
pub struct FfmpegVideo {
    path: PathBuf,
    frames: usize,
    height: usize,
    width: usize,
    state: Mutex<Decoder>,
}

/// The running decoder and the frames it decoded last.
#[derive(Default)]
struct Decoder {
    child: Option<(Child, ChildStdout)>,
    /// The index of the next frame the pipe will deliver.
    next: usize,
    cache: BTreeMap<usize, Vec<u8>>,
}

impl Drop for Decoder {
    fn drop(&mut self) {
        stop(&mut self.child);
    }
}

fn stop(child: &mut Option<(Child, ChildStdout)>) {
    if let Some((mut c, out)) = child.take() {
        drop(out);
        let _ = c.kill();
        let _ = c.wait();
    }
}

fn spawn_error(tool: &'static str, path: &Path, e: std::io::Error) -> FrameError {
    if e.kind() == std::io::ErrorKind::NotFound {
        FrameError::MissingTool {
            tool,
            path: path.to_path_buf(),
        }
    } else {
        FrameError::Io {
            path: PathBuf::from(tool),
            source: e,
        }
    }
}

/// Runs an `ffprobe` command (`csv=p=0` output) on `path`: the numbers of
/// its first line, and what it printed (for messages).
fn probe_fields(mut probe: Command, path: &Path) -> Result<(Vec<usize>, String), FrameError> {
    let out = probe
        .stdin(Stdio::null())
        .output()
        .map_err(|e| spawn_error("ffprobe", path, e))?;
    if !out.status.success() {
        return Err(FrameError::Decode {
            path: path.to_path_buf(),
            message: format!(
                "ffprobe failed: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            ),
        });
    }
    let text = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let fields = text
        .lines()
        .next()
        .unwrap_or("")
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    Ok((fields, text))
}

impl FfmpegVideo {
    /// Probes `path` with `ffprobe` (size, and the frame count by counting
    /// packets of the first video stream). Errors name the file, or
    /// `ffprobe` when it is not on PATH.
    pub fn open(path: &Path) -> Result<Self, FrameError> {
        if !path.is_file() {
            return Err(FrameError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such video file"),
            });
        }
        let mut probe = Command::new("ffprobe");
        probe.args(["-v", "error", "-select_streams", "v:0", "-count_packets"]);
        probe.args(["-show_entries", "stream=width,height,nb_read_packets"]);
        probe.args(["-of", "csv=p=0"]).arg(path);
        let (fields, said) = probe_fields(probe, path)?;
        let decode = |message: String| FrameError::Decode {
            path: path.to_path_buf(),
            message,
        };
        let [width, height, frames] = fields[..] else {
            return Err(decode(format!("no video stream (ffprobe said {said:?})")));
        };
        if width == 0 || height == 0 || frames == 0 {
            return Err(decode(format!(
                "empty video stream ({width}x{height}, {frames} frames)"
            )));
        }
        Ok(Self {
            path: path.to_path_buf(),
            frames,
            height,
            width,
            state: Mutex::new(Decoder::default()),
        })
    }

    fn start(&self) -> Result<(Child, ChildStdout), FrameError> {
        let mut child = Command::new("ffmpeg")
            .args(["-v", "error", "-nostdin", "-i"])
            .arg(&self.path)
            .args([
                "-map",
                "0:v:0",
                "-fps_mode",
                "passthrough",
                "-f",
                "rawvideo",
                "-pix_fmt",
                "rgb24",
                "-",
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| spawn_error("ffmpeg", &self.path, e))?;
        let out = child.stdout.take().ok_or_else(|| FrameError::Decode {
            path: self.path.clone(),
            message: "ffmpeg gave no output pipe".into(),
        })?;
        Ok((child, out))
    }
}

impl ViewFrames for FfmpegVideo {
    fn frames(&self) -> usize {
        self.frames
    }
    fn size(&self) -> (usize, usize) {
        (self.height, self.width)
    }
    fn origin(&self) -> String {
        self.path.display().to_string()
    }
    fn read(&self, t: usize, out: &mut [u8]) -> Result<(), FrameError> {
        let n = self.height * self.width * 3;
        if t >= self.frames || out.len() != n {
            return Err(FrameError::Layout(format!(
                "{}: frame {t} of {} (buffer {} bytes, frame {n})",
                self.path.display(),
                self.frames,
                out.len()
            )));
        }
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(f) = st.cache.get(&t) {
            out.copy_from_slice(f);
            return Ok(());
        }
        if st.child.is_none() || t < st.next {
            stop(&mut st.child);
            st.child = Some(self.start()?);
            st.next = 0;
            st.cache.clear();
        }
        // Keep the frames just before `t` too: a backward pass reads them next.
        let keep_from = t.saturating_sub(CACHED_FRAMES - 1);
        while st.next <= t {
            let mut buf = vec![0u8; n];
            let got = match st.child.as_mut() {
                Some((_, pipe)) => pipe.read_exact(&mut buf),
                None => Err(std::io::Error::other("no decoder running")),
            };
            if let Err(e) = got {
                stop(&mut st.child);
                return Err(FrameError::Decode {
                    path: self.path.clone(),
                    message: format!(
                        "ffmpeg stopped before frame {} of {} ({e})",
                        st.next, self.frames
                    ),
                });
            }
            let k = st.next;
            st.next += 1;
            if k >= keep_from {
                st.cache.insert(k, buf);
                while st.cache.len() > CACHED_FRAMES {
                    let oldest = *st.cache.keys().next().expect("non-empty");
                    st.cache.remove(&oldest);
                }
            }
        }
        out.copy_from_slice(&st.cache[&t]);
        Ok(())
    }
}

/// A source `ffmpeg` reads as a live stream — a URL (`rtsp://…`,
/// `udp://…`), a device, a named pipe, or a file read once front to back:
/// frames arrive in order, their number is not known in advance, and the
/// stream ends when ffmpeg's output does.
pub struct LiveVideo {
    source: String,
    height: usize,
    width: usize,
    child: Option<(Child, ChildStdout)>,
}

impl Drop for LiveVideo {
    fn drop(&mut self) {
        stop(&mut self.child);
    }
}

impl LiveVideo {
    /// Probes `source` with `ffprobe` for the frame size and starts
    /// `ffmpeg` on it; `format` is ffmpeg's input format (`-f`, e.g.
    /// `v4l2` for a camera device) where it cannot tell by itself.
    pub fn open(source: &str, format: Option<&str>) -> Result<Self, FrameError> {
        let path = PathBuf::from(source);
        let decode = |message: String| FrameError::Decode {
            path: path.clone(),
            message,
        };
        let mut probe = Command::new("ffprobe");
        probe.args(["-v", "error", "-select_streams", "v:0"]);
        probe.args(["-show_entries", "stream=width,height", "-of", "csv=p=0"]);
        if let Some(f) = format {
            probe.args(["-f", f]);
        }
        probe.arg(source);
        let (fields, said) = probe_fields(probe, &path)?;
        let [width, height] = fields[..] else {
            return Err(decode(format!("no video stream (ffprobe said {said:?})")));
        };
        if width == 0 || height == 0 {
            return Err(decode(format!("an empty frame size {width}x{height}")));
        }
        let mut cmd = Command::new("ffmpeg");
        cmd.args(["-v", "error", "-nostdin"]);
        if let Some(f) = format {
            cmd.args(["-f", f]);
        }
        let mut child = cmd
            .arg("-i")
            .arg(source)
            .args(["-map", "0:v:0", "-fps_mode", "passthrough"])
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| spawn_error("ffmpeg", &path, e))?;
        let pipe = child
            .stdout
            .take()
            .ok_or_else(|| decode("ffmpeg gave no output pipe".into()))?;
        Ok(Self {
            source: source.to_string(),
            height,
            width,
            child: Some((child, pipe)),
        })
    }

    /// Frame size (height, width).
    pub fn size(&self) -> (usize, usize) {
        (self.height, self.width)
    }

    /// The source, as given.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// Reads the next frame (`H * W * 3` RGB bytes) into `out`; false when
    /// the stream has ended (a frame cut short by the end counts as none).
    pub fn next_frame(&mut self, out: &mut [u8]) -> Result<bool, FrameError> {
        let n = self.height * self.width * 3;
        if out.len() != n {
            return Err(FrameError::Layout(format!(
                "{}: a {n}-byte frame read into {} bytes",
                self.source,
                out.len()
            )));
        }
        let Some((_, pipe)) = self.child.as_mut() else {
            return Ok(false);
        };
        match pipe.read_exact(out) {
            Ok(()) => Ok(true),
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                stop(&mut self.child);
                Ok(false)
            }
            Err(e) => {
                stop(&mut self.child);
                Err(FrameError::Io {
                    path: PathBuf::from(&self.source),
                    source: e,
                })
            }
        }
    }
}
