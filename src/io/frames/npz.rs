//! A scene npz's `video` read frame by frame from the file, where the entry
//! is stored uncompressed (as `np.savez` writes it): a long video then
//! costs one frame of memory, not V*T*H*W*3 bytes.

use std::borrow::Cow;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use super::{FrameError, FrameSource};
use crate::io::npz::StoredArray;

/// The frames of an uncompressed `video` array (u8, `[V][T][H][W][3]`).
#[derive(Debug)]
pub struct NpzVideo {
    path: PathBuf,
    file: Mutex<File>,
    /// Byte offset of frame 0 of view 0.
    offset: u64,
    views: usize,
    frames: usize,
    height: usize,
    width: usize,
}

impl NpzVideo {
    /// The video `stored` describes in the archive at `path`: checked to be
    /// u8 `(V,T,H,W,3)` and to lie within the file.
    pub fn open(path: &Path, stored: &StoredArray) -> Result<Self, FrameError> {
        let layout = |m: String| FrameError::Layout(format!("{}: {m}", path.display()));
        if !matches!(stored.descr.as_str(), "|u1" | "<u1") {
            return Err(layout(format!("video is {}, expected uint8", stored.descr)));
        }
        let [views, frames, height, width, c]: [usize; 5] =
            stored.shape.as_slice().try_into().map_err(|_| {
                layout(format!(
                    "video has shape {:?}, expected (V,T,H,W,3)",
                    stored.shape
                ))
            })?;
        if c != 3 {
            return Err(layout(format!("video has {c} channels, expected 3 (RGB)")));
        }
        let io = |source| FrameError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        if stored.offset.saturating_add(stored.bytes) > len {
            return Err(layout(format!(
                "video data ends at byte {}, past the file's {len}",
                stored.offset.saturating_add(stored.bytes)
            )));
        }
        Ok(Self {
            path: path.to_path_buf(),
            file: Mutex::new(file),
            offset: stored.offset,
            views,
            frames,
            height,
            width,
        })
    }
}

impl FrameSource for NpzVideo {
    fn views(&self) -> usize {
        self.views
    }
    fn frames(&self) -> usize {
        self.frames
    }
    fn height(&self) -> usize {
        self.height
    }
    fn width(&self) -> usize {
        self.width
    }
    fn view_name(&self, view: usize) -> Cow<'_, str> {
        // As an in-memory video's views.
        Cow::Owned(format!("view_{view}"))
    }
    fn read_frame(&self, view: usize, t: usize, out: &mut [u8]) -> Result<(), FrameError> {
        let len = self.height * self.width * 3;
        if view >= self.views || t >= self.frames || out.len() != len {
            return Err(FrameError::Layout(format!(
                "{}: frame {t} of view {view} ({} bytes asked) is not in a {}-view, {}-frame {}x{} video",
                self.path.display(),
                out.len(),
                self.views,
                self.frames,
                self.height,
                self.width
            )));
        }
        let at = self.offset + ((view * self.frames + t) * len) as u64;
        let io = |source| FrameError::Io {
            path: self.path.clone(),
            source,
        };
        // A poisoned lock only means another reader panicked mid-read; the
        // seek below sets the position afresh.
        let mut file = self.file.lock().unwrap_or_else(|e| e.into_inner());
        file.seek(SeekFrom::Start(at)).map_err(io)?;
        file.read_exact(out).map_err(io)
    }
}
