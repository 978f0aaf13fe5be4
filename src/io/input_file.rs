//! The error of the user-facing input files (camera calibrations, query
//! lists): what is wrong, in which file, and where in it.

use std::fmt;
use std::path::{Path, PathBuf};

/// A problem in a camera or query file: the file, the line (1-based) or
/// the view it concerns, and the message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputFileError {
    /// The file (or folder) read.
    pub path: PathBuf,
    /// The line, 1-based, when the problem sits on one.
    pub line: Option<usize>,
    /// What is wrong (names the view and frame where it concerns one).
    pub message: String,
}

impl InputFileError {
    /// An error about `path` as a whole.
    pub fn new(path: &Path, message: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            line: None,
            message: message.into(),
        }
    }

    /// An error at `line` (1-based) of `path`.
    pub fn at(path: &Path, line: usize, message: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            line: Some(line),
            message: message.into(),
        }
    }

    /// The same error at `line`, unless it already names one.
    pub fn or_line(mut self, line: usize) -> Self {
        self.line.get_or_insert(line);
        self
    }
}

impl fmt::Display for InputFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{l}: {}", self.path.display(), self.message),
            None => write!(f, "{}: {}", self.path.display(), self.message),
        }
    }
}

impl std::error::Error for InputFileError {}

/// Reads a text file, the error naming it.
pub(crate) fn read_text(path: &Path) -> Result<String, InputFileError> {
    std::fs::read_to_string(path).map_err(|e| InputFileError::new(path, e.to_string()))
}
