//! The library's error type.

use std::path::PathBuf;

/// Everything that can go wrong loading weights or tracking a scene.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// A weight file is malformed (header, offsets, dtype).
    #[error("weights: {0}")]
    WeightFormat(String),
    /// A tensor the model needs is absent from the weights.
    #[error("weights: tensor `{name}` is missing")]
    MissingTensor {
        /// The tensor's state-dict name.
        name: String,
    },
    /// A tensor has a shape other than the configuration implies.
    #[error("weights: tensor `{name}` has shape {found:?}, expected {expected:?}")]
    TensorShape {
        /// The tensor's state-dict name.
        name: String,
        /// The shape the configuration implies.
        expected: Vec<usize>,
        /// The shape in the weights.
        found: Vec<usize>,
    },
    /// A tensor has a dtype the engine cannot convert.
    #[error("weights: tensor `{name}` has dtype {dtype}, expected F32, F16, BF16 or F64")]
    TensorDtype {
        /// The tensor's state-dict name.
        name: String,
        /// Its element type as the file names it.
        dtype: String,
    },
    /// A prepacked weight file was refused (other kernel layout version,
    /// damaged data, another configuration, a packed tensor that does not
    /// fit).
    #[error("{}: {source}", path.display())]
    Packed {
        /// The file (empty for one held in memory).
        path: PathBuf,
        /// Why.
        #[source]
        source: crate::io::safetensors::PackedFileError,
    },
    /// The model configuration is inconsistent.
    #[error("config: {0}")]
    Config(String),
    /// The scene handed to the tracker is invalid (shapes, values, cameras).
    #[error("input: {0}")]
    Input(String),
    /// The observer asked the tracker to stop.
    #[error("cancelled")]
    Cancelled,
    /// A PyTorch checkpoint could not be read.
    #[error("checkpoint: {0}")]
    Checkpoint(#[from] crate::io::torch::CheckpointError),
    /// Frames could not be read (a frame folder, a video file, a stream).
    #[error(transparent)]
    Frames(#[from] crate::io::frames::FrameError),
    /// An npz archive could not be read or written.
    #[cfg(feature = "npz")]
    #[error(transparent)]
    Npz(#[from] crate::io::npz::NpzError),
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
