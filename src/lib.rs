//! mvtap: tracking points through multi-view video in pure Rust.
//!
//! The crate runs MV-TAP (multi-view, camera-aware) and CoTracker3 offline
//! (single view) on the CPU. See `README.md` for conventions: pixel centres
//! at integers, points as (x, y), world-to-camera extrinsics.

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
