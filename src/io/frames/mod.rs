//! Frame sources: where a scene's RGB frames come from.
//!
//! A [`FrameSource`] answers "frame `t` of view `v`" with one `[H][W][3]`
//! RGB u8 frame (row-major, rows top to bottom). [`Video`] is what a scene
//! holds: either the whole video in memory (the npz path, borrowed by the
//! C and wasm APIs without a copy) or a shared source that reads frames on
//! demand, so trackers hold only the frames a window needs.
//!
//! Sources on files (feature `files`: folders of PNG/JPEG frames; feature
//! `ffmpeg`: video files decoded by an `ffmpeg` subprocess; feature `npz`:
//! a scene npz's uncompressed video) live in the submodules; [`open`]
//! picks one from paths given on the command line.

use std::borrow::Cow;
use std::cmp::Ordering;
use std::path::PathBuf;
use std::sync::Arc;

#[cfg(feature = "ffmpeg")]
pub mod ffmpeg;
#[cfg(feature = "files")]
pub mod folder;
#[cfg(feature = "npz")]
pub mod npz;
#[cfg(feature = "files")]
mod open;
mod views;

#[cfg(feature = "files")]
pub use open::open;
pub use views::{MultiView, ViewFrames};

/// What can go wrong reading frames; every variant names the file or view.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// A file or folder could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// An image or video file could not be decoded.
    #[error("{path}: {message}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        message: String,
    },
    /// The views disagree, a view is missing or empty, or an index is out
    /// of range; the message names the view.
    #[error("{0}")]
    Layout(String),
    /// `ffmpeg` / `ffprobe` is needed (video files) but not on PATH.
    #[error("reading {path} needs `{tool}` on PATH (install ffmpeg, or extract the frames to a folder of PNG files)")]
    MissingTool {
        /// `ffmpeg` or `ffprobe`.
        tool: &'static str,
        /// The video file.
        path: PathBuf,
    },
}

/// A multi-view video read frame by frame.
///
/// Every view has the same frame count and size. Implementations are
/// shared between threads (the trackers read views in parallel), so any
/// decoder state sits behind a lock.
pub trait FrameSource: Send + Sync {
    /// Views V.
    fn views(&self) -> usize;
    /// Frames T per view.
    fn frames(&self) -> usize;
    /// Frame height H in pixels.
    fn height(&self) -> usize;
    /// Frame width W in pixels.
    fn width(&self) -> usize;
    /// The name of `view` (its folder or file stem; `view_<i>` when the
    /// source has no names).
    fn view_name(&self, view: usize) -> Cow<'_, str>;
    /// Writes frame `t` of `view` into `out`, `[H][W][3]` RGB bytes
    /// (`out.len() == H * W * 3`).
    fn read_frame(&self, view: usize, t: usize, out: &mut [u8]) -> Result<(), FrameError>;
}

/// A scene's frames: in memory, or read on demand from a [`FrameSource`].
#[derive(Clone)]
pub enum Video<'a> {
    /// `[V][T][H][W][3]` RGB bytes, row-major, borrowed or owned.
    Memory(Cow<'a, [u8]>),
    /// Frames read when a tracker asks for them.
    Stream(Arc<dyn FrameSource>),
}

impl std::fmt::Debug for Video<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Video::Memory(b) => write!(f, "Video::Memory({} bytes)", b.len()),
            Video::Stream(s) => write!(
                f,
                "Video::Stream({} views, {} frames, {}x{})",
                s.views(),
                s.frames(),
                s.height(),
                s.width()
            ),
        }
    }
}

impl<'a> From<Cow<'a, [u8]>> for Video<'a> {
    fn from(b: Cow<'a, [u8]>) -> Self {
        Video::Memory(b)
    }
}

impl<'a> From<&'a [u8]> for Video<'a> {
    fn from(b: &'a [u8]) -> Self {
        Video::Memory(Cow::Borrowed(b))
    }
}

impl From<Vec<u8>> for Video<'static> {
    fn from(b: Vec<u8>) -> Self {
        Video::Memory(Cow::Owned(b))
    }
}

impl From<Arc<dyn FrameSource>> for Video<'static> {
    fn from(s: Arc<dyn FrameSource>) -> Self {
        Video::Stream(s)
    }
}

/// Frame dimensions a [`Video`] needs to find a frame in memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameLayout {
    /// Views V.
    pub views: usize,
    /// Frames T per view.
    pub frames: usize,
    /// Height H in pixels.
    pub height: usize,
    /// Width W in pixels.
    pub width: usize,
}

impl FrameLayout {
    /// Bytes of one frame, H * W * 3.
    pub fn frame_len(&self) -> usize {
        self.height * self.width * 3
    }
}

impl<'a> Video<'a> {
    /// The in-memory bytes `[V][T][H][W][3]`, or `None` for a stream.
    pub fn bytes(&self) -> Option<&[u8]> {
        match self {
            Video::Memory(b) => Some(b),
            Video::Stream(_) => None,
        }
    }

    /// The in-memory bytes, made owned (copied if borrowed) so they can be
    /// changed, or `None` for a stream.
    pub fn bytes_mut(&mut self) -> Option<&mut Vec<u8>> {
        match self {
            Video::Memory(b) => Some(b.to_mut()),
            Video::Stream(_) => None,
        }
    }

