//! From paths a user gives (`--video`) to a [`MultiView`].

use std::path::{Path, PathBuf};

use super::folder::{is_image, sorted_entries, ImageSequence};
use super::{FrameError, MultiView, ViewFrames};

/// Opens the views found at `paths`:
///
/// - one folder holding subfolders: each subfolder is a view (its name the
///   view's name) holding that view's PNG/JPEG frames;
/// - one folder holding video files: each file is a view (named by its
///   stem), decoded by ffmpeg (feature `ffmpeg`);
/// - otherwise each path is one view: a folder of frames or a video file.
///
/// Views are in natural name order (folders) or the order given (paths),
/// unless `select` names views: then exactly those, in that order (an
/// unknown name is an error listing the views there are).
pub fn open(paths: &[PathBuf], select: Option<&[String]>) -> Result<MultiView, FrameError> {
    let candidates = candidates(paths)?;
    let chosen: Vec<(String, PathBuf)> = match select {
        None => candidates,
        Some(names) => {
            let mut out = Vec::with_capacity(names.len());
            for name in names {
                let Some(c) = candidates.iter().find(|(n, _)| n == name) else {
                    let have: Vec<&str> = candidates.iter().map(|(n, _)| n.as_str()).collect();
                    return Err(FrameError::Layout(format!(
                        "--views: no view named {name} (there are: {})",
                        have.join(", ")
                    )));
                };
                out.push(c.clone());
            }
            out
        }
    };
    let mut views: Vec<(String, Box<dyn ViewFrames>)> = Vec::with_capacity(chosen.len());
    for (name, path) in chosen {
        views.push((name, open_view(&path)?));
    }
    MultiView::new(views)
}

/// (view name, path) of every view the paths describe.
fn candidates(paths: &[PathBuf]) -> Result<Vec<(String, PathBuf)>, FrameError> {
    if let [dir] = paths {
        if dir.is_dir() {
            let entries = sorted_entries(dir)?;
            let subdirs: Vec<PathBuf> = entries.iter().filter(|p| p.is_dir()).cloned().collect();
            let videos: Vec<PathBuf> = entries
                .iter()
                .filter(|p| p.is_file() && is_video(p))
                .cloned()
                .collect();
            let images = entries.iter().any(|p| p.is_file() && is_image(p));
            if !subdirs.is_empty() && !images {
                return Ok(subdirs.into_iter().map(|p| (name_of(&p), p)).collect());
            }
            if !videos.is_empty() && !images {
                return Ok(videos.into_iter().map(|p| (stem_of(&p), p)).collect());
            }
            if !images {
                return Err(FrameError::Layout(format!(
                    "{}: holds no view folders, video files or frames",
                    dir.display()
                )));
            }
        }
    }
    if paths.is_empty() {
        return Err(FrameError::Layout("no video paths given".into()));
    }
    Ok(paths
        .iter()
        .map(|p| {
            let name = if p.is_dir() { name_of(p) } else { stem_of(p) };
            (name, p.clone())
        })
        .collect())
}

fn name_of(p: &Path) -> String {
    p.file_name()
        .unwrap_or(p.as_os_str())
        .to_string_lossy()
        .into_owned()
}

fn stem_of(p: &Path) -> String {
    p.file_stem()
        .unwrap_or(p.as_os_str())
        .to_string_lossy()
        .into_owned()
}

#[cfg(feature = "ffmpeg")]
fn is_video(p: &Path) -> bool {
    super::ffmpeg::is_video(p)
}

#[cfg(not(feature = "ffmpeg"))]
fn is_video(p: &Path) -> bool {
    const VIDEO: [&str; 6] = ["mp4", "mov", "avi", "mkv", "webm", "m4v"];
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| VIDEO.iter().any(|x| e.eq_ignore_ascii_case(x)))
}

fn open_view(path: &Path) -> Result<Box<dyn ViewFrames>, FrameError> {
    if path.is_dir() {
        return Ok(Box::new(ImageSequence::open(path)?));
    }
    if !path.exists() {
        return Err(FrameError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
        });
    }
    #[cfg(feature = "ffmpeg")]
    {
        Ok(Box::new(super::ffmpeg::FfmpegVideo::open(path)?))
    }
    #[cfg(not(feature = "ffmpeg"))]
    {
        Err(FrameError::Layout(format!(
            "{}: video files need mvtap built with the `ffmpeg` feature",
            path.display()
        )))
    }
}
