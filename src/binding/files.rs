//! The library's file readers as every binding offers them beside
//! tracking: frames (folders of PNG/JPEG, video files), cameras (COLMAP,
//! OpenCV YAML, mvtap JSON) and queries (CSV, JSON), each read into the
//! flat arrays [`super::SceneArrays`] takes, with their shapes.
//!
//! Camera and query files name views (and COLMAP also frame files), so
//! they are read against a [`ClipLayout`]: the view and frame names of a
//! clip's frames ([`ClipLayout::open`], which decodes nothing), or views
//! numbered `0`, `1`, ... for a video already in memory
//! ([`ClipLayout::numbered`]).

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::io::cameras::{self, CameraRequest, InputFileError};
use crate::io::frames::{self, MultiView};
use crate::io::queries::{self, QueryRequest};
use crate::FrameSource;

use super::array_len;

pub use crate::io::cameras::CameraArrays;
pub use crate::io::queries::Queries;

/// The names and sizes of a clip's views and frames, which camera and
/// query files are matched against.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClipLayout {
    /// View names in view order (frame folder names, video file stems, or
    /// `0`, `1`, ...).
    pub views: Vec<String>,
    /// Per view, the frame file names in frame order (empty when the
    /// frames have no names: video files, arrays).
    pub frame_files: Vec<Vec<String>>,
    /// Frames T per view.
    pub frames: usize,
    /// Frame height H in pixels.
    pub height: usize,
    /// Frame width W in pixels.
    pub width: usize,
}

/// A clip's frames read into memory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VideoArrays {
    /// What was read: view names, frame names, sizes.
    pub layout: ClipLayout,
    /// `[V][T][H][W][3]` RGB bytes.
    pub video: Vec<u8>,
}

impl ClipLayout {
    /// Views named `0`, `1`, ... with unnamed frames (a video in memory,
    /// an npz scene).
    pub fn numbered(views: usize, frames: usize, height: usize, width: usize) -> Self {
        Self {
            views: (0..views).map(|v| v.to_string()).collect(),
            frame_files: Vec::new(),
            frames,
            height,
            width,
        }
    }

    /// The layout of the frames at `paths` (as [`read_video`] takes them),
    /// without decoding them.
    pub fn open(paths: &[PathBuf], select: Option<&[String]>) -> Result<Self> {
        Ok(Self::of(&frames::open(paths, select)?))
    }

    fn of(views: &MultiView) -> Self {
        Self {
            views: views.names().to_vec(),
            frame_files: (0..views.views()).map(|v| views.frame_names(v)).collect(),
            frames: views.frames(),
            height: views.height(),
            width: views.width(),
        }
    }
}

/// Reads every frame at `paths` into memory: one folder of view
/// subfolders (or of video files), or one frame folder / video file per
/// view; `select` picks views by name, in its order (see
/// [`crate::io::frames::open`]). Video files are decoded by `ffmpeg`.
pub fn read_video(paths: &[PathBuf], select: Option<&[String]>) -> Result<VideoArrays> {
    let views = frames::open(paths, select)?;
    let layout = ClipLayout::of(&views);
    let (v, t, h, w) = (
        layout.views.len(),
        layout.frames,
        layout.height,
        layout.width,
    );
    let len = array_len("video", "V*T*H*W*3", &[v, t, h, w, 3])?;
    let frame = h * w * 3;
    let mut video = vec![0u8; len];
    if frame > 0 {
        for (i, out) in video.chunks_exact_mut(frame).enumerate() {
            views.read_frame(i / t, i % t, out)?;
        }
    }
    Ok(VideoArrays { layout, video })
}

/// Reads the cameras at `path` (a COLMAP text model folder, an OpenCV YAML
/// folder or an mvtap JSON file, detected by content) for the views and
/// frames of `layout`: `[V][T][3][3]` intrinsics and `[V][T][4][4]`
/// world-to-camera extrinsics.
pub fn read_cameras(path: &Path, layout: &ClipLayout) -> Result<CameraArrays> {
    exists(path)?;
    let request = CameraRequest {
        views: &layout.views,
        frame_files: &layout.frame_files,
        frames: layout.frames,
        image_size: Some((layout.width, layout.height)),
    };
    cameras::read_cameras(path, &request).map_err(input)
}

