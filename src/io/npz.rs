//! Reading and writing NumPy `.npz` archives (zip of `.npy` files).
//!
//! Arrays are returned as flat row-major (C order) `Vec`s with their shape;
//! Fortran-ordered arrays are rejected rather than silently transposed.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use npyz::{DType, TypeStr, WriterBuilder};

use super::npy::{decode_bool, decode_f64};

/// A row-major n-dimensional array.
#[derive(Debug, Clone, PartialEq)]
pub struct Array<T> {
    /// Extent of each axis, outermost first.
    pub shape: Vec<usize>,
    /// Elements in row-major order; `data.len() == shape.iter().product()`.
    pub data: Vec<T>,
}

impl<T> Array<T> {
    /// Wraps `data` with `shape`, checking that the element count matches.
    pub fn new(shape: Vec<usize>, data: Vec<T>) -> Result<Self, NpzError> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(NpzError::Format {
                path: PathBuf::new(),
                array: String::new(),
                reason: format!("shape {shape:?} needs {n} elements, got {}", data.len()),
            });
        }
        Ok(Self { shape, data })
    }
}

/// An uncompressed array's place in its archive file
/// ([`NpzReader::stored`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoredArray {
    /// Extent of each axis, outermost first (C order).
    pub shape: Vec<usize>,
    /// The `.npy` element type (`|u1`, `<f4`, ...).
    pub descr: String,
    /// Byte offset of the first element in the file.
    pub offset: u64,
    /// Bytes of data.
    pub bytes: u64,
}

/// (elements, bytes) of a C-ordered array with a `<xN`-style element type,
/// at most `limit` bytes.
fn array_bytes(header: &super::npy::NpyHeader, limit: u64) -> Result<(usize, usize), String> {
    if header.fortran_order {
        return Err("Fortran-ordered arrays are not supported".into());
    }
    let count = header.elements().ok_or("shape overflows")?;
    let dtype = header.descr.as_str();
    let item = match dtype.get(2..) {
        Some(n) if dtype.len() == 3 => n.parse::<usize>().ok(),
        _ => None,
    }
    .ok_or_else(|| format!("unsupported dtype {dtype} for this array"))?;
    let bytes = count.checked_mul(item).ok_or("shape overflows")?;
    if bytes as u64 > limit {
        return Err(format!(
            "shape {:?} of {dtype} is more than the {} MiB an array may have",
            header.shape,
            limit >> 20
        ));
    }
    Ok((count, bytes))
}

/// Errors reading or writing an npz archive.
#[derive(Debug, thiserror::Error)]
pub enum NpzError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The archive.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a zip archive the reader accepts.
    #[error("{path}: not a valid npz archive: {reason}")]
    Zip {
        /// The archive.
        path: PathBuf,
        /// What the zip reader said.
        reason: String,
    },
    /// An array the caller asked for is not in the archive.
    #[error("{path}: array `{array}` is missing (found: {found})")]
    Missing {
        /// The archive.
        path: PathBuf,
        /// The array asked for (without `.npy`).
        array: String,
        /// The arrays the archive holds, comma-separated.
        found: String,
    },
    /// An archive could not be written (the target is left as it was).
    #[error("{path}: writing the npz archive failed: {reason}")]
    Write {
        /// The archive.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// An array's header, element type or data is malformed or not the
    /// type asked for.
    #[error("{path}: array `{array}`: {reason}")]
    Format {
        /// The archive.
        path: PathBuf,
        /// The array.
        array: String,
        /// What is wrong.
        reason: String,
    },
}

/// An open `.npz` archive.
pub struct NpzReader<R: Read + Seek = BufReader<File>> {
    path: PathBuf,
    zip: zip::ZipArchive<R>,
    max_array_bytes: u64,
}

/// The most bytes one array may hold unless the reader is told otherwise
/// ([`NpzReader::with_limit`]).
pub const MAX_ARRAY_BYTES: u64 = 16 << 30;

impl NpzReader<BufReader<File>> {
    /// Opens the archive at `path`.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, NpzError> {
        let path = path.as_ref().to_path_buf();
        let file = File::open(&path).map_err(|source| NpzError::Io {
            path: path.clone(),
            source,
        })?;
        Self::new(BufReader::new(file), path)
    }
}

