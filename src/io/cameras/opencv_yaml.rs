//! OpenCV FileStorage YAML as `cv::FileStorage` writes it and EasyMocap
//! uses it: a folder with `intri.yml` (`names`, `K_<name>`, `dist_<name>`)
//! and `extri.yml` (`R_<name>`, a Rodrigues vector, and/or `Rot_<name>`, a
//! 3x3 matrix, and `T_<name>`), world-to-camera, static cameras.
//!
//! The parser reads the subset these files use (serde_yaml rejects the
//! `%YAML:1.0` directive and the `!!opencv-matrix` tag): a `%YAML` header,
//! `---`, top-level `key: value` scalars, sequences of strings (block `-
//! item` lines or flow `[a, b]`), and `!!opencv-matrix` maps with `rows`,
//! `cols`, `dt` and `data: [ ... ]` (the data may run over several lines).
//! Errors name the file and line. OpenCV writes K with pixel centres at
//! integers, mvtap's convention: no shift.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::rotation::rodrigues_to_matrix;
use super::{list_some, match_views, Camera, CameraRequest, InputFileError, ViewCameras};
use crate::io::input_file::read_text;

/// A top-level value of a FileStorage YAML file.
#[derive(Debug, Clone, PartialEq)]
pub enum YamlValue {
    /// A scalar, unquoted.
    Scalar(String),
    /// A sequence of scalars.
    Seq(Vec<String>),
    /// An `!!opencv-matrix`, row-major.
    Matrix {
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
        /// rows * cols values.
        data: Vec<f64>,
    },
}

/// A parsed file: each top-level key with its value and the line it is on.
#[derive(Debug, Clone)]
pub struct YamlFile {
    /// The file, for messages.
    pub path: PathBuf,
    /// Key -> (value, 1-based line).
    pub entries: HashMap<String, (YamlValue, usize)>,
}

impl YamlFile {
    /// Reads and parses `path`.
    pub fn read(path: &Path) -> Result<Self, InputFileError> {
        parse(path, &read_text(path)?)
    }

    /// The matrix at `key` with the given shape (a vector may be a row or a
    /// column), the error naming file and line.
    pub fn matrix(
        &self,
        key: &str,
        shapes: &[(usize, usize)],
    ) -> Result<Option<(Vec<f64>, usize)>, InputFileError> {
        let Some((value, line)) = self.entries.get(key) else {
            return Ok(None);
        };
        match value {
            YamlValue::Matrix { rows, cols, data } => {
                if !shapes.contains(&(*rows, *cols)) {
                    return Err(InputFileError::at(
                        &self.path,
                        *line,
                        format!(
                            "{key} is {rows}x{cols}, expected {}",
                            shapes
                                .iter()
                                .map(|(r, c)| format!("{r}x{c}"))
                                .collect::<Vec<_>>()
                                .join(" or ")
                        ),
                    ));
                }
                Ok(Some((data.clone(), *line)))
            }
            _ => Err(InputFileError::at(
                &self.path,
                *line,
                format!("{key} is not an !!opencv-matrix"),
            )),
        }
    }
}

fn unquote(s: &str) -> String {
    let s = s.trim();
    for q in ['"', '\''] {
        if s.len() >= 2 && s.starts_with(q) && s.ends_with(q) {
            return s[1..s.len() - 1].to_string();
        }
    }
    s.to_string()
}

/// Splits `key: rest` (the key unquoted); `None` when there is no colon.
fn key_value(l: &str) -> Option<(String, &str)> {
    let (k, v) = l.split_once(':')?;
    Some((unquote(k), v.trim()))
}

