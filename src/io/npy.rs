//! The `.npy` header: the crate's one parser of it.
//!
//! An `.npy` file is the magic `\x93NUMPY`, a version (1, 2 or 3), the
//! length of a header (u16 for version 1, u32 otherwise), the header (a
//! Python dict literal with `descr`, `fortran_order` and `shape`) and the
//! raw element bytes. Readers of plain arrays ([`super::npz`]), of shapes
//! alone and of pickled object arrays ([`super::pickle::numpy`]) all go
//! through [`read_header`].

use std::io::Read;

/// Largest header accepted, in bytes (NumPy writes a few hundred).
pub const MAX_HEADER_LEN: usize = 1 << 20;

/// What the header of an `.npy` file says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NpyHeader {
    /// The dtype string without quotes, e.g. `<f4`, `|u1`, `|O`.
    pub descr: String,
    /// Whether the data is column-major.
    pub fortran_order: bool,
    /// Extent of each axis, outermost first (empty for a scalar).
    pub shape: Vec<usize>,
    /// Bytes from the file's start to the first data byte.
    pub data_offset: usize,
}

impl NpyHeader {
    #[cfg(any(test, feature = "npz"))]
    /// Number of elements (the product of the shape; 1 for a scalar).
    pub fn elements(&self) -> Option<usize> {
        self.shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d))
    }
}

/// Why an `.npy` header could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NpyError {
    /// The magic bytes are absent.
    #[error("not an .npy file")]
    NotNpy,
    /// The stream ends inside the header.
    #[error("truncated .npy header")]
    Truncated,
    /// A format version other than 1, 2 or 3.
    #[error("unknown .npy version {0}")]
    Version(u8),
    /// A header longer than [`MAX_HEADER_LEN`].
    #[error("oversized .npy header ({0} bytes)")]
    Oversized(usize),
    /// The header dict lacks a key or has a malformed value.
    #[error("bad .npy header: {0}")]
    Header(String),
}

/// Reads the header from the start of `r`, leaving `r` at the first data byte.
pub fn read_header(r: &mut impl Read) -> Result<NpyHeader, NpyError> {
    let mut head = [0u8; 10];
    r.read_exact(&mut head).map_err(|_| NpyError::Truncated)?;
    if &head[..6] != b"\x93NUMPY" {
        return Err(NpyError::NotNpy);
    }
    let (len, prefix) = match head[6] {
        1 => (u16::from_le_bytes([head[8], head[9]]) as usize, 10),
        2 | 3 => {
            let mut more = [0u8; 2];
            r.read_exact(&mut more).map_err(|_| NpyError::Truncated)?;
            let len = u32::from_le_bytes([head[8], head[9], more[0], more[1]]) as usize;
            (len, 12)
        }
        v => return Err(NpyError::Version(v)),
    };
    if len > MAX_HEADER_LEN {
        return Err(NpyError::Oversized(len));
    }
    let mut dict = vec![0u8; len];
    r.read_exact(&mut dict).map_err(|_| NpyError::Truncated)?;
    let dict = String::from_utf8_lossy(&dict);
    let mut header = parse_dict(&dict)?;
    header.data_offset = prefix + len;
    Ok(header)
}

/// Reads the header at the start of `bytes` (a whole file or its beginning).
pub fn parse_header(bytes: &[u8]) -> Result<NpyHeader, NpyError> {
    read_header(&mut &bytes[..])
}

/// The text after `'key':` in the header dict.
fn value_of<'a>(dict: &'a str, key: &str) -> Result<&'a str, NpyError> {
    let at = dict
        .find(&format!("'{key}'"))
        .ok_or_else(|| NpyError::Header(format!("no `{key}`")))?;
    let rest = &dict[at + key.len() + 2..];
    let colon = rest
        .find(':')
        .ok_or_else(|| NpyError::Header(format!("no value for `{key}`")))?;
    Ok(rest[colon + 1..].trim_start())
}

fn parse_dict(dict: &str) -> Result<NpyHeader, NpyError> {
    let descr = value_of(dict, "descr")?;
    let quote = descr
        .chars()
        .next()
        .filter(|c| *c == '\'' || *c == '"')
        .ok_or_else(|| NpyError::Header("`descr` is not a string".into()))?;
    let end = descr[1..]
        .find(quote)
        .ok_or_else(|| NpyError::Header("unterminated `descr`".into()))?;
    let descr = descr[1..1 + end].to_string();
    let fortran = value_of(dict, "fortran_order")?;
    let fortran_order = if fortran.starts_with("True") {
        true
    } else if fortran.starts_with("False") {
        false
    } else {
        return Err(NpyError::Header(
            "`fortran_order` is not True or False".into(),
        ));
    };
    let shape = value_of(dict, "shape")?;
    let bad = || NpyError::Header("bad `shape`".into());
    let inner = shape.strip_prefix('(').ok_or_else(bad)?;
    let close = inner.find(')').ok_or_else(bad)?;
    let shape = inner[..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.trim_end_matches('L').parse::<usize>().map_err(|_| bad()))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(NpyHeader {
        descr,
        fortran_order,
        shape,
        data_offset: 0,
    })
}

