//! `--video` / `--views`: frames from folders or video files instead of a
//! scene npz (`mvtap track`).

use std::path::PathBuf;
use std::sync::Arc;

use clap::Args;
use mvtap::io::frames;
use mvtap::{FrameSource, OwnedScene};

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
    /// (e.g. cam0,cam2) [default: all, in natural name order].
    #[arg(long, value_delimiter = ',', requires = "video")]
    pub views: Option<Vec<String>>,
}

impl VideoArgs {
    /// Opens the views (every frame header is read; frames are decoded
    /// later, as the tracker asks for them).
    pub fn open(&self) -> Result<Arc<dyn FrameSource>, String> {
        let views = frames::open(&self.video, self.views.as_deref())
            .map_err(|e| format!("--video: {e}"))?;
        Ok(Arc::new(views))
    }

    /// The scene to track: the frames of --video with queries and cameras
    /// from their own flags. Those flags are not part of this build yet,
    /// so after checking the frames this says what is missing; the library
    /// path is [`mvtap::Scene::streamed`].
    pub fn scene(&self) -> Result<OwnedScene, String> {
        let source = self.open()?;
        Err(format!(
            "--video needs --queries (and --cameras for the camera-aware model and triangulation), which this build does not have yet; the frames were read fine ({} views x {} frames, {}x{}). Until then pack the scene into an npz for --input, or build the scene with mvtap::Scene::streamed from the library",
            source.views(),
            source.frames(),
            source.width(),
            source.height()
        ))
    }
}