/// Parses FileStorage YAML text (see the module doc for the subset).
pub fn parse(path: &Path, text: &str) -> Result<YamlFile, InputFileError> {
    let lines: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.split_once('#').map_or(l, |(a, _)| a).trim_end()))
        .collect();
    let first = lines.iter().find(|(_, l)| !l.trim().is_empty());
    match first {
        Some((_, l)) if l.trim_start().starts_with("%YAML") => {}
        Some((n, _)) => {
            return Err(InputFileError::at(
                path,
                *n,
                "expected the `%YAML:1.0` header of an OpenCV FileStorage file",
            ))
        }
        None => return Err(InputFileError::new(path, "the file is empty")),
    }
    let mut entries = HashMap::new();
    let mut i = 0;
    while i < lines.len() {
        let (n, raw) = lines[i];
        i += 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('%') || l == "---" || l == "..." {
            continue;
        }
        let at = |line: usize, m: String| InputFileError::at(path, line, m);
        if raw.starts_with(' ') || raw.starts_with('\t') {
            return Err(at(n, format!("unexpected indented line `{l}`")));
        }
        let (key, rest) =
            key_value(l).ok_or_else(|| at(n, format!("expected `key: value`, found `{l}`")))?;
        // The lines indented under this key.
        let mut body: Vec<(usize, &str)> = Vec::new();
        while i < lines.len() {
            let (m, r) = lines[i];
            if r.trim().is_empty() {
                i += 1;
                continue;
            }
            if !(r.starts_with(' ')
                || r.starts_with('\t')
                || r.trim_start().starts_with('-') && !r.trim_start().starts_with("---"))
            {
                break;
            }
            body.push((m, r.trim()));
            i += 1;
        }
        let value = if let Some(inline) = rest.strip_prefix("!!opencv-matrix") {
            parse_matrix(path, n, &key, inline.trim(), &body)?
        } else if rest.starts_with('[') {
            let all = std::iter::once(rest)
                .chain(body.iter().map(|(_, b)| *b))
                .collect::<Vec<_>>()
                .join(" ");
            YamlValue::Seq(flow_items(path, n, &all)?)
        } else if rest.is_empty() {
            let mut items = Vec::new();
            for (m, b) in &body {
                let item = b
                    .strip_prefix('-')
                    .ok_or_else(|| at(*m, format!("expected a `- item` of {key}, found `{b}`")))?;
                items.push(unquote(item));
            }
            YamlValue::Seq(items)
        } else {
            if let Some((m, b)) = body.first() {
                return Err(at(
                    *m,
                    format!("unexpected line `{b}` under the scalar {key}"),
                ));
            }
            YamlValue::Scalar(unquote(rest))
        };
        if entries.insert(key.clone(), (value, n)).is_some() {
            return Err(at(n, format!("{key} appears twice")));
        }
    }
    Ok(YamlFile {
        path: path.to_path_buf(),
        entries,
    })
}

/// The items of a flow sequence `[a, b, ...]` (unquoted strings).
fn flow_items(path: &Path, line: usize, s: &str) -> Result<Vec<String>, InputFileError> {
    let s = s.trim();
    let inner = s
        .strip_prefix('[')
        .and_then(|s| s.strip_suffix(']'))
        .ok_or_else(|| InputFileError::at(path, line, format!("unterminated sequence `{s}`")))?;
    Ok(inner
        .split(',')
        .map(unquote)
        .filter(|x| !x.is_empty())
        .collect())
}

