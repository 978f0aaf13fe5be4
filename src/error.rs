//! The library's error type.

use std::path::PathBuf;

/// Everything that can go wrong loading weights or tracking a scene.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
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
    /// The model configuration is inconsistent.
    #[error("config: {0}")]
    Config(String),
    /// The scene's arrays do not have the sizes its dimensions imply (or a
    /// dimension is zero); the message names the array and both sizes.
    #[error("input: {0}")]
    Shape(String),
    /// A value of the scene is not finite or out of range (a query outside
    /// the frame or the video); the message names the entry.
    #[error("input: {0}")]
    Value(String),
    /// The scene's cameras are missing where needed, given by halves, or
    /// invalid (singular intrinsics, non-rigid extrinsics, bad distortion).
    #[error("input: {0}")]
    Camera(String),
    /// Any other invalid input handed to a tracker or a stage (a resolution
    /// the model cannot run at, settings out of range, tracks that do not
    /// match their scene).
    #[error("input: {0}")]
    Input(String),
    /// An option has a value the library does not accept.
    #[error("{option} {reason}")]
    InvalidOption {
        /// The option as the caller names it (`options.iters`, `--grid`).
        option: String,
        /// What is wrong with its value.
        reason: String,
    },
    /// Sizes whose product (an array's length) leaves the address space.
    #[error("{what}: {formula} = {product} overflows the address space")]
    SizeOverflow {
        /// The array.
        what: String,
        /// How its length is formed (`V*T*H*W*3`).
        formula: String,
        /// The factors as given, `2*4294967295*...`.
        product: String,
    },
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

/// What kind of failure an [`Error`] is, for bindings that map errors to
/// status codes or exception classes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// A file could not be read or written.
    Io,
    /// Weights, a checkpoint or another file is malformed or unknown.
    Format,
    /// The scene (shapes, values, cameras, queries) is invalid.
    Input,
    /// An option has a value the library does not accept.
    Argument,
    /// The caller asked the run to stop.
    Cancelled,
}

impl Error {
    /// The kind of failure.
    pub fn kind(&self) -> ErrorKind {
        match self {
            Error::Io { .. } => ErrorKind::Io,
            Error::Checkpoint(crate::io::torch::CheckpointError::Io { .. }) => ErrorKind::Io,
            Error::Shape(_) | Error::Value(_) | Error::Camera(_) | Error::Input(_) => {
                ErrorKind::Input
            }
            Error::InvalidOption { .. } | Error::SizeOverflow { .. } => ErrorKind::Argument,
            Error::Cancelled => ErrorKind::Cancelled,
            Error::WeightFormat(_)
            | Error::MissingTensor { .. }
            | Error::TensorShape { .. }
            | Error::TensorDtype { .. }
            | Error::Config(_)
            | Error::Checkpoint(_) => ErrorKind::Format,
            Error::Frames(crate::io::frames::FrameError::Decode { .. }) => ErrorKind::Format,
            Error::Frames(crate::io::frames::FrameError::Layout(_)) => ErrorKind::Input,
            Error::Frames(_) => ErrorKind::Io,
            #[cfg(feature = "npz")]
            Error::Npz(_) => ErrorKind::Format,
        }
    }
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
