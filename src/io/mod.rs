//! File formats: npz scenes and predictions.

#[cfg(feature = "npz")]
pub mod npz;
