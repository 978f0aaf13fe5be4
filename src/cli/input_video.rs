//! `--video` / `--views`: frames from folders or video files instead of a
//! scene npz (`mvtap track`).

use std::path::PathBuf;
use std::sync::Arc;

use clap::Args;
use mvtap::io::frames;
use mvtap::{FrameSource, OwnedScene, Scene, Video};

use super::input_cameras::SceneNames;

/// Where the frames come from when they are not in a scene npz.
#[derive(Args, Debug, Clone, Default)]
pub struct VideoArgs {
    /// Frames instead of --input: a folder with one subfolder of PNG/JPEG
    /// frames per view (natural name order: 2.png before 10.png), a folder
    /// of video files, or one video file / frame folder per view (repeat
    /// --video). Video files are decoded by ffmpeg (must be on PATH).
    #[arg(long)]
    pub video: Vec<PathBuf>,
    /// Which views, in this order, by folder name or video file stem
    /// (e.g. cam0,cam2; repeat --views for a name that holds a comma)
    /// [default: all, in natural name order].
    #[arg(long, requires = "video")]
    pub views: Option<Vec<String>>,
}

impl VideoArgs {
    /// The scene to track: the frames of --video, with no queries or
    /// cameras yet (`CameraQueryArgs::apply` adds them), and the names
    /// camera and query files are matched against (view folder or file
    /// names; frame file names of frame folders).
    pub fn scene(&self) -> Result<(OwnedScene, SceneNames), String> {
        let views = frames::open(&self.video, self.views.as_deref())
            .map_err(|e| format!("--video: {e}"))?;
        let names = SceneNames {
            views: views.names().to_vec(),
            frame_files: (0..views.views()).map(|v| views.frame_names(v)).collect(),
        };
        let source: Arc<dyn FrameSource> = Arc::new(views);
        let scene = Scene {
            views: source.views(),
            frames: source.frames(),
            height: source.height(),
            width: source.width(),
            points: 0,
            video: Video::Stream(source),
            queries: Vec::new(),
            intrinsics: None,
            extrinsics: None,
            distortion: None,
        };
        Ok((scene, names))
    }
}
