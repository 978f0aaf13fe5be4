//! What `mvtap track` writes: the track file by extension (.npz, .csv,
//! .json; see `mvtap::track_files`) and `--overlay` videos.

use std::path::{Path, PathBuf};

use clap::Args;
use mvtap::eval::metrics::VISIBLE_THRESHOLD;
use mvtap::track_files::TrackFormat;
use mvtap::{Scene, Tracks};

/// Output options beside `--output`.
#[derive(Args, Debug, Clone)]
pub struct OutputArgs {
    /// An entry is visible when visibility x confidence exceeds this (the
    /// CSV's `visible` column, the JSON's `visible`, overlay markers).
    #[arg(long, default_value_t = VISIBLE_THRESHOLD)]
    pub threshold: f32,
    /// Also draw the tracks over the frames: DIR/<view>.mp4 through ffmpeg
    /// when it is on PATH, else DIR/<view>/frame_00000.png, ... (trails;
    /// filled markers visible, hollow occluded).
    #[arg(long)]
    pub overlay: Option<PathBuf>,
}

impl OutputArgs {
    /// Checks the output's extension and the threshold before any tracking.
    pub fn check(&self, output: &Path) -> Result<TrackFormat, String> {
        if !self.threshold.is_finite() {
            return Err(format!(
                "--threshold must be a finite number, got {}",
                self.threshold
            ));
        }
        TrackFormat::from_path(output).map_err(|e| match e {
            mvtap::Error::Input(m) => format!("--output {m}"),
            e => e.to_string(),
        })
    }

    /// Writes the tracks to `output` and the overlay, if asked for.
    pub fn write(&self, scene: &Scene, tracks: &Tracks, output: &Path) -> Result<(), String> {
        let names: Vec<String> = (0..scene.views).map(|v| scene.view_name(v)).collect();
        tracks
            .write_file(output, self.threshold, &names)
            .map_err(|e| format!("writing {}: {e}", output.display()))?;
        if let Some(dir) = &self.overlay {
            let written = super::overlay::write_overlay(scene, tracks, self.threshold, dir)?;
            for w in written {
                eprintln!("overlay: {}", w.display());
            }
        }
        Ok(())
    }
}
