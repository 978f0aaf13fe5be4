//! A folder of PNG or JPEG frames: one view, frames in natural name order
//! (`2.png` before `10.png`). Each frame is decoded when it is read.

use std::path::{Path, PathBuf};

use super::{natural_cmp, FrameError, ViewFrames};

/// Extensions read as frames (compared without case).
pub const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// The longest side a frame may have, checked in its header before any
/// pixel is decoded (a 68-byte PNG may claim 100000x100000).
pub const MAX_FRAME_SIDE: usize = 16384;

/// The most bytes one decoded frame may take (RGB8 at 8192x8192 is 192
/// MiB; the decoder's own buffers are held to the same figure).
pub const MAX_FRAME_BYTES: u64 = 256 << 20;

/// The decoder's limits for one frame.
fn limits() -> image::Limits {
    let mut l = image::Limits::default();
    l.max_image_width = Some(MAX_FRAME_SIDE as u32);
    l.max_image_height = Some(MAX_FRAME_SIDE as u32);
    l.max_alloc = Some(MAX_FRAME_BYTES);
    l
}

/// Checks a frame size read from a header against [`MAX_FRAME_SIDE`] and
/// [`MAX_FRAME_BYTES`].
pub fn check_frame_size(path: &Path, width: usize, height: usize) -> Result<(), FrameError> {
    let bytes = (width as u64) * (height as u64) * 3;
    if width == 0 || height == 0 || width.max(height) > MAX_FRAME_SIDE || bytes > MAX_FRAME_BYTES {
        return Err(FrameError::Decode {
            path: path.to_path_buf(),
            message: format!(
                "the header says {width}x{height}: frames must be non-empty, at most {MAX_FRAME_SIDE} pixels a side and {} MiB as RGB (refused before decoding)",
                MAX_FRAME_BYTES >> 20
            ),
        });
    }
    Ok(())
}

/// Whether `path` has an image extension of [`IMAGE_EXTENSIONS`].
pub fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTENSIONS.iter().any(|x| e.eq_ignore_ascii_case(x)))
}

/// The entries of `dir`, sorted by name in natural order.
pub fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>, FrameError> {
    let io = |source| FrameError::Io {
        path: dir.to_path_buf(),
        source,
    };
    let mut paths = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        paths.push(entry.map_err(io)?.path());
    }
    paths.sort_by(|a, b| {
        natural_cmp(
            &a.file_name().unwrap_or_default().to_string_lossy(),
            &b.file_name().unwrap_or_default().to_string_lossy(),
        )
    });
    Ok(paths)
}

/// One view's frames: the image files of a folder.
#[derive(Debug, Clone)]
pub struct ImageSequence {
    dir: PathBuf,
    files: Vec<PathBuf>,
    height: usize,
    width: usize,
}

impl ImageSequence {
    /// Lists the image files of `dir` in natural order and reads every
    /// file's header: all frames must have the first one's size (the error
    /// names the file that differs), and a file whose header cannot be
    /// read is an error naming it.
    pub fn open(dir: &Path) -> Result<Self, FrameError> {
        let files: Vec<PathBuf> = sorted_entries(dir)?
            .into_iter()
            .filter(|p| p.is_file() && is_image(p))
            .collect();
        // The same frame twice (a PNG and a JPEG copy) would double T.
        for (i, f) in files.iter().enumerate() {
            if let Some(g) = files[..i].iter().find(|g| g.file_stem() == f.file_stem()) {
                return Err(FrameError::Layout(format!(
                    "{}: {} and {} are the same frame in two formats: keep one",
                    dir.display(),
                    name(g),
                    name(f)
                )));
            }
        }
        let Some(first) = files.first() else {
            return Err(FrameError::Layout(format!(
                "{}: no PNG or JPEG frames in this folder",
                dir.display()
            )));
        };
        let (width, height) = dimensions(first)?;
        for f in &files[1..] {
            let (w, h) = dimensions(f)?;
            if (w, h) != (width, height) {
                return Err(FrameError::Layout(format!(
                    "{}: frame is {w}x{h}, the folder's first frame {} is {width}x{height}",
                    f.display(),
                    first.display()
                )));
            }
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            files,
            height,
            width,
        })
    }

    /// The frame files in order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
}

