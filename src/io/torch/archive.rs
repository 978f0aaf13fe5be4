//! The `torch.save` zip archive: `<prefix>/data.pkl`, `<prefix>/byteorder`,
//! `<prefix>/data/<key>` storages. Stored (uncompressed) entries are used in
//! place from the caller's buffer (a memory map); deflated ones are inflated
//! with their declared size as a hard bound. Every entry used is CRC-checked.

use std::collections::HashMap;
use std::io::{Cursor, Read};

use zip::result::ZipError;
use zip::{CompressionMethod, ZipArchive};

use super::{CheckpointError, Limits};
use crate::io::pickle::TensorMeta;

/// Where the bytes of an archive entry are.
#[derive(Debug, Clone)]
pub enum EntryData {
    /// `len` bytes at `start` of the archive buffer (a stored entry).
    InPlace { start: usize, len: usize },
    /// Inflated bytes.
    Owned(std::sync::Arc<Vec<u8>>),
}

impl EntryData {
    fn len(&self) -> usize {
        match self {
            EntryData::InPlace { len, .. } => *len,
            EntryData::Owned(v) => v.len(),
        }
    }
}

/// The bytes of one tensor, row-major and contiguous, in the archive's byte order.
#[derive(Debug, Clone)]
pub enum TensorBytes {
    /// `len` bytes at `start` of the archive buffer.
    InPlace { start: usize, len: usize },
    /// `len` bytes at `start` of an entry copied out once (inflated, or
    /// read from a buffer that is not kept); tensors of one storage share it.
    Shared {
        buf: std::sync::Arc<Vec<u8>>,
        start: usize,
        len: usize,
    },
    /// Gathered from a non-contiguous view, or byte-swapped to little-endian.
    Owned(Vec<u8>),
}

impl TensorBytes {
    /// Number of bytes.
    pub fn len(&self) -> usize {
        match self {
            TensorBytes::InPlace { len, .. } | TensorBytes::Shared { len, .. } => *len,
            TensorBytes::Owned(v) => v.len(),
        }
    }
}

/// An open archive over a byte buffer.
pub struct TorchZip<'a> {
    bytes: &'a [u8],
    zip: ZipArchive<Cursor<&'a [u8]>>,
    prefix: String,
    limits: Limits,
    cache: HashMap<String, EntryData>,
    little_endian: bool,
    gathered: u64,
    inflated: u64,
    in_place: bool,
}

fn zip_err(e: ZipError) -> CheckpointError {
    match e {
        ZipError::Io(io)
            if io.kind() == std::io::ErrorKind::InvalidData
                && io.to_string().contains("checksum") =>
        {
            CheckpointError::Crc {
                entry: String::new(),
            }
        }
        other => CheckpointError::Zip(other.to_string()),
    }
}

impl<'a> TorchZip<'a> {
    /// Opens the archive in `bytes` and finds its `<prefix>/data.pkl`.
    /// With `in_place`, stored entries are referred to in `bytes` (which
    /// the caller keeps, as a memory map); otherwise each is copied once.
    pub fn open(bytes: &'a [u8], limits: Limits, in_place: bool) -> Result<Self, CheckpointError> {
        if bytes.first() == Some(&0x80) {
            return Err(CheckpointError::LegacyFormat);
        }
        if !bytes.starts_with(b"PK") {
            return Err(CheckpointError::NotAnArchive);
        }
        let zip = ZipArchive::new(Cursor::new(bytes)).map_err(zip_err)?;
        if zip.len() > limits.max_entries {
            return Err(CheckpointError::TooLarge {
                what: "archive entries",
                size: zip.len() as u64,
                limit: limits.max_entries as u64,
            });
        }
        let prefix = zip
            .file_names()
            .filter_map(|n| n.strip_suffix("/data.pkl"))
            .filter(|p| !p.is_empty() && !p.contains('/'))
            .min()
            .map(str::to_owned)
            .ok_or_else(|| CheckpointError::MissingEntry("<archive>/data.pkl".into()))?;
        let mut me = Self {
            bytes,
            zip,
            prefix,
            limits,
            cache: HashMap::new(),
            little_endian: true,
            gathered: 0,
            inflated: 0,
            in_place,
        };
        let bo = format!("{}/byteorder", me.prefix);
        if me.zip.index_for_name(&bo).is_some() {
            let order = me.read_small(&bo, 64)?;
            me.little_endian = match order.as_slice() {
                b"little" => true,
                b"big" => false,
                _ => {
                    return Err(CheckpointError::Invalid(format!(
                        "{bo}: unknown byte order {:?}",
                        String::from_utf8_lossy(&order)
                    )))
                }
            };
        }
        Ok(me)
    }