/// Reads the queries at `path` (CSV with a header `view,t,x,y[,point]`, or
/// JSON) for the views of `layout`: `[V][N][3]` (t, x, y), t = T where a
/// point is not queried in a view.
pub fn read_queries(path: &Path, layout: &ClipLayout) -> Result<Queries> {
    exists(path)?;
    let request = QueryRequest {
        views: &layout.views,
        frames: layout.frames,
        width: layout.width,
        height: layout.height,
    };
    queries::read_queries(path, &request).map_err(input)
}

/// A missing file is an I/O error (what a caller reports as "not found"),
/// not a problem in the file's contents.
fn exists(path: &Path) -> Result<()> {
    if path.exists() {
        return Ok(());
    }
    Err(Error::Io {
        path: path.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
    })
}

/// What a camera or query file holds is the caller's input; the message
/// names the file and the line.
fn input(e: InputFileError) -> Error {
    Error::Input(e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ErrorKind;

    /// A fresh folder under the system temp dir.
    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("mvtap-binding-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// Two views of three 4x5 PNG frames whose pixels encode (view, frame, x, y).
    fn frame_folders(dir: &Path) -> Vec<u8> {
        let (t, h, w) = (3usize, 4usize, 5usize);
        let mut expected = Vec::new();
        for (vi, view) in ["cam0", "cam1"].iter().enumerate() {
            let folder = dir.join(view);
            std::fs::create_dir_all(&folder).unwrap();
            for f in 0..t {
                let mut img = image::RgbImage::new(w as u32, h as u32);
                for (x, y, p) in img.enumerate_pixels_mut() {
                    *p = image::Rgb([(vi * 100 + f) as u8, (x * 10) as u8, (y * 10 + 1) as u8]);
                }
                img.save(folder.join(format!("{f}.png"))).unwrap();
                expected.extend_from_slice(img.as_raw());
            }
        }
        expected
    }

    #[test]
    fn frames_are_read_in_view_and_frame_order() {
        let dir = scratch("video");
        let expected = frame_folders(&dir);
        let dirs = [dir.clone()];
        let out = read_video(&dirs, None).unwrap();
        assert_eq!(out.layout.views, ["cam0", "cam1"]);
        assert_eq!(
            (out.layout.frames, out.layout.height, out.layout.width),
            (3, 4, 5)
        );
        assert_eq!(out.layout.frame_files[1], ["0.png", "1.png", "2.png"]);
        assert_eq!(out.video, expected);
        // The layout alone matches what was read.
        assert_eq!(ClipLayout::open(&dirs, None).unwrap(), out.layout);
        // One view picked by name.
        let one = read_video(&dirs, Some(&["cam1".to_string()])).unwrap();
        assert_eq!(one.video, expected[expected.len() / 2..]);
        let e = read_video(&[dir.join("missing")], None).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Io, "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn cameras_and_queries_are_read_against_the_layout() {
        let dir = scratch("files");
        let layout = ClipLayout::numbered(2, 3, 48, 64);
        let cams = dir.join("cameras.json");
        let cam = |tx: f64| {
            serde_json::json!({
                "K": [[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]],
                "R": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                "t": [tx, 0.0, 4.0],
            })
        };
        let json = serde_json::json!({
            "convention": "world_to_camera",
            "views": { "0": cam(0.0), "1": cam(-1.0) },
        });
        std::fs::write(&cams, json.to_string()).unwrap();
        let c = read_cameras(&cams, &layout).unwrap();
        assert_eq!((c.views, c.frames), (2, 3));
        assert_eq!(c.intrinsics.len(), 2 * 3 * 9);
        assert_eq!(c.extrinsics.len(), 2 * 3 * 16);
        // View 1's translation x, every frame.
        assert!(c.extrinsics[3 * 16..]
            .chunks_exact(16)
            .all(|e| e[3] == -1.0 && e[11] == 4.0));

        let q = dir.join("queries.csv");
        std::fs::write(&q, "view,t,x,y\n0,0,10,20\n1,2,5.5,6\n").unwrap();
        let got = read_queries(&q, &layout).unwrap();
        assert_eq!(got.points, 1);
        assert_eq!(got.queries, [0.0, 10.0, 20.0, 2.0, 5.5, 6.0]);

        // Bad contents are input errors naming the file and line; a
        // missing file is an I/O error.
        std::fs::write(&q, "view,t,x,y\n0,9,10,20\n").unwrap();
        let e = read_queries(&q, &layout).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Input);
        assert!(e.to_string().contains("queries.csv:2"), "{e}");
        let e = read_cameras(&dir.join("nope.json"), &layout).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Io, "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