    /// The same video, borrowing this one's bytes (a stream is shared).
    pub fn borrowed(&self) -> Video<'_> {
        match self {
            Video::Memory(b) => Video::Memory(Cow::Borrowed(b)),
            Video::Stream(s) => Video::Stream(Arc::clone(s)),
        }
    }

    /// The same video owning its bytes (copied if borrowed; a stream is
    /// shared).
    pub fn into_owned(self) -> Video<'static> {
        match self {
            Video::Memory(b) => Video::Memory(Cow::Owned(b.into_owned())),
            Video::Stream(s) => Video::Stream(s),
        }
    }

    /// Checks that the video holds exactly `layout`'s frames.
    pub fn check(&self, layout: &FrameLayout) -> Result<(), String> {
        let FrameLayout {
            views: v,
            frames: t,
            height: h,
            width: w,
        } = *layout;
        match self {
            Video::Memory(b) => {
                let need = v.checked_mul(t).and_then(|x| x.checked_mul(h * w * 3));
                if need != Some(b.len()) {
                    return Err(format!(
                        "video has {} bytes, expected V*T*H*W*3 = {v}*{t}*{h}*{w}*3",
                        b.len()
                    ));
                }
            }
            Video::Stream(s) => {
                let got = (s.views(), s.frames(), s.height(), s.width());
                if got != (v, t, h, w) {
                    return Err(format!(
                        "the frame source has V={} T={} H={} W={}, the scene says V={v} T={t} H={h} W={w}",
                        got.0, got.1, got.2, got.3
                    ));
                }
            }
        }
        Ok(())
    }

    /// Frame `t` of `view`, `[H][W][3]`: borrowed from memory, or read
    /// from the stream into a new buffer.
    pub fn frame(
        &self,
        layout: &FrameLayout,
        view: usize,
        t: usize,
    ) -> Result<Cow<'_, [u8]>, FrameError> {
        let n = layout.frame_len();
        if view >= layout.views || t >= layout.frames {
            return Err(FrameError::Layout(format!(
                "frame {t} of view {view} does not exist (V = {}, T = {})",
                layout.views, layout.frames
            )));
        }
        match self {
            Video::Memory(b) => {
                let o = (view * layout.frames + t) * n;
                b.get(o..o + n).map(Cow::Borrowed)
            }
            .ok_or_else(|| {
                FrameError::Layout(format!(
                    "the video's bytes end before frame {t} of view {view}"
                ))
            }),
            Video::Stream(s) => {
                let mut out = vec![0u8; n];
                s.read_frame(view, t, &mut out)?;
                Ok(Cow::Owned(out))
            }
        }
    }

    /// The name of `view`: the stream's name for it, else `view_<i>`.
    pub fn view_name(&self, view: usize) -> String {
        match self {
            Video::Memory(_) => format!("view_{view}"),
            Video::Stream(s) => s.view_name(view).into_owned(),
        }
    }
}

/// A source played backwards: frame `t` is the inner source's `T - 1 - t`.
pub struct TimeReversed(pub Arc<dyn FrameSource>);

impl FrameSource for TimeReversed {
    fn views(&self) -> usize {
        self.0.views()
    }
    fn frames(&self) -> usize {
        self.0.frames()
    }
    fn height(&self) -> usize {
        self.0.height()
    }
    fn width(&self) -> usize {
        self.0.width()
    }
    fn view_name(&self, view: usize) -> Cow<'_, str> {
        self.0.view_name(view)
    }
    fn read_frame(&self, view: usize, t: usize, out: &mut [u8]) -> Result<(), FrameError> {
        let n = self.0.frames();
        if t >= n {
            return Err(FrameError::Layout(format!(
                "frame {t} of view {view} does not exist ({n} frames)"
            )));
        }
        self.0.read_frame(view, n - 1 - t, out)
    }
}

/// Compares file names in natural order: runs of digits compare by value
/// (`2.png` < `10.png`, `frame_9` < `frame_10`), everything else by
/// character; equal values with more leading zeros sort first so distinct
/// names never compare equal.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut a, mut b) = (a, b);
    loop {
        match (a.chars().next(), b.chars().next()) {
            (None, None) => return Ordering::Equal,
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(x), Some(y)) if x.is_ascii_digit() && y.is_ascii_digit() => {
                let da = a.len() - a.trim_start_matches(|c: char| c.is_ascii_digit()).len();
                let db = b.len() - b.trim_start_matches(|c: char| c.is_ascii_digit()).len();
                let (na, nb) = (&a[..da], &b[..db]);
                let (va, vb) = (na.trim_start_matches('0'), nb.trim_start_matches('0'));
                let ord = va
                    .len()
                    .cmp(&vb.len())
                    .then_with(|| va.cmp(vb))
                    .then_with(|| nb.len().cmp(&na.len()));
                if ord != Ordering::Equal {
                    return ord;
                }
                a = &a[da..];
                b = &b[db..];
            }
            (Some(x), Some(y)) => {
                if x != y {
                    return x.cmp(&y);
                }
                a = &a[x.len_utf8()..];
                b = &b[y.len_utf8()..];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order() {
        let mut names = vec!["10.png", "2.png", "1.png", "frame_10", "frame_9", "b", "a"];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            names,
            vec!["1.png", "2.png", "10.png", "a", "b", "frame_9", "frame_10"]
        );
        assert_eq!(natural_cmp("007", "7"), Ordering::Less);
        assert_eq!(natural_cmp("x7y", "x7y"), Ordering::Equal);
    }
}
