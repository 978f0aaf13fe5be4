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

/// The largest text input read (camera files, query lists, track files):
/// far above any real calibration or query list, far below what would
/// exhaust memory (`/dev/zero` given as a query file stops here).
pub const MAX_TEXT_BYTES: u64 = 256 << 20;

/// Reads at most `limit` bytes of `path`; a longer file (or an endless
/// one) is an error naming the limit, not an allocation of its size.
pub fn read_bytes_limited(path: &Path, limit: u64) -> Result<Vec<u8>, InputFileError> {
    use std::io::Read;
    let fail = |e: std::io::Error| InputFileError::new(path, e.to_string());
    let file = std::fs::File::open(path).map_err(fail)?;
    let mut bytes = Vec::new();
    file.take(limit + 1).read_to_end(&mut bytes).map_err(fail)?;
    if bytes.len() as u64 > limit {
        return Err(InputFileError::new(
            path,
            format!(
                "the file is larger than the {} MiB this input may have",
                limit >> 20
            ),
        ));
    }
    Ok(bytes)
}

/// Text of `bytes` as a UTF-8 text input: a leading byte-order mark is
/// dropped (spreadsheets write one), anything not UTF-8 is an error at the
/// line where it starts.
pub fn text_of(path: &Path, bytes: Vec<u8>) -> Result<String, InputFileError> {
    let bytes = match bytes.strip_prefix(b"\xEF\xBB\xBF") {
        Some(rest) => rest.to_vec(),
        None => bytes,
    };
    String::from_utf8(bytes).map_err(|e| {
        let valid = e.utf8_error().valid_up_to();
        let line = e.as_bytes()[..valid]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        InputFileError::at(path, line, "the text is not UTF-8")
    })
}

/// Reads a text file (at most [`MAX_TEXT_BYTES`], BOM dropped), the error
/// naming it.
pub fn read_text(path: &Path) -> Result<String, InputFileError> {
    text_of(path, read_bytes_limited(path, MAX_TEXT_BYTES)?)
}

/// `x` as f32, or a message when a finite value is out of f32's range
/// (it would read as infinity, or a non-zero value as 0).
pub fn finite_f32(x: f64) -> Result<f32, String> {
    let y = x as f32;
    if !x.is_finite() || y.is_infinite() || (x != 0.0 && y == 0.0) {
        return Err(format!(
            "{x} is not a finite number within f32's range (magnitude {:e} to {:e})",
            f32::MIN_POSITIVE,
            f32::MAX
        ));
    }
    Ok(y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_inputs_drop_a_bom_and_refuse_what_is_too_long_or_not_utf8() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("q.csv");
        std::fs::write(&p, b"\xEF\xBB\xBFview,t,x,y\n").unwrap();
        assert_eq!(read_text(&p).unwrap(), "view,t,x,y\n");
        std::fs::write(&p, vec![b'a'; 100]).unwrap();
        let e = read_bytes_limited(&p, 10).unwrap_err();
        assert!(e.message.contains("larger than"), "{e}");
        std::fs::write(&p, b"ok\nbad \xff\n").unwrap();
        assert_eq!(read_text(&p).unwrap_err().line, Some(2));
        #[cfg(unix)]
        {
            let e = read_bytes_limited(Path::new("/dev/zero"), 1 << 20).unwrap_err();
            assert!(e.message.contains("larger than"), "{e}");
        }
    }

    #[test]
    fn floats_out_of_f32_range_are_refused() {
        assert_eq!(finite_f32(1.5).unwrap(), 1.5);
        assert!(finite_f32(1e39).is_err());
        assert!(finite_f32(-1e39).is_err());
        assert!(finite_f32(1e-50).is_err());
        assert!(finite_f32(f64::NAN).is_err());
        assert_eq!(finite_f32(0.0).unwrap(), 0.0);
    }
}
