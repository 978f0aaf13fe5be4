//! Reading and writing NumPy `.npz` archives (zip of `.npy` files).
//!
//! Arrays are returned as flat row-major (C order) `Vec`s with their shape;
//! Fortran-ordered arrays are rejected rather than silently transposed.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, Write};
use std::path::{Path, PathBuf};

use npyz::{DType, TypeStr, WriterBuilder};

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
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a valid npz archive: {reason}")]
    Zip { path: PathBuf, reason: String },
    #[error("{path}: array `{array}` is missing (found: {found})")]
    Missing {
        path: PathBuf,
        array: String,
        found: String,
    },
    #[error("{path}: array `{array}`: {reason}")]
    Format {
        path: PathBuf,
        array: String,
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

    /// Reads the raw `.npy` bytes of `name`.
    fn raw(&mut self, name: &str) -> Result<Vec<u8>, NpzError> {
        let entry = format!("{name}.npy");
        let found = self.names().join(", ");
        let mut file = match self.zip.by_name(&entry) {
            Ok(f) => f,
            Err(zip::result::ZipError::FileNotFound) => {
                return Err(NpzError::Missing {
                    path: self.path.clone(),
                    array: name.to_string(),
                    found,
                })
            }
            Err(e) => {
                return Err(NpzError::Zip {
                    path: self.path.clone(),
                    reason: e.to_string(),
                })
            }
        };
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(|e| NpzError::Zip {
            path: self.path.clone(),
            reason: format!("{entry}: {e}"),
        })?;
        Ok(bytes)
    }

    fn read_with<T>(
        &mut self,
        name: &str,
        convert: impl Fn(&[u8], &str) -> Option<Vec<T>>,
    ) -> Result<Array<T>, NpzError> {
        let bytes = self.raw(name)?;
        let npy = npyz::NpyFile::new(&bytes[..])
            .map_err(|e| self.format_err(name, format!("bad .npy header: {e}")))?;
        if npy.order() == npyz::Order::Fortran {
            return Err(self.format_err(name, "Fortran-ordered arrays are not supported"));
        }
        let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
        let descr = npy.dtype().descr();
        // `descr()` renders the Python literal, quotes included.
        let dtype = descr.trim_matches('\'');
        drop(npy);
        let data = convert(&bytes, dtype).ok_or_else(|| {
            self.format_err(name, format!("unsupported dtype {dtype} for this array"))
        })?;
        if data.len() != shape.iter().product::<usize>() {
            return Err(self.format_err(name, "data is shorter than its shape"));
        }
        Ok(Array { shape, data })
    }

    /// Reads `name` as f32; f64, f16 and integer arrays are converted.
    pub fn read_f32(&mut self, name: &str) -> Result<Array<f32>, NpzError> {
        self.read_with(name, |npy, d| {
            read_as_f64(npy, d).map(|v| v.into_iter().map(|x| x as f32).collect())
        })
    }

    /// Reads `name` as f64; f32, f16 and integer arrays are converted.
    pub fn read_f64(&mut self, name: &str) -> Result<Array<f64>, NpzError> {
        self.read_with(name, read_as_f64)
    }

    /// Reads `name`, which must be a uint8 array.
    pub fn read_u8(&mut self, name: &str) -> Result<Array<u8>, NpzError> {
        self.read_with(name, |npy, d| match d {
            "|u1" | "<u1" => npy_vec::<u8>(npy),
            _ => None,
        })
    }

    /// Reads `name` as booleans: bool arrays as they are, numbers as `!= 0`.
    pub fn read_bool(&mut self, name: &str) -> Result<Array<bool>, NpzError> {
        self.read_with(name, |npy, d| match d {
            "|b1" => npy_vec::<bool>(npy),
            _ => read_as_f64(npy, d).map(|v| v.into_iter().map(|x| x != 0.0).collect()),
        })
    }
}

fn npy_vec<T: npyz::Deserialize>(npy: &[u8]) -> Option<Vec<T>> {
    npyz::NpyFile::new(npy).ok()?.into_vec::<T>().ok()
}

fn read_as_f64(npy: &[u8], descr: &str) -> Option<Vec<f64>> {
    fn cast<T: npyz::Deserialize + Into<f64>>(npy: &[u8]) -> Option<Vec<f64>> {
        npy_vec::<T>(npy).map(|v| v.into_iter().map(Into::into).collect())
    }
    match descr {
        "<f8" => npy_vec::<f64>(npy),
        "<f4" => cast::<f32>(npy),
        "|u1" | "<u1" => cast::<u8>(npy),
        "|i1" | "<i1" => cast::<i8>(npy),
        "<i2" => cast::<i16>(npy),
        "<u2" => cast::<u16>(npy),
        "<i4" => cast::<i32>(npy),
        "<u4" => cast::<u32>(npy),
        "<i8" => npy_vec::<i64>(npy).map(|v| v.into_iter().map(|x| x as f64).collect()),
        "<u8" => npy_vec::<u64>(npy).map(|v| v.into_iter().map(|x| x as f64).collect()),
        "|b1" => npy_vec::<bool>(npy).map(|v| v.into_iter().map(|b| b as u8 as f64).collect()),
        _ => None,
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