impl<R: Read + Seek> NpzReader<R> {
    /// Reads an archive from any seekable reader; `path` is used in messages.
    pub fn new(reader: R, path: PathBuf) -> Result<Self, NpzError> {
        let zip = zip::ZipArchive::new(reader).map_err(|e| NpzError::Zip {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        Ok(Self {
            path,
            zip,
            max_array_bytes: MAX_ARRAY_BYTES,
        })
    }

    /// The same reader with arrays limited to `max_array_bytes` each.
    pub fn with_limit(mut self, max_array_bytes: u64) -> Self {
        self.max_array_bytes = max_array_bytes;
        self
    }

    /// Names of the arrays in the archive (without the `.npy` suffix).
    pub fn names(&self) -> Vec<String> {
        self.zip
            .file_names()
            .map(|n| n.strip_suffix(".npy").unwrap_or(n).to_string())
            .collect()
    }

    /// Whether the archive holds an array called `name`.
    pub fn contains(&self, name: &str) -> bool {
        self.zip.index_for_name(&format!("{name}.npy")).is_some()
    }

    fn format_err(&self, array: &str, reason: impl Into<String>) -> NpzError {
        NpzError::Format {
            path: self.path.clone(),
            array: array.to_string(),
            reason: reason.into(),
        }
    }

    /// The archive entry of array `name`.
    fn entry(&mut self, name: &str) -> Result<zip::read::ZipFile<'_, R>, NpzError> {
        let found = self.names().join(", ");
        let path = self.path.clone();
        match self.zip.by_name(&format!("{name}.npy")) {
            Ok(f) => Ok(f),
            Err(zip::result::ZipError::FileNotFound) => Err(NpzError::Missing {
                path,
                array: name.to_string(),
                found,
            }),
            Err(e) => Err(NpzError::Zip {
                path,
                reason: e.to_string(),
            }),
        }
    }

    fn read_with<T>(
        &mut self,
        name: &str,
        convert: impl Fn(&[u8], &str, usize) -> Option<Vec<T>>,
    ) -> Result<Array<T>, NpzError> {
        let (path, limit) = (self.path.clone(), self.max_array_bytes);
        let fail = |reason: String| NpzError::Format {
            path: path.clone(),
            array: name.to_string(),
            reason,
        };
        let mut file = self.entry(name)?;
        let (declared, compressed) = (file.size(), file.compressed_size());
        let deflated = file.compression() == zip::CompressionMethod::Deflated;
        let header = super::npy::read_header(&mut file).map_err(|e| fail(e.to_string()))?;
        let (count, bytes) = array_bytes(&header, limit).map_err(fail)?;
        let dtype = header.descr.as_str();
        // What the header claims is checked before anything is inflated or
        // allocated: against the limit (above), against the entry's own
        // declared size, and against what deflate can expand its data to.
        let end = (header.data_offset as u64).saturating_add(bytes as u64);
        if end > declared || (deflated && declared > compressed.saturating_mul(1032) + 1024) {
            return Err(fail("data is shorter than its shape".into()));
        }
        let mut data = Vec::new();
        data.try_reserve_exact(bytes)
            .map_err(|_| fail(format!("{} MiB could not be allocated", bytes >> 20)))?;
        (&mut file)
            .take(bytes as u64)
            .read_to_end(&mut data)
            .map_err(|e| NpzError::Zip {
                path: path.clone(),
                reason: format!("{name}.npy: {e}"),
            })?;
        drop(file);
        if data.len() != bytes {
            return Err(fail("data is shorter than its shape".into()));
        }
        let values = convert(&data, dtype, count)
            .ok_or_else(|| fail(format!("unsupported dtype {dtype} for this array")))?;
        Ok(Array {
            shape: header.shape,
            data: values,
        })
    }

    /// Reads `name` as f32; f64 and integer arrays are converted.
    pub fn read_f32(&mut self, name: &str) -> Result<Array<f32>, NpzError> {
        self.read_with(name, |data, d, n| {
            decode_f64(data, d, n).map(|v| v.into_iter().map(|x| x as f32).collect())
        })
    }

    /// Reads `name` as f64; f32 and integer arrays are converted.
    pub fn read_f64(&mut self, name: &str) -> Result<Array<f64>, NpzError> {
        self.read_with(name, decode_f64)
    }

    /// Reads `name`, which must be a uint8 array.
    pub fn read_u8(&mut self, name: &str) -> Result<Array<u8>, NpzError> {
        self.read_with(name, |data, d, n| match d {
            "|u1" | "<u1" => data.get(..n).map(<[u8]>::to_vec),
            _ => None,
        })
    }

    /// Reads `name` as booleans: bool arrays as they are, numbers as `!= 0`.
    pub fn read_bool(&mut self, name: &str) -> Result<Array<bool>, NpzError> {
        self.read_with(name, |data, d, n| match d {
            "|b1" => decode_bool(data, n),
            _ => decode_f64(data, d, n).map(|v| v.into_iter().map(|x| x != 0.0).collect()),
        })
    }

    /// Where `name`'s data lies in the archive's file, when its entry is
    /// stored uncompressed (as `np.savez` writes it): such an array can be
    /// read piece by piece in place (a video frame by frame) instead of
    /// whole. `None` when the entry is compressed. No size limit applies,
    /// since nothing is allocated.
    pub fn stored(&mut self, name: &str) -> Result<Option<StoredArray>, NpzError> {
        let path = self.path.clone();
        let fail = |reason: String| NpzError::Format {
            path: path.clone(),
            array: name.to_string(),
            reason,
        };
        let mut file = self.entry(name)?;
        if file.compression() != zip::CompressionMethod::Stored {
            return Ok(None);
        }
        let (declared, start) = (file.size(), file.data_start());
        let header = super::npy::read_header(&mut file).map_err(|e| fail(e.to_string()))?;
        let (_, bytes) = array_bytes(&header, u64::MAX).map_err(fail)?;
        let end = (header.data_offset as u64).saturating_add(bytes as u64);
        if end > declared {
            return Err(fail("data is shorter than its shape".into()));
        }
        Ok(Some(StoredArray {
            offset: start.saturating_add(header.data_offset as u64),
            bytes: bytes as u64,
            shape: header.shape,
            descr: header.descr,
        }))
    }

    /// The shape of `name`, read from its `.npy` header alone (the data,
    /// e.g. a large video, is not decompressed past the header).
    pub fn shape(&mut self, name: &str) -> Result<Vec<usize>, NpzError> {
        let mut file = self.entry(name)?;
        let header = super::npy::read_header(&mut file);
        drop(file);
        header
            .map(|h| h.shape)
            .map_err(|e| self.format_err(name, e.to_string()))
    }
}

/// Writes an `.npz` archive array by array (stored uncompressed, as
/// `np.savez`), into a temporary file beside the target that
/// [`finish`](NpzWriter::finish) renames into place (see
/// [`crate::io::output`]): an archive that fails half-way, or is dropped
/// unfinished, leaves the target as it was.
pub struct NpzWriter {
    path: PathBuf,
    zip: Option<zip::ZipWriter<Quiet<BufWriter<File>>>>,
    commit: Option<super::output::AtomicPath>,
    quiet: Arc<AtomicBool>,
}

/// A writer that goes quiet after its first error or once its owner gave
/// up: the zip writer finalises itself when dropped and would print its
/// own raw error ("ZipWriter drop failed: ...") about a file that is
/// discarded anyway.
struct Quiet<W> {
    inner: W,
    quiet: Arc<AtomicBool>,
}

impl<W: Write> Write for Quiet<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.quiet.load(Ordering::Relaxed) {
            return Ok(buf.len());
        }
        self.inner
            .write(buf)
            .inspect_err(|_| self.quiet.store(true, Ordering::Relaxed))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        if self.quiet.load(Ordering::Relaxed) {
            return Ok(());
        }
        self.inner
            .flush()
            .inspect_err(|_| self.quiet.store(true, Ordering::Relaxed))
    }
}

