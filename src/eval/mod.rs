//! Evaluation: TAP-Vid metrics under the MV-TAP protocol, view sampling, and
//! (with the `datasets` feature) readers for the paper's benchmarks.
//!
//! * [`metrics`]: pure functions on slices, matching the reference
//!   `compute_tapvid_metrics` / `eval_batch`;
//! * [`agreement`]: how far two runs on one scene land apart (fast vs exact);
//! * [`view_sampling`]: `fps`, `nearest` and `random` choice of K views;
//! * [`scene`] (feature `npz`): ground truth and predictions as npz files;
//! * [`scene_dir`] (feature `npz`): the quality table on a folder of scene files;
//! * [`datasets`] (feature `datasets`): DexYCB, Panoptic Studio, Harmony4D,
//!   Kubric and `mvtap synth` folders turned into [`scene::BenchmarkScene`]s.

pub mod agreement;
pub mod metrics;
// Development tooling behind `mvtap quality` (seed tables, the occlusion
// model's fitting, markdown tables): public for the command line, tests
// and examples, not part of the documented, stable API.
#[doc(hidden)]
pub mod quality;
pub mod view_sampling;

#[cfg(feature = "datasets")]
pub mod benchmark;
#[cfg(feature = "datasets")]
pub mod datasets;

#[cfg(feature = "npz")]
pub mod scene;
#[cfg(feature = "npz")]
pub mod scene_dir;

pub use agreement::Agreement;
pub use metrics::{evaluate, evaluate_scene, EvalInput, MetricOptions, Metrics, SceneReport};
pub use view_sampling::{sample_views, Sampling};