/// An `!!opencv-matrix` from its fields (`inline`: anything after the tag
/// on the key's line, e.g. a flow map `{ rows: 3, ... }`).
fn parse_matrix(
    path: &Path,
    line: usize,
    key: &str,
    inline: &str,
    body: &[(usize, &str)],
) -> Result<YamlValue, InputFileError> {
    let at = |l: usize, m: String| InputFileError::at(path, l, m);
    let mut fields: Vec<(usize, String)> = Vec::new();
    if !inline.is_empty() {
        fields.push((
            line,
            inline
                .trim_start_matches('{')
                .trim_end_matches('}')
                .to_string(),
        ));
    }
    fields.extend(body.iter().map(|(l, b)| (*l, b.to_string())));
    let (mut rows, mut cols, mut data): (Option<usize>, Option<usize>, Option<Vec<f64>>) =
        (None, None, None);
    let mut k = 0;
    while k < fields.len() {
        let (l, text) = fields[k].clone();
        k += 1;
        let (name, rest) = key_value(&text).ok_or_else(|| {
            at(
                l,
                format!("{key}: expected rows, cols, dt or data, found `{text}`"),
            )
        })?;
        match name.as_str() {
            "rows" | "cols" => {
                let v = rest
                    .trim_end_matches(',')
                    .parse::<usize>()
                    .map_err(|_| at(l, format!("{key}: {name} `{rest}` is not an integer")))?;
                *if name == "rows" { &mut rows } else { &mut cols } = Some(v);
            }
            "dt" => {
                let dt = unquote(rest.trim_end_matches(','));
                if !matches!(dt.as_str(), "d" | "f" | "i" | "u" | "s" | "c") {
                    return Err(at(
                        l,
                        format!("{key}: element type dt `{dt}` is not a number type"),
                    ));
                }
            }
            "data" => {
                // Gather the lines up to the closing bracket.
                // Each line is looked at once (rescanning what was gathered
                // made long matrices quadratic).
                let mut all = rest.to_string();
                let mut last = l;
                let mut closed = rest.contains(']');
                while !closed && k < fields.len() {
                    all.push(' ');
                    all.push_str(&fields[k].1);
                    closed = fields[k].1.contains(']');
                    last = fields[k].0;
                    k += 1;
                }
                let inner = all
                    .trim()
                    .strip_prefix('[')
                    .and_then(|s| s.split_once(']').map(|(a, _)| a))
                    .ok_or_else(|| {
                        at(
                            last,
                            format!(
                                "{key}: data must be `[ ... ]` (unterminated or missing brackets)"
                            ),
                        )
                    })?;
                let mut values = Vec::new();
                for item in inner.split(',').map(str::trim).filter(|s| !s.is_empty()) {
                    let v = item
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| at(l, format!("{key}: `{item}` is not a finite number")))?;
                    values.push(v);
                }
                data = Some(values);
            }
            other => return Err(at(l, format!("{key}: unknown matrix field `{other}`"))),
        }
    }
    let (Some(rows), Some(cols), Some(data)) = (rows, cols, data) else {
        return Err(at(
            line,
            format!("{key}: an !!opencv-matrix needs rows, cols and data"),
        ));
    };
    if rows.checked_mul(cols) != Some(data.len()) {
        return Err(at(
            line,
            format!("{key}: {rows}x{cols} matrix with {} values", data.len()),
        ));
    }
    Ok(YamlValue::Matrix { rows, cols, data })
}

