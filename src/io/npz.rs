//! Reading and writing NumPy `.npz` archives (zip of `.npy` files).
//!
//! Arrays are returned as flat row-major (C order) `Vec`s with their shape;
//! Fortran-ordered arrays are rejected rather than silently transposed.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, Write};
use std::path::{Path, PathBuf};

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
}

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
        Ok(Self { path, zip })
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

    /// Reads the raw `.npy` bytes of `name`.
    fn raw(&mut self, name: &str) -> Result<Vec<u8>, NpzError> {
        let path = self.path.clone();
        let mut file = self.entry(name)?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(|e| NpzError::Zip {
            path,
            reason: format!("{name}.npy: {e}"),
        })?;
        Ok(bytes)
    }

    fn read_with<T>(
        &mut self,
        name: &str,
        convert: impl Fn(&[u8], &str, usize) -> Option<Vec<T>>,
    ) -> Result<Array<T>, NpzError> {
        let bytes = self.raw(name)?;
        let header =
            super::npy::parse_header(&bytes).map_err(|e| self.format_err(name, e.to_string()))?;
        if header.fortran_order {
            return Err(self.format_err(name, "Fortran-ordered arrays are not supported"));
        }
        let count = header
            .elements()
            .ok_or_else(|| self.format_err(name, "shape overflows"))?;
        let data = &bytes[header.data_offset.min(bytes.len())..];
        let dtype = header.descr.as_str();
        let size = match dtype.get(2..) {
            Some(n) if dtype.len() == 3 => n.parse::<usize>().ok(),
            _ => None,
        };
        if size.is_some_and(|s| count.checked_mul(s).is_none_or(|n| n > data.len())) {
            return Err(self.format_err(name, "data is shorter than its shape"));
        }
        let values = convert(data, dtype, count).ok_or_else(|| {
            self.format_err(name, format!("unsupported dtype {dtype} for this array"))
        })?;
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

/// Writes an `.npz` archive array by array (stored uncompressed, as `np.savez`).
pub struct NpzWriter<W: Write + Seek = BufWriter<File>> {
    path: PathBuf,
    zip: zip::ZipWriter<W>,
}

impl NpzWriter<BufWriter<File>> {
    /// Creates (or truncates) the archive at `path`.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, NpzError> {
        let path = path.as_ref().to_path_buf();
        let file = File::create(&path).map_err(|source| NpzError::Io {
            path: path.clone(),
            source,
        })?;
        Ok(Self {
            path,
            zip: zip::ZipWriter::new(BufWriter::new(file)),
        })
    }
}

impl<W: Write + Seek> NpzWriter<W> {
    fn io(&self, e: impl std::fmt::Display) -> NpzError {
        NpzError::Zip {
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
        self.zip
            .start_file(format!("{name}.npy"), options)
            .map_err(|e| self.io(e))?;
        let dtype = DType::Plain(descr.parse::<TypeStr>().map_err(|e| self.io(e))?);
        let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
        let path = self.path.clone();
        let io = move |e: std::io::Error| NpzError::Zip {
            path: path.clone(),
            reason: e.to_string(),
        };
        let mut w = npyz::WriteOptions::<T>::new()
            .dtype(dtype)
            .shape(&shape)
            .writer(&mut self.zip)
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

    /// Writes the zip directory; the archive is incomplete until this is called.
    pub fn finish(self) -> Result<(), NpzError> {
        let path = self.path.clone();
        let mut inner = self.zip.finish().map_err(|e| NpzError::Zip {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        inner
            .flush()
            .map_err(|source| NpzError::Io { path, source })
    }
}
