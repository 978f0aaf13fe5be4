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

    /// Refuses an `--output` that is one of `inputs` (flag, path), and an
    /// `--overlay` folder that is an input folder, lies inside one or holds
    /// an input (its per-view files and folders could replace it).
    pub fn check_inputs(&self, output: &Path, inputs: &[(&str, &Path)]) -> Result<(), String> {
        use mvtap::io::output::{is_within, same_path};
        for (name, input) in inputs {
            if same_path(output, input) {
                return Err(format!(
                    "--output {} is the input {name} {}: writing it would destroy the input; choose another path",
                    output.display(),
                    input.display()
                ));
            }
            if let Some(dir) = &self.overlay {
                if is_within(dir, input) || is_within(input, dir) {
                    return Err(format!(
                        "--overlay {} overlaps the input {name} {}: its per-view files could replace input files; choose a folder of its own",
                        dir.display(),
                        input.display()
                    ));
                }
            }
        }
        Ok(())
    }

    /// Writes the tracks to `output` and the overlay, if asked for: the
    /// overlay is drawn first (beside its target), then the track file is
    /// written, then the overlay moved into place, so that a failure
    /// leaves neither a new track file nor a half overlay.
    pub fn write(&self, scene: &Scene, tracks: &Tracks, output: &Path) -> Result<(), String> {
        let names: Vec<String> = (0..scene.views).map(|v| scene.view_name(v)).collect();
        let staged = match &self.overlay {
            Some(dir) => Some(super::overlay::stage_overlay(
                scene,
                tracks,
                self.threshold,
                dir,
            )?),
            None => None,
        };
        tracks
            .write_file(output, self.threshold, &names)
            .map_err(|e| match e {
                // The library's messages already name the file.
                mvtap::Error::Io { .. } | mvtap::Error::Npz(_) => e.to_string(),
                e => format!("writing {}: {e}", output.display()),
            })?;
        if let Some(staged) = staged {
            for w in staged.commit()? {
                eprintln!("overlay: {}", w.display());
            }
        }
        Ok(())
    }
}