impl<W: Seek> Seek for Quiet<W> {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        if self.quiet.load(Ordering::Relaxed) {
            return Ok(0);
        }
        self.inner
            .seek(pos)
            .inspect_err(|_| self.quiet.store(true, Ordering::Relaxed))
    }
}

impl NpzWriter {
    /// Starts the archive for `path` (which is replaced at `finish`).
    pub fn create(path: impl AsRef<Path>) -> Result<Self, NpzError> {
        let path = path.as_ref().to_path_buf();
        let io = |source| NpzError::Io {
            path: path.clone(),
            source,
        };
        let (file, commit) = super::output::AtomicFile::create(&path)
            .map_err(io)?
            .into_parts();
        let quiet = Arc::new(AtomicBool::new(false));
        Ok(Self {
            zip: Some(zip::ZipWriter::new(Quiet {
                inner: BufWriter::new(file),
                quiet: Arc::clone(&quiet),
            })),
            path,
            commit: Some(commit),
            quiet,
        })
    }
}

impl Drop for NpzWriter {
    fn drop(&mut self) {
        // Unfinished (an error, or the caller gave up): the temporary file
        // is removed; the zip writer's own finalisation goes nowhere.
        self.quiet.store(true, Ordering::Relaxed);
    }
}

impl NpzWriter {
    fn io(&self, e: impl std::fmt::Display) -> NpzError {
        NpzError::Write {
            path: self.path.clone(),
            reason: e.to_string(),
        }
    }

