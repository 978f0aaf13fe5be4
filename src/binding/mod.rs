//! What every language binding needs, in one place: the C ABI, the wasm
//! module and the Python package are thin shells over this module (they
//! convert their own types, call, and convert back).
//!
//! * [`Engine`]: a tracker opened from a file, from bytes, or weight-free,
//!   behind one type whatever it runs;
//! * [`SceneArrays`]: a scene from flat borrowed arrays, every size checked
//!   (overflow included) before the library reads them;
//! * [`RunOptions`]: the options a binding passes, checked once;
//! * [`OnlineArrays`], [`OnlineStream`]: online tracking over flat arrays
//!   ([`Engine::online`]), a stream that owns what it needs so a binding's
//!   handle can hold it;
//! * [`Progress`]: (done, total) events whose total is known from the
//!   first one, with cancellation;
//! * [`files`] (feature `files`): the frame, camera and query readers,
//!   into the flat arrays [`SceneArrays`] takes;
//! * [`crate::ErrorKind`]: what a binding reports for an error (a C status
//!   code, a Python exception class).
//!
//! ```
//! use mvtap::binding::{Engine, RunOptions, SceneArrays};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let scene = mvtap::synth::generate(&mvtap::synth::SynthParams {
//!     views: 2, frames: 6, height: 48, width: 64, points: 8, supersample: 1,
//!     ..Default::default()
//! })?;
//! let arrays = SceneArrays {
//!     intrinsics: Some(&scene.intrinsics),
//!     extrinsics: Some(&scene.extrinsics),
//!     ..SceneArrays::new(2, 6, 48, 64, &scene.video, Some(&scene.queries))
//! };
//! let engine = Engine::weight_free();
//! let tracks = engine.track(&arrays.scene()?, &RunOptions::default(), &mut |_| false)?;
//! assert_eq!(tracks.tracks.len(), 2 * 6 * 8 * 2);
//! # Ok(())
//! # }
//! ```

mod engine;
#[cfg(feature = "files")]
pub mod files;
mod online;
mod options;
mod progress;
mod scene;

pub use engine::Engine;
pub use online::{FrameCameraArrays, OnlineArrays, OnlineStream};
pub use options::{
    RunOptions, PRECISION_EXACT, PRECISION_FAST, RESOLUTION_FIXED, RESOLUTION_MODEL,
    RESOLUTION_NATIVE,
};
pub use progress::Progress;
pub use scene::{array_len, SceneArrays};