#[cfg(any(test, feature = "npz"))]
/// Decodes `count` little-endian elements of `descr` as f64; `None` for a
/// dtype other than bool, (u)int8-64, f4 and f8, or too few bytes.
pub fn decode_f64(data: &[u8], descr: &str, count: usize) -> Option<Vec<f64>> {
    fn take<const N: usize>(
        data: &[u8],
        count: usize,
        f: impl Fn([u8; N]) -> f64,
    ) -> Option<Vec<f64>> {
        let bytes = data.get(..count.checked_mul(N)?)?;
        Some(
            bytes
                .chunks_exact(N)
                .map(|c| f(c.try_into().expect("chunk of N bytes")))
                .collect(),
        )
    }
    match descr {
        "<f8" => take::<8>(data, count, f64::from_le_bytes),
        "<f4" => take::<4>(data, count, |b| f32::from_le_bytes(b) as f64),
        "|u1" | "<u1" => take::<1>(data, count, |b| b[0] as f64),
        "|i1" | "<i1" => take::<1>(data, count, |b| b[0] as i8 as f64),
        "<i2" => take::<2>(data, count, |b| i16::from_le_bytes(b) as f64),
        "<u2" => take::<2>(data, count, |b| u16::from_le_bytes(b) as f64),
        "<i4" => take::<4>(data, count, |b| i32::from_le_bytes(b) as f64),
        "<u4" => take::<4>(data, count, |b| u32::from_le_bytes(b) as f64),
        "<i8" => take::<8>(data, count, |b| i64::from_le_bytes(b) as f64),
        "<u8" => take::<8>(data, count, |b| u64::from_le_bytes(b) as f64),
        "|b1" => decode_bool(data, count).map(|v| v.into_iter().map(|b| b as u8 as f64).collect()),
        _ => None,
    }
}

#[cfg(any(test, feature = "npz"))]
/// Decodes `count` one-byte booleans (0 or 1; other values are refused).
pub fn decode_bool(data: &[u8], count: usize) -> Option<Vec<bool>> {
    data.get(..count)?
        .iter()
        .map(|&b| match b {
            0 => Some(false),
            1 => Some(true),
            _ => None,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(version: u8, dict: &str) -> Vec<u8> {
        let mut v = b"\x93NUMPY".to_vec();
        v.push(version);
        v.push(0);
        if version == 1 {
            v.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        } else {
            v.extend_from_slice(&(dict.len() as u32).to_le_bytes());
        }
        v.extend_from_slice(dict.as_bytes());
        v
    }

    #[test]
    fn parses_versions_and_shapes() {
        let d = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }\n";
        let h = parse_header(&file(1, d)).unwrap();
        assert_eq!(h.descr, "<f4");
        assert!(!h.fortran_order);
        assert_eq!(h.shape, [2, 3]);
        assert_eq!(h.data_offset, 10 + d.len());
        let h = parse_header(&file(
            2,
            "{'descr': '|O', 'fortran_order': True, 'shape': (), }",
        ))
        .unwrap();
        assert_eq!((h.descr.as_str(), h.fortran_order), ("|O", true));
        assert!(h.shape.is_empty());
        assert_eq!(h.elements(), Some(1));
        let h = parse_header(&file(
            1,
            "{'descr': '<i8', 'fortran_order': False, 'shape': (5,), }",
        ))
        .unwrap();
        assert_eq!(h.shape, [5]);
    }

    #[test]
    fn refuses_bad_headers() {
        assert_eq!(parse_header(b"\x93NUM"), Err(NpyError::Truncated));
        assert_eq!(parse_header(b"PK\x03\x04xxxxxxxx"), Err(NpyError::NotNpy));
        assert_eq!(parse_header(&file(7, "{}")), Err(NpyError::Version(7)));
        let mut t = file(
            1,
            "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }",
        );
        t.truncate(20);
        assert_eq!(parse_header(&t), Err(NpyError::Truncated));
        assert!(matches!(
            parse_header(&file(1, "{'descr': '<f4', 'shape': (2,), }")),
            Err(NpyError::Header(_))
        ));
        assert!(matches!(
            parse_header(&file(
                1,
                "{'descr': '<f4', 'fortran_order': False, 'shape': (x,), }"
            )),
            Err(NpyError::Header(_))
        ));
    }

    #[test]
    fn decodes_elements() {
        let b = [1u8, 0, 0, 0, 255, 255, 255, 255];
        assert_eq!(decode_f64(&b, "<i4", 2), Some(vec![1.0, -1.0]));
        assert_eq!(decode_f64(&b, "<u4", 2), Some(vec![1.0, 4294967295.0]));
        assert_eq!(decode_f64(&b, "<i4", 3), None);
        assert_eq!(decode_f64(&b, ">i4", 2), None);
        assert_eq!(decode_bool(&[0, 1], 2), Some(vec![false, true]));
        assert_eq!(decode_bool(&[0, 2], 2), None);
    }
}
