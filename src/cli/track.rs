//! `mvtap track`: run a model on a scene npz and write predictions.

use std::path::PathBuf;

use clap::Args;
use mvtap::{Resolution, Scene, TrackOptions, Tracker};

use super::progress::Bar;

#[derive(Args)]
pub struct TrackArgs {
    /// Weights: a .safetensors file (MV-TAP or CoTracker3 offline).
    #[arg(long)]
    pub weights: PathBuf,
    /// Scene npz: video (V,T,H,W,3) u8, queries (V,N,3) t,x,y px,
    /// intrinsics (V,T,3,3), extrinsics (V,T,4,4) world-to-camera.
    #[arg(long)]
    pub input: PathBuf,
    /// Where to write tracks (V,T,N,2), visibility and confidence (V,T,N).
    #[arg(long)]
    pub output: PathBuf,
    /// Refinement iterations per window.
    #[arg(long, default_value_t = 4)]
    pub iters: usize,
    /// model (resize to the weights' resolution), native, or HxW.
    #[arg(long, default_value = "model")]
    pub resolution: Resolution,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(args: TrackArgs) -> Result<(), String> {
    let tracker = super::load_tracker(&args.weights)?;
    let scene = Scene::from_npz(&args.input)
        .map_err(|e| format!("reading {}: {e}", args.input.display()))?;
    let options = TrackOptions {
        iters: args.iters,
        resolution: args.resolution,
    };
    let mut bar = Bar::new(expected_encodes(&tracker, &scene), args.quiet);
    let tracks = tracker
        .track_with_observer(&scene, &options, &mut bar)
        .map_err(|e| format!("tracking {}: {e}", args.input.display()))?;
    bar.finish();
    tracks
        .write_npz(&args.output)
        .map_err(|e| format!("writing {}: {e}", args.output.display()))
}

/// Frames the encoder will see (MV-TAP encodes each real frame once).
fn expected_encodes(_tracker: &Tracker, scene: &Scene) -> u64 {
    (scene.views * scene.frames) as u64
}