    /// The archive's top folder (`archive` for plain `torch.save`).
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Whether storages are little-endian.
    pub fn little_endian(&self) -> bool {
        self.little_endian
    }

    /// Bytes inflated so far (deflated entries).
    pub fn inflated(&self) -> u64 {
        self.inflated
    }

    /// The bytes of `<prefix>/data.pkl`.
    pub fn pickle(&mut self) -> Result<Vec<u8>, CheckpointError> {
        let name = format!("{}/data.pkl", self.prefix);
        self.read_small(&name, self.limits.pickle.max_input)
    }

    /// Reads a whole entry into memory (at most `max` bytes), CRC-checked.
    fn read_small(&mut self, name: &str, max: usize) -> Result<Vec<u8>, CheckpointError> {
        let idx = self
            .zip
            .index_for_name(name)
            .ok_or_else(|| CheckpointError::MissingEntry(name.to_string()))?;
        let data = self.entry(idx, name, max as u64)?;
        Ok(match data {
            EntryData::InPlace { start, len } => self.bytes[start..start + len].to_vec(),
            EntryData::Owned(v) => v.as_ref().clone(),
        })
    }

    /// Locates (stored) or inflates (deflated) entry `idx`, checking its CRC.
    fn entry(&mut self, idx: usize, name: &str, max: u64) -> Result<EntryData, CheckpointError> {
        let with_name = |e: CheckpointError| match e {
            CheckpointError::Crc { .. } => CheckpointError::Crc {
                entry: name.to_string(),
            },
            CheckpointError::Zip(m) => CheckpointError::Zip(format!("{name}: {m}")),
            other => other,
        };
        let (method, size, csize, start) = {
            let f = self
                .zip
                .by_index_raw(idx)
                .map_err(zip_err)
                .map_err(with_name)?;
            (
                f.compression(),
                f.size(),
                f.compressed_size(),
                f.data_start(),
            )
        };
        if size > max {
            return Err(CheckpointError::TooLarge {
                what: "archive entry",
                size,
                limit: max,
            });
        }
        let mut f = self.zip.by_index(idx).map_err(zip_err).map_err(with_name)?;
        match method {
            CompressionMethod::Stored => {
                if size != csize {
                    return Err(CheckpointError::Zip(format!(
                        "{name}: stored entry with size {size} != compressed size {csize}"
                    )));
                }
                let begin = usize::try_from(start).ok();
                let end = begin.and_then(|b| b.checked_add(usize::try_from(size).ok()?));
                let (Some(begin), Some(end)) = (begin, end) else {
                    return Err(CheckpointError::Zip(format!(
                        "{name}: entry beyond the file"
                    )));
                };
                if end > self.bytes.len() {
                    return Err(CheckpointError::Zip(format!(
                        "{name}: entry ends at byte {end}, the file has {}",
                        self.bytes.len()
                    )));
                }
                // Stream the entry through zip's CRC check without keeping it.
                let n = std::io::copy(&mut f, &mut std::io::sink())
                    .map_err(|e| with_name(zip_err(ZipError::Io(e))))?;
                if n != size {
                    return Err(CheckpointError::Zip(format!(
                        "{name}: read {n} of {size} bytes"
                    )));
                }
                Ok(EntryData::InPlace {
                    start: begin,
                    len: end - begin,
                })
            }
            CompressionMethod::Deflated => {
                let mut out = Vec::new();
                // The declared size bounds what is inflated (zip bombs).
                let n = (&mut f)
                    .take(size.saturating_add(1))
                    .read_to_end(&mut out)
                    .map_err(|e| with_name(zip_err(ZipError::Io(e))))?;
                if n as u64 != size {
                    return Err(CheckpointError::Zip(format!(
                        "{name}: inflated to {n} bytes, declared {size}"
                    )));
                }
                self.inflated = self.inflated.saturating_add(size);
                Ok(EntryData::Owned(std::sync::Arc::new(out)))
            }
            other => Err(CheckpointError::Zip(format!(
                "{name}: unsupported compression {other}"
            ))),
        }
    }

