//! Track files other than npz (feature `files`): CSV and JSON, chosen by
//! the output's extension ([`TrackFormat`]).
//!
//! CSV: a header `view,frame,point,x,y,visible,visibility,confidence` and
//! one row per (view, frame, point), views outermost, points innermost.
//! `view`, `frame` and `point` are 0-based indices (views in the scene's
//! order); `x`, `y` are pixels (centres at integers); `visible` is 1 when
//! visibility x confidence > the threshold, else 0. Floats are written in
//! the shortest form that reads back to the same f32 (`NaN` for a missing
//! value).
//!
//! JSON: one object
//! `{"format": "mvtap-tracks", "version": 1, "views": V, "frames": T,
//! "points": N, "view_names": [V names], "threshold": 0.6,
//! "tracks": [V][T][N][2] (x, y), "visibility": [V][T][N],
//! "confidence": [V][T][N], "visible": [V][T][N] booleans}`, non-finite
//! values written as `null`.

use std::io::Write as _;
use std::path::Path;

use serde::ser::{Serialize, SerializeSeq, Serializer};

use crate::error::{Error, Result};
use crate::io::input_file::{read_bytes_limited, text_of, MAX_TEXT_BYTES};
use crate::io::output::write_atomic;
use crate::scene::Tracks;

/// The CSV header line.
pub const CSV_HEADER: &str = "view,frame,point,x,y,visible,visibility,confidence";

/// A track file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackFormat {
    /// `.npz`: tracks (V,T,N,2), visibility and confidence (V,T,N), f32.
    Npz,
    /// `.csv`: one row per entry (module docs).
    Csv,
    /// `.json`: nested arrays (module docs).
    Json,
}

impl TrackFormat {
    /// The format named by `path`'s extension (case-insensitive); any other
    /// extension is an `Error::Input` naming the path.
    pub fn from_path(path: &Path) -> Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("npz") => Ok(Self::Npz),
            Some("csv") => Ok(Self::Csv),
            Some("json") => Ok(Self::Json),
            _ => Err(Error::Input(format!(
                "{}: unknown track file extension (use .npz, .csv or .json)",
                path.display()
            ))),
        }
    }
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The text of a track file (size-limited, BOM dropped).
fn read_track_text(path: &Path) -> Result<String> {
    read_bytes_limited(path, MAX_TEXT_BYTES)
        .and_then(|b| text_of(path, b))
        .map_err(|e| Error::Input(e.to_string()))
}

/// A `[V][T][N]` nested JSON array of `item(i)`, serialised straight from
/// the flat arrays.
struct Nested<'a, T> {
    dims: [usize; 3],
    level: usize,
    base: usize,
    item: &'a dyn Fn(usize) -> T,
}

impl<T: Serialize> Serialize for Nested<'_, T> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let len = self.dims[self.level];
        let mut seq = s.serialize_seq(Some(len))?;
        for i in 0..len {
            let base = self.base * len + i;
            if self.level == 2 {
                seq.serialize_element(&(self.item)(base))?;
            } else {
                seq.serialize_element(&Nested {
                    level: self.level + 1,
                    base,
                    ..*self
                })?;
            }
        }
        seq.end()
    }
}

/// A float for JSON: `null` when not finite.
fn finite(x: f32) -> Option<f32> {
    x.is_finite().then_some(x)
}

impl Tracks {
    /// Writes the file `path`'s extension names ([`TrackFormat`]);
    /// `threshold` decides `visible` (CSV, JSON), `view_names` go into the
    /// JSON (`view_<i>` where missing).
    pub fn write_file(&self, path: &Path, threshold: f32, view_names: &[String]) -> Result<()> {
        match TrackFormat::from_path(path)? {
            #[cfg(feature = "npz")]
            TrackFormat::Npz => self.write_npz(path),
            #[cfg(not(feature = "npz"))]
            TrackFormat::Npz => Err(Error::Input(format!(
                "{}: npz output needs the `npz` feature",
                path.display()
            ))),
            TrackFormat::Csv => self.write_csv(path, threshold),
            TrackFormat::Json => self.write_json(path, threshold, view_names),
        }
    }

    /// Whether entry `i` (`[V][T][N]` order) counts as visible.
    fn visible_at(&self, i: usize, threshold: f32) -> bool {
        is_visible(self.visibility[i], self.confidence[i], threshold)
    }

    /// Writes the CSV of the module docs (atomically: see
    /// [`crate::io::output`]).
    pub fn write_csv(&self, path: &Path, threshold: f32) -> Result<()> {
        let (t, n) = (self.frames, self.points);
        write_atomic(path, |out| {
            let mut w = csv::Writer::from_writer(out);
            w.write_record(CSV_HEADER.split(','))?;
            for v in 0..self.views {
                for f in 0..t {
                    for p in 0..n {
                        let i = (v * t + f) * n + p;
                        w.write_record([
                            v.to_string(),
                            f.to_string(),
                            p.to_string(),
                            self.tracks[2 * i].to_string(),
                            self.tracks[2 * i + 1].to_string(),
                            u8::from(self.visible_at(i, threshold)).to_string(),
                            self.visibility[i].to_string(),
                            self.confidence[i].to_string(),
                        ])?;
                    }
                }
            }
            w.flush()
        })
        .map_err(io_err(path))
    }

