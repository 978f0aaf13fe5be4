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
            let find = |name: &str| candidates.iter().find(|(n, _)| n == name);
            let mut out = Vec::with_capacity(names.len());
            for given in names {
                // A name that is a view's whole name (commas and all) is that
                // view; otherwise the text is a comma-separated list.
                let parts: Vec<&str> = if find(given).is_some() {
                    vec![given.as_str()]
                } else {
                    given.split(',').map(str::trim).collect()
                };
                for name in parts {
                    let Some(c) = find(name) else {
                        let have: Vec<&str> = candidates.iter().map(|(n, _)| n.as_str()).collect();
                        return Err(FrameError::Layout(format!(
                            "--views: no view named {name} (there are: {})",
                            have.join(", ")
                        )));
                    };
                    out.push(c.clone());
                }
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
            let images: Vec<&PathBuf> = entries
                .iter()
                .filter(|p| p.is_file() && is_image(p))
                .collect();
            // View folders (or videos) beside loose frames: which is meant
            // cannot be told, and guessing gives a silently wrong rig.
            let views_beside = subdirs
                .iter()
                .filter(|d| sorted_entries(d).is_ok_and(|e| e.iter().any(|p| is_image(p))))
                .map(|p| p.as_path())
                .chain(videos.iter().map(|p| p.as_path()))
                .next();
            if let (Some(view), Some(frame)) = (views_beside, images.first()) {
                return Err(FrameError::Layout(format!(
                    "{}: holds both views ({}) and loose frames ({}): move the frames into a view folder, or give the view folders with --video",
                    dir.display(),
                    view.file_name().unwrap_or_default().to_string_lossy(),
                    frame.file_name().unwrap_or_default().to_string_lossy()
                )));
            }
            let images = !images.is_empty();
            if !subdirs.is_empty() && !images {
                return subdirs.into_iter().map(|p| Ok((name_of(&p)?, p))).collect();
            }
            if !videos.is_empty() && !images {
                return videos.into_iter().map(|p| Ok((stem_of(&p)?, p))).collect();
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
    paths
        .iter()
        .map(|p| {
            let name = if p.is_dir() { name_of(p)? } else { stem_of(p)? };
            Ok((name, p.clone()))
        })
        .collect()
}

/// The name a view takes from its folder: the folder's own name, after
/// resolving `.`, `..` and links (`cams/cam0/..` is `cams`), never the
/// whole path; it must be UTF-8 (two names that differ only in bytes that
/// are not would otherwise read the same).
fn name_of(p: &Path) -> Result<String, FrameError> {
    component(p, p.file_name())
}

/// The name a view takes from its video file: the file's stem.
fn stem_of(p: &Path) -> Result<String, FrameError> {
    component(p, p.file_stem())
}

fn component(p: &Path, part: Option<&std::ffi::OsStr>) -> Result<String, FrameError> {
    let resolved;
    let part = match part {
        Some(part) if part != ".." && part != "." => part,
        _ => {
            resolved = p.canonicalize().map_err(|source| FrameError::Io {
                path: p.to_path_buf(),
                source,
            })?;
            resolved.file_name().ok_or_else(|| {
                FrameError::Layout(format!(
                    "{}: a view needs a named folder or file",
                    p.display()
                ))
            })?
        }
    };
    part.to_str().map(str::to_owned).ok_or_else(|| {
        FrameError::Layout(format!(
            "{}: the view's name is not UTF-8; rename the folder or file",
            p.display()
        ))
    })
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