/// Reads `intri.yml` and `extri.yml` in `folder` for `request`'s views.
pub fn read(
    folder: &Path,
    request: &CameraRequest<'_>,
) -> Result<Vec<ViewCameras>, InputFileError> {
    let intri = YamlFile::read(&folder.join("intri.yml"))?;
    let extri = YamlFile::read(&folder.join("extri.yml"))?;
    // EasyMocap writes `names` into both files; either will do.
    let listed = [&intri, &extri]
        .into_iter()
        .find_map(|f| f.entries.get("names").map(|e| (f, e)));
    let names = match listed {
        Some((_, (YamlValue::Seq(n), _))) => n.clone(),
        Some((file, (_, line))) => {
            return Err(InputFileError::at(
                &file.path,
                *line,
                "names must be a sequence of camera names",
            ))
        }
        None => {
            return Err(InputFileError::new(
                &intri.path,
                "no `names` list of cameras (here or in extri.yml)",
            ))
        }
    };
    let index = match_views(&intri.path, request, &names)?;
    let mut out = Vec::with_capacity(index.len());
    for &i in &index {
        let name = &names[i];
        let need = |f: &YamlFile, key: String, shapes: &[(usize, usize)]| {
            f.matrix(&key, shapes)?.ok_or_else(|| {
                InputFileError::new(
                    &f.path,
                    format!(
                        "camera {name}: {key} is missing (cameras here: {})",
                        list_some(&names)
                    ),
                )
            })
        };
        let (k, kline) = need(&intri, format!("K_{name}"), &[(3, 3)])?;
        let mut distortion = [0.0; 5];
        if let Some((d, line)) = intri.matrix(
            &format!("dist_{name}"),
            &[
                (1, 4),
                (4, 1),
                (1, 5),
                (5, 1),
                (1, 8),
                (8, 1),
                (1, 12),
                (12, 1),
                (1, 14),
                (14, 1),
            ],
        )? {
            // OpenCV's rational and thin-prism terms (beyond k3) are not modelled.
            if d.len() > 5 && d[5..].iter().any(|&x| x != 0.0) {
                return Err(InputFileError::at(
                    &intri.path,
                    line,
                    format!("camera {name}: dist_{name} has non-zero terms beyond k3 (rational/thin-prism models are not supported)"),
                ));
            }
            for (dst, src) in distortion.iter_mut().zip(&d) {
                *dst = *src;
            }
        }
        let rot = extri.matrix(&format!("Rot_{name}"), &[(3, 3)])?;
        let rvec = extri.matrix(&format!("R_{name}"), &[(3, 1), (1, 3)])?;
        let (r, rline) = match (rot, rvec) {
            (Some((m, line)), Some((v, _))) => {
                // Both given: they must describe the same rotation.
                let from_vec = rodrigues_to_matrix([v[0], v[1], v[2]]);
                let diff = m
                    .iter()
                    .zip(&from_vec)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                if diff > 1e-3 {
                    return Err(InputFileError::at(
                        &extri.path,
                        line,
                        format!("camera {name}: Rot_{name} and R_{name} (Rodrigues) disagree by {diff:.2e}"),
                    ));
                }
                (m.try_into().expect("3x3"), line)
            }
            (Some((m, line)), None) => (m.try_into().expect("3x3"), line),
            (None, Some((v, line))) => (rodrigues_to_matrix([v[0], v[1], v[2]]), line),
            (None, None) => {
                return Err(InputFileError::new(
                    &extri.path,
                    format!(
                        "camera {name}: neither R_{name} (Rodrigues) nor Rot_{name} (3x3) is given"
                    ),
                ))
            }
        };
        let (t, _) = need(&extri, format!("T_{name}"), &[(3, 1), (1, 3)])?;
        let cam = Camera::from_k_r_t(
            k.try_into().expect("3x3"),
            r,
            [t[0], t[1], t[2]],
            distortion,
        );
        cam.check().map_err(|m| {
            let (path, line) = if m.starts_with("R ") || m.contains("extrinsic") {
                (&extri.path, rline)
            } else {
                (&intri.path, kline)
            };
            InputFileError::at(path, line, format!("camera {name}: {m}"))
        })?;
        out.push(ViewCameras::Static(Box::new(cam)));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_filestorage_subset() {
        let text = "%YAML:1.0\n---\nnames: [ \"1\", '02' ]\nH_1: 1080 # height\nK_1: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n   data: [ 1., 2.5e+00,\n       -3, 4. ]\nlist:\n   - a\n   - \"b c\"\n";
        let f = parse(Path::new("x.yml"), text).unwrap();
        assert_eq!(
            f.entries["names"].0,
            YamlValue::Seq(vec!["1".into(), "02".into()])
        );
        assert_eq!(f.entries["H_1"].0, YamlValue::Scalar("1080".into()));
        assert_eq!(
            f.entries["K_1"],
            (
                YamlValue::Matrix {
                    rows: 2,
                    cols: 2,
                    data: vec![1.0, 2.5, -3.0, 4.0]
                },
                5
            )
        );
        assert_eq!(
            f.entries["list"].0,
            YamlValue::Seq(vec!["a".into(), "b c".into()])
        );
        let bad = parse(
            Path::new("x.yml"),
            "%YAML:1.0\nK: !!opencv-matrix\n   rows: 2\n   cols: 2\n   data: [ 1, 2, 3 ]\n",
        );
        assert_eq!(
            bad.unwrap_err().to_string(),
            "x.yml:2: K: 2x2 matrix with 3 values"
        );
    }
}