    /// Reads a CSV written by [`Tracks::write_csv`] (rows in any order;
    /// every (view, frame, point) exactly once). Errors name the file and
    /// line.
    pub fn from_csv(path: &Path) -> Result<Self> {
        Self::parse_csv(path, &read_track_text(path)?)
    }

    /// [`Tracks::from_csv`] on text already read (`path` names it in
    /// messages).
    pub fn parse_csv(path: &Path, text: &str) -> Result<Self> {
        let bad = |line: u64, m: String| Error::Input(format!("{}:{line}: {m}", path.display()));
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let mut records = reader.records();
        let header_ok = match records.next() {
            Some(Ok(h)) => h.iter().eq(CSV_HEADER.split(',')),
            _ => false,
        };
        if !header_ok {
            return Err(bad(1, format!("expected the header `{CSV_HEADER}`")));
        }
        let mut rows: Vec<([usize; 3], [f32; 4], u64)> = Vec::new();
        for record in records {
            let record = record.map_err(|e| {
                let line = e.position().map_or(0, |p| p.line());
                bad(line, format!("not CSV: {e}"))
            })?;
            let line = record.position().map_or(0, |p| p.line());
            if record.iter().all(str::is_empty) {
                continue;
            }
            if record.len() != 8 {
                return Err(bad(
                    line,
                    format!("expected 8 fields, found {}", record.len()),
                ));
            }
            let idx = |j: usize| {
                record[j].parse::<usize>().map_err(|_| {
                    bad(
                        line,
                        format!("field {} is not an index: {:?}", j + 1, &record[j]),
                    )
                })
            };
            let num = |j: usize| {
                let x = record[j].parse::<f32>().map_err(|_| {
                    bad(
                        line,
                        format!("field {} is not a number: {:?}", j + 1, &record[j]),
                    )
                })?;
                // A finite decimal that f32 cannot hold reads as inf or 0.
                let wide = record[j].parse::<f64>().unwrap_or(f64::NAN);
                if wide.is_finite() && (x.is_infinite() || (x == 0.0 && wide != 0.0)) {
                    return Err(bad(
                        line,
                        format!("field {} = {} is outside f32's range", j + 1, &record[j]),
                    ));
                }
                Ok(x)
            };
            rows.push((
                [idx(0)?, idx(1)?, idx(2)?],
                [num(3)?, num(4)?, num(6)?, num(7)?],
                line,
            ));
        }
        if rows.is_empty() {
            return Err(Error::Input(format!(
                "{}: no rows after the header",
                path.display()
            )));
        }
        // Every index is below the row count, or the rows cannot fill the
        // views x frames x points they imply.
        for (r, _, line) in &rows {
            for (j, what) in ["view", "frame", "point"].iter().enumerate() {
                if r[j] >= rows.len() {
                    return Err(bad(
                        *line,
                        format!(
                            "{what} index {} cannot be filled by the file's {} rows",
                            r[j],
                            rows.len()
                        ),
                    ));
                }
            }
        }
        let dim = |j: usize| rows.iter().map(|r| r.0[j] + 1).max().unwrap_or(0);
        let (v, t, n) = (dim(0), dim(1), dim(2));
        if v.checked_mul(t).and_then(|x| x.checked_mul(n)) != Some(rows.len()) {
            return Err(Error::Input(format!(
                "{}: {} rows, expected one per view, frame and point ({v}*{t}*{n})",
                path.display(),
                rows.len()
            )));
        }
        let mut out = Tracks::zeros(v, t, n);
        let mut seen = vec![false; v * t * n];
        for ([vi, fi, pi], [x, y, vis, conf], line) in rows {
            let i = (vi * t + fi) * n + pi;
            if std::mem::replace(&mut seen[i], true) {
                return Err(bad(
                    line,
                    format!("view {vi} frame {fi} point {pi} appears twice"),
                ));
            }
            out.tracks[2 * i] = x;
            out.tracks[2 * i + 1] = y;
            out.visibility[i] = vis;
            out.confidence[i] = conf;
        }
        Ok(out)
    }

