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
    /// An online session was fed frames, cameras or queries it cannot take,
    /// or used after it finished.
    #[error("online: {0}")]
    Online(#[from] OnlineError),
    /// An npz archive could not be read or written.
    #[cfg(feature = "npz")]
    #[error(transparent)]
    Npz(#[from] crate::io::npz::NpzError),
}

/// What an online session ([`crate::tracker::OnlineSession`]) refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OnlineError {
    /// A pushed frame has the wrong number of bytes.
    #[error("frame {frame}: view {view} has {found} bytes, expected {expected} ({height}x{width}x3 RGB)")]
    FrameSize {
        /// The frame's index in the stream.
        frame: usize,
        /// The view.
        view: usize,
        /// Bytes pushed.
        found: usize,
        /// Bytes of one frame of the session's size.
        expected: usize,
        /// The session's frame height.
        height: usize,
        /// The session's frame width.
        width: usize,
    },
    /// A push did not bring one frame for every view.
    #[error("frame {frame}: {found} views pushed, the session has {expected}")]
    ViewCount {
        /// The frame's index in the stream.
        frame: usize,
        /// Views pushed.
        found: usize,
        /// The session's views.
        expected: usize,
    },
    /// The session's cameras come with the frames, and a push brought none
    /// (or the other way round).
    #[error("frame {frame}: {}", camera_problem(*pushed))]
    Cameras {
        /// The frame's index in the stream.
        frame: usize,
        /// Whether cameras were pushed.
        pushed: bool,
    },
    /// Queries were added after the first window ran: the refiner attends
    /// over all queries, so a new one would change results already final.
    #[error("queries must be added before the first window runs (frame {first_window_frame} was pushed): every window's refiner attends over all queries, so a new one would change tracks already returned")]
    LateQuery {
        /// The frame whose push ran the first window.
        first_window_frame: usize,
    },
    /// A query added for a frame already pushed, to a tracker that starts
    /// each point at its query frame (the weight-free tracker online).
    #[error("a query at frame {query_frame} was added after {pushed} frames were pushed: queries are accepted until their frame is pushed")]
    QueryFramePassed {
        /// The query's frame.
        query_frame: usize,
        /// Frames pushed when it was added.
        pushed: usize,
    },
    /// `push`, `add_queries` or `finish` after `finish`.
    #[error("the session has finished")]
    Finished,
    /// `finish` before any frame was pushed.
    #[error("finish: no frames were pushed")]
    NoFrames,
    /// The tracker has no online mode.
    #[error("{tracker} has no online mode")]
    Unsupported {
        /// The tracker's name.
        tracker: String,
    },
}

fn camera_problem(pushed: bool) -> &'static str {
    if pushed {
        "cameras pushed to a session whose cameras are fixed at setup"
    } else {
        "the session takes cameras with every frame and none were pushed"
    }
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
            | Error::Packed { .. }
            | Error::Checkpoint(_) => ErrorKind::Format,
            Error::Frames(crate::io::frames::FrameError::Decode { .. }) => ErrorKind::Format,
            Error::Frames(crate::io::frames::FrameError::Layout(_)) => ErrorKind::Input,
            Error::Frames(_) => ErrorKind::Io,
            Error::Online(OnlineError::Unsupported { .. }) => ErrorKind::Argument,
            Error::Online(_) => ErrorKind::Input,
            #[cfg(feature = "npz")]
            Error::Npz(_) => ErrorKind::Format,
        }
    }
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