fn name(p: &Path) -> String {
    p.file_name()
        .unwrap_or_default()
        .to_string_lossy()
        .into_owned()
}

/// (width, height) from an image file's header, checked against the
/// frame limits.
pub fn dimensions(path: &Path) -> Result<(usize, usize), FrameError> {
    let decode = |e: image::ImageError| FrameError::Decode {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let reader = image::ImageReader::open(path)
        .map_err(|source| FrameError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .with_guessed_format()
        .map_err(|source| FrameError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    let (w, h) = reader.into_dimensions().map_err(decode)?;
    check_frame_size(path, w as usize, h as usize)?;
    Ok((w as usize, h as usize))
}

/// Decodes one PNG/JPEG frame from its bytes into RGB8: the header is
/// read and checked ([`check_frame_size`], and against `expected`
/// (width, height) when given) before the decoder allocates anything.
pub fn decode_frame(
    path: &Path,
    bytes: &[u8],
    expected: Option<(usize, usize)>,
) -> Result<image::RgbImage, FrameError> {
    let decode = |message: String| FrameError::Decode {
        path: path.to_path_buf(),
        message,
    };
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| decode(e.to_string()))?;
    reader.limits(limits());
    let format = reader
        .format()
        .filter(|f| matches!(f, image::ImageFormat::Png | image::ImageFormat::Jpeg))
        .ok_or_else(|| decode("not a PNG or JPEG file".into()))?;
    let (w, h) = image::ImageReader::with_format(std::io::Cursor::new(bytes), format)
        .into_dimensions()
        .map_err(|e| decode(e.to_string()))?;
    check_frame_size(path, w as usize, h as usize)?;
    if let Some((ew, eh)) = expected.filter(|&e| e != (w as usize, h as usize)) {
        return Err(decode(format!(
            "the header says {w}x{h}, the sequence's frames are {ew}x{eh}"
        )));
    }
    Ok(reader
        .decode()
        .map_err(|e| decode(e.to_string()))?
        .into_rgb8())
}

impl ViewFrames for ImageSequence {
    fn frames(&self) -> usize {
        self.files.len()
    }
    fn size(&self) -> (usize, usize) {
        (self.height, self.width)
    }
    fn origin(&self) -> String {
        self.dir.display().to_string()
    }
    fn frame_names(&self) -> Vec<String> {
        self.files
            .iter()
            .map(|p| {
                p.file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect()
    }
    fn read(&self, t: usize, out: &mut [u8]) -> Result<(), FrameError> {
        let path = self.files.get(t).ok_or_else(|| {
            FrameError::Layout(format!(
                "{}: frame {t} does not exist ({} frames)",
                self.dir.display(),
                self.files.len()
            ))
        })?;
        let decode = |message: String| FrameError::Decode {
            path: path.clone(),
            message,
        };
        let bytes = std::fs::read(path).map_err(|source| FrameError::Io {
            path: path.clone(),
            source,
        })?;
        let img = decode_frame(path, &bytes, Some((self.width, self.height)))?;
        if (img.height() as usize, img.width() as usize) != (self.height, self.width) {
            return Err(decode(format!(
                "decoded {}x{}, its header said {}x{}",
                img.width(),
                img.height(),
                self.width,
                self.height
            )));
        }
        let raw = img.as_raw();
        if out.len() != raw.len() {
            return Err(decode(format!(
                "frame has {} bytes, the buffer {}",
                raw.len(),
                out.len()
            )));
        }
        out.copy_from_slice(raw);
        Ok(())
    }
}