    /// Writes the JSON of the module docs (atomically: see
    /// [`crate::io::output`]).
    pub fn write_json(&self, path: &Path, threshold: f32, view_names: &[String]) -> Result<()> {
        #[derive(serde::Serialize)]
        struct Doc<'a> {
            format: &'static str,
            version: u32,
            views: usize,
            frames: usize,
            points: usize,
            view_names: Vec<String>,
            threshold: Option<f32>,
            tracks: Nested<'a, [Option<f32>; 2]>,
            visibility: Nested<'a, Option<f32>>,
            confidence: Nested<'a, Option<f32>>,
            visible: Nested<'a, bool>,
        }
        let (v, t, n) = (self.views, self.frames, self.points);
        fn nested<T>(dims: [usize; 3], item: &dyn Fn(usize) -> T) -> Nested<'_, T> {
            Nested {
                dims,
                level: 0,
                base: 0,
                item,
            }
        }
        let dims = [v, t, n];
        let track = |i: usize| [finite(self.tracks[2 * i]), finite(self.tracks[2 * i + 1])];
        let visibility = |i: usize| finite(self.visibility[i]);
        let confidence = |i: usize| finite(self.confidence[i]);
        let visible = |i: usize| self.visible_at(i, threshold);
        let doc = Doc {
            format: "mvtap-tracks",
            version: 1,
            views: v,
            frames: t,
            points: n,
            view_names: (0..v)
                .map(|i| {
                    view_names
                        .get(i)
                        .cloned()
                        .unwrap_or_else(|| format!("view_{i}"))
                })
                .collect(),
            threshold: finite(threshold),
            tracks: nested(dims, &track),
            visibility: nested(dims, &visibility),
            confidence: nested(dims, &confidence),
            visible: nested(dims, &visible),
        };
        write_atomic(path, |w| {
            serde_json::to_writer(&mut *w, &doc)?;
            w.write_all(b"\n")
        })
        .map_err(io_err(path))
    }

    /// Reads a JSON written by [`Tracks::write_json`] (`null` reads as
    /// NaN). Errors name the file.
    pub fn from_json(path: &Path) -> Result<Self> {
        Self::parse_json(path, &read_track_text(path)?)
    }

    /// [`Tracks::from_json`] on text already read (`path` names it in
    /// messages).
    pub fn parse_json(path: &Path, text: &str) -> Result<Self> {
        #[derive(serde::Deserialize)]
        struct Doc {
            format: String,
            views: usize,
            frames: usize,
            points: usize,
            tracks: Vec<Vec<Vec<[Option<f32>; 2]>>>,
            visibility: Vec<Vec<Vec<Option<f32>>>>,
            confidence: Vec<Vec<Vec<Option<f32>>>>,
        }
        let bad = |m: String| Error::Input(format!("{}: {m}", path.display()));
        let doc: Doc = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
        if doc.format != "mvtap-tracks" {
            return Err(bad(format!(
                "format is {:?}, expected \"mvtap-tracks\"",
                doc.format
            )));
        }
        let (v, t, n) = (doc.views, doc.frames, doc.points);
        let shape_ok = |len_v: usize, inner: &dyn Fn(usize) -> Vec<usize>| {
            len_v == v && (0..v).all(|i| inner(i).len() == t && inner(i).iter().all(|&k| k == n))
        };
        let nan = |x: Option<f32>| x.unwrap_or(f32::NAN);
        if !shape_ok(doc.tracks.len(), &|i| {
            doc.tracks[i].iter().map(Vec::len).collect()
        }) || !shape_ok(doc.visibility.len(), &|i| {
            doc.visibility[i].iter().map(Vec::len).collect()
        }) || !shape_ok(doc.confidence.len(), &|i| {
            doc.confidence[i].iter().map(Vec::len).collect()
        }) {
            return Err(bad(format!(
                "arrays do not have the shapes views x frames x points = {v} x {t} x {n}"
            )));
        }
        let flat = |a: Vec<Vec<Vec<Option<f32>>>>| -> Vec<f32> {
            a.into_iter().flatten().flatten().map(nan).collect()
        };
        // Non-finite values are written as null: an infinity read is a
        // number too large for f32.
        let too_large = doc
            .tracks
            .iter()
            .flatten()
            .flatten()
            .flatten()
            .chain(doc.visibility.iter().flatten().flatten())
            .chain(doc.confidence.iter().flatten().flatten())
            .flatten()
            .any(|x| x.is_infinite());
        if too_large {
            return Err(bad("a value is outside f32's range".into()));
        }
        Ok(Tracks {
            tracks: doc
                .tracks
                .into_iter()
                .flatten()
                .flatten()
                .flat_map(|[x, y]| [nan(x), nan(y)])
                .collect(),
            visibility: flat(doc.visibility),
            confidence: flat(doc.confidence),
            views: v,
            frames: t,
            points: n,
        })
    }
}

/// The rule of the `visible` column: visibility x confidence above the threshold.
pub fn is_visible(visibility: f32, confidence: f32, threshold: f32) -> bool {
    visibility * confidence > threshold
}

/// `[V][T][N]` visible flags of the track files' rule (visibility x
/// confidence above `threshold`), for bindings that hand the arrays out.
pub fn visible_mask(visibility: &[f32], confidence: &[f32], threshold: f32) -> Vec<bool> {
    visibility
        .iter()
        .zip(confidence)
        .map(|(&v, &c)| is_visible(v, c, threshold))
        .collect()
}