    /// The storage `data/<key>`, located once and cached.
    fn storage(&mut self, key: &str) -> Result<EntryData, CheckpointError> {
        if let Some(d) = self.cache.get(key) {
            return Ok(d.clone());
        }
        if key.is_empty() || key.contains('/') || key.contains("..") || key.len() > 256 {
            return Err(CheckpointError::Invalid(format!("bad storage key {key:?}")));
        }
        let name = format!("{}/data/{key}", self.prefix);
        let idx = self
            .zip
            .index_for_name(&name)
            .ok_or_else(|| CheckpointError::MissingEntry(name.clone()))?;
        let mut d = self.entry(idx, &name, self.limits.max_entry_bytes)?;
        if let (EntryData::InPlace { start, len }, false) = (&d, self.in_place) {
            d = EntryData::Owned(std::sync::Arc::new(
                self.bytes[*start..*start + *len].to_vec(),
            ));
        }
        self.cache.insert(key.to_string(), d.clone());
        Ok(d)
    }

    /// Resolves `t` (named `name`) to contiguous bytes.
    pub fn tensor(&mut self, name: &str, t: &TensorMeta) -> Result<TensorBytes, CheckpointError> {
        let es = t.storage.elem.size() as u64;
        let entry = self.storage(&t.storage.key)?;
        let avail = entry.len() as u64;
        let declared = t.storage.numel.checked_mul(es).filter(|&b| b == avail);
        if declared.is_none() {
            return Err(CheckpointError::StorageSize {
                key: t.storage.key.clone(),
                declared: t.storage.numel,
                elem_size: es,
                actual: avail,
            });
        }
        let numel = t.storage.numel;
        let oob = |needed: u64| CheckpointError::OutOfStorage {
            name: name.to_string(),
            needed,
            available: numel,
        };
        let mut n: u64 = 1;
        for &d in &t.shape {
            n = n.checked_mul(d).ok_or_else(|| oob(u64::MAX))?;
        }
        if n == 0 {
            if t.offset > numel {
                return Err(oob(t.offset));
            }
            return Ok(TensorBytes::Owned(Vec::new()));
        }
        // One past the last element read.
        let mut last = t.offset;
        for (&d, &s) in t.shape.iter().zip(&t.stride) {
            last = (d - 1)
                .checked_mul(s)
                .and_then(|x| last.checked_add(x))
                .ok_or_else(|| oob(u64::MAX))?;
        }
        let end = last.checked_add(1).ok_or_else(|| oob(u64::MAX))?;
        if end > numel {
            return Err(oob(end));
        }
        // Row-major strides (axes of extent 1 take any stride).
        let mut contiguous = true;
        let mut expect = 1u64;
        for (&d, &s) in t.shape.iter().zip(&t.stride).rev() {
            if d != 1 && s != expect {
                contiguous = false;
            }
            expect = expect.saturating_mul(d);
        }
        let nbytes = n * es; // n <= numel here when contiguous; checked below otherwise.
        if contiguous && self.little_endian {
            let from = (t.offset * es) as usize;
            let len = nbytes as usize;
            return Ok(match &entry {
                EntryData::InPlace { start, .. } => TensorBytes::InPlace {
                    start: start + from,
                    len,
                },
                EntryData::Owned(v) => TensorBytes::Shared {
                    buf: v.clone(),
                    start: from,
                    len,
                },
            });
        }
        // Gather (non-contiguous, or byte swap needed) into a new buffer.
        let total = n.checked_mul(es).ok_or_else(|| oob(u64::MAX))?;
        let after = self.gathered.saturating_add(total);
        if after > self.limits.max_gather_bytes {
            return Err(CheckpointError::TooLarge {
                what: "non-contiguous tensor data",
                size: after,
                limit: self.limits.max_gather_bytes,
            });
        }
        self.gathered = after;
        let src: &[u8] = match &entry {
            EntryData::InPlace { start, len } => &self.bytes[*start..*start + *len],
            EntryData::Owned(v) => v,
        };
        let es = es as usize;
        let mut out = Vec::with_capacity(total as usize);
        let dims = t.shape.len();
        let mut idx = vec![0u64; dims];
        let mut off = t.offset;
        for _ in 0..n {
            let b = (off as usize) * es;
            let elem = &src[b..b + es];
            if self.little_endian {
                out.extend_from_slice(elem);
            } else {
                out.extend(elem.iter().rev());
            }
            // Advance the multi-index (last axis fastest).
            // Wrapping arithmetic: the value only leaves range past the
            // last element, where it is no longer used.
            for ax in (0..dims).rev() {
                idx[ax] += 1;
                off = off.wrapping_add(t.stride[ax]);
                if idx[ax] < t.shape[ax] {
                    break;
                }
                off = off.wrapping_sub(t.stride[ax].wrapping_mul(t.shape[ax]));
                idx[ax] = 0;
            }
        }
        Ok(TensorBytes::Owned(out))
    }
}