    fn write<T: npyz::Serialize + npyz::AutoSerialize + Copy>(
        &mut self,
        name: &str,
        shape: &[usize],
        data: &[T],
        descr: &str,
    ) -> Result<(), NpzError> {
        if shape.iter().product::<usize>() != data.len() {
            return Err(NpzError::Format {
                path: self.path.clone(),
                array: name.to_string(),
                reason: format!("shape {shape:?} does not match {} elements", data.len()),
            });
        }
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored)
            .large_file(std::mem::size_of_val(data) > u32::MAX as usize / 2);
        let zip = self.zip.as_mut().expect("open until finish");
        zip.start_file(format!("{name}.npy"), options)
            .map_err(|e| self.io(e))?;
        let dtype = DType::Plain(descr.parse::<TypeStr>().map_err(|e| self.io(e))?);
        let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
        let path = self.path.clone();
        let io = move |source: std::io::Error| NpzError::Io {
            path: path.clone(),
            source,
        };
        let mut w = npyz::WriteOptions::<T>::new()
            .dtype(dtype)
            .shape(&shape)
            .writer(self.zip.as_mut().expect("open until finish"))
            .begin_nd()
            .map_err(&io)?;
        w.extend(data.iter().copied()).map_err(&io)?;
        w.finish().map_err(&io)
    }

    /// Adds a float32 array.
    pub fn add_f32(&mut self, name: &str, shape: &[usize], data: &[f32]) -> Result<(), NpzError> {
        self.write(name, shape, data, "<f4")
    }

    /// Adds a float64 array.
    pub fn add_f64(&mut self, name: &str, shape: &[usize], data: &[f64]) -> Result<(), NpzError> {
        self.write(name, shape, data, "<f8")
    }

    /// Adds a uint8 array.
    pub fn add_u8(&mut self, name: &str, shape: &[usize], data: &[u8]) -> Result<(), NpzError> {
        self.write(name, shape, data, "|u1")
    }

    /// Adds a boolean array.
    pub fn add_bool(&mut self, name: &str, shape: &[usize], data: &[bool]) -> Result<(), NpzError> {
        self.write(name, shape, data, "|b1")
    }

    /// Writes the zip directory, flushes the file to disk and renames it
    /// over the target; the target is untouched until this succeeds.
    pub fn finish(mut self) -> Result<(), NpzError> {
        let path = self.path.clone();
        let io = |source| NpzError::Io {
            path: path.clone(),
            source,
        };
        let zip = self.zip.take().ok_or_else(|| NpzError::Write {
            path: path.clone(),
            reason: "the archive was already finished".into(),
        })?;
        let quiet = zip.finish().map_err(|e| match e {
            zip::result::ZipError::Io(source) => io(source),
            e => NpzError::Write {
                path: path.clone(),
                reason: e.to_string(),
            },
        })?;
        let file = quiet.inner.into_inner().map_err(|e| io(e.into_error()))?;
        file.sync_all().map_err(io)?;
        drop(file);
        match self.commit.take() {
            Some(c) => c.commit().map_err(io),
            None => Ok(()),
        }
    }
}
