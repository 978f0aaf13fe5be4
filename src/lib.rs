//! mvtap: tracking points through multi-view video in pure Rust.
//!
//! Given synchronised videos from calibrated cameras and query points,
//! mvtap returns each point's 2D track, visibility and confidence in every
//! view. It runs **MV-TAP** (multi-view, camera-aware) and **CoTracker3
//! offline** (single view) from their released weights, and a weight-free
//! tracker (Lucas-Kanade in each view, triangulation across the cameras and
//! a fitted occlusion model), on the CPU, without Python or a GPU.
//!
//! # The layers
//!
//! Data flows one way, and the modules import only the layers before them:
//! file formats ([`io`], [`weights`], [`checkpoint`]) -> the network's
//! modules (`model`) -> the weight-free parts ([`klt`], [`geometry`],
//! [`lift`], [`occlusion`], [`synth`]) -> the method layer ([`tracker`]:
//! a [`Scene`] in, [`Tracks`] out) -> scoring ([`eval`]) -> the shells: the
//! `mvtap` binary, and [`binding`], the one core that the C ABI, the
//! WebAssembly module and the Python package share.
//!
//! # The main types
//!
//! * [`PointTracker`]: the method trait (`track(scene, options,
//!   observer)`), with an [`Observer`] for progress and cancellation;
//! * [`Tracker`]: MV-TAP or CoTracker3 offline, built from a
//!   `.safetensors` file or a PyTorch checkpoint;
//!   [`tracker::WeightFree`]: the tracker that needs no weights;
//! * [`Scene`]: frames (borrowed, owned or streamed through a
//!   [`FrameSource`]), queries and cameras; [`Tracks`]: the output, flat
//!   (V, T, N, 2) positions and (V, T, N) visibility and confidence;
//! * [`TrackOptions`]: iterations, [`Resolution`], [`Precision`];
//! * [`binding::Engine`]: a tracker opened from a path, bytes or
//!   "weight-free", for language bindings;
//! * [`Error`] with its [`ErrorKind`].
//!
//! Conventions: pixel centres at integer coordinates, points as (x, y),
//! world-to-camera extrinsics (OpenCV axes), raw probabilities (the MV-TAP
//! evaluation counts a point visible when visibility x confidence > 0.6).
//!
//! # Example
//!
//! A generated scene ([`synth`], exact ground truth), tracked with no
//! weights, and the bundled tiny fixture tracked by the learned model:
//!
//! ```
//! use mvtap::synth::{generate, SynthParams};
//! use mvtap::tracker::{NoObserver, WeightFree};
//! use mvtap::{PointTracker, Resolution, Scene, TrackOptions, Tracker};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let generated = generate(&SynthParams {
//!     views: 3, frames: 8, height: 64, width: 96, points: 16, supersample: 1,
//!     ..SynthParams::default()
//! })?;
//! let scene = generated.scene();
//! let tracks = WeightFree::default().track(&scene, &TrackOptions::default(), &mut NoObserver)?;
//! assert_eq!(tracks.tracks.len(), 3 * 8 * 16 * 2);
//! // Visibility is a probability, confidence too.
//! assert!(tracks.visibility.iter().all(|p| (0.0..=1.0).contains(p)));
//!
//! let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/mvtap_tiny");
//! let model: Box<dyn PointTracker> =
//!     Box::new(Tracker::from_file(format!("{fixture}/weights.safetensors").as_ref())?);
//! let scene = Scene::from_npz(format!("{fixture}/input.npz").as_ref())?;
//! let options = TrackOptions { resolution: Resolution::Native, ..TrackOptions::default() };
//! let tracks = model.track(&scene, &options, &mut NoObserver)?;
//! assert_eq!((tracks.views, tracks.frames, tracks.points), (scene.views, scene.frames, scene.points));
//! # Ok(())
//! # }
//! ```
//!
//! # Features
//!
//! `threads` (rayon), `mmap` (memory-mapped weights), `torch` (PyTorch
//! checkpoints) and `cli` (the binary, with `files`: camera, query and
//! track files and frame folders; `ffmpeg`: video files; `npz`;
//! `datasets`) are on by default. With `--no-default-features` the numeric
//! core builds for `wasm32-unknown-unknown`.

#![warn(missing_docs)]

pub mod binding;
pub mod checkpoint;
pub mod config;
mod error;
pub mod eval;
pub mod geometry;
pub mod io;
pub mod klt;
pub mod lift;
pub mod model;
pub mod occlusion;
mod scene;
pub mod synth;
#[cfg(feature = "files")]
pub mod track_files;
pub mod tracker;
pub mod weights;

pub use error::{Error, ErrorKind, Result};
pub use io::frames::{FrameSource, Video};
pub use scene::{OwnedScene, Scene, Tracks};
pub use tracker::{
    fast_unit, Observer, PointTracker, Precision, Resolution, TrackOptions, Tracker,
};

/// The README's Rust examples, compiled and run by `cargo test --doc`.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
