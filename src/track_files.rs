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

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

use crate::error::{Error, Result};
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

/// A float for JSON: shortest round-trip form, `null` when not finite.
fn json_num(out: &mut String, x: f32) {
    if x.is_finite() {
        let _ = write!(out, "{x}");
    } else {
        out.push_str("null");
    }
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

    /// Writes the CSV of the module docs.
    pub fn write_csv(&self, path: &Path, threshold: f32) -> Result<()> {
        let f = std::fs::File::create(path).map_err(io_err(path))?;
        let mut w = std::io::BufWriter::new(f);
        let (t, n) = (self.frames, self.points);
        let mut line = String::new();
        writeln!(w, "{CSV_HEADER}").map_err(io_err(path))?;
        for v in 0..self.views {
            for f in 0..t {
                for p in 0..n {
                    let i = (v * t + f) * n + p;
                    line.clear();
                    let _ = writeln!(
                        line,
                        "{v},{f},{p},{},{},{},{},{}",
                        self.tracks[2 * i],
                        self.tracks[2 * i + 1],
                        u8::from(self.visible_at(i, threshold)),
                        self.visibility[i],
                        self.confidence[i]
                    );
                    w.write_all(line.as_bytes()).map_err(io_err(path))?;
                }
            }
        }
        w.flush().map_err(io_err(path))
    }

    /// Reads a CSV written by [`Tracks::write_csv`] (rows in any order;
    /// every (view, frame, point) exactly once). Errors name the file and
    /// line.
    pub fn from_csv(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let bad = |line: usize, m: String| Error::Input(format!("{}:{line}: {m}", path.display()));
        let mut lines = text.lines().enumerate();
        match lines.next() {
            Some((_, h)) if h.trim() == CSV_HEADER => {}
            _ => return Err(bad(1, format!("expected the header `{CSV_HEADER}`"))),
        }
        let mut rows: Vec<([usize; 3], [f32; 4])> = Vec::new();
        for (k, line) in lines {
            if line.trim().is_empty() {
                continue;
            }
            let f: Vec<&str> = line.split(',').map(str::trim).collect();
            if f.len() != 8 {
                return Err(bad(k + 1, format!("expected 8 fields, found {}", f.len())));
            }
            let idx = |j: usize| {
                f[j].parse::<usize>().map_err(|_| {
                    bad(
                        k + 1,
                        format!("field {} is not an index: {:?}", j + 1, f[j]),
                    )
                })
            };
            let num = |j: usize| {
                f[j].parse::<f32>().map_err(|_| {
                    bad(
                        k + 1,
                        format!("field {} is not a number: {:?}", j + 1, f[j]),
                    )
                })
            };
            rows.push((
                [idx(0)?, idx(1)?, idx(2)?],
                [num(3)?, num(4)?, num(6)?, num(7)?],
            ));
        }
        let dim = |j: usize| rows.iter().map(|r| r.0[j] + 1).max().unwrap_or(0);
        let (v, t, n) = (dim(0), dim(1), dim(2));
        if v * t * n != rows.len() || rows.is_empty() {
            return Err(Error::Input(format!(
                "{}: {} rows, expected one per view, frame and point ({v}*{t}*{n})",
                path.display(),
                rows.len()
            )));
        }
        let mut out = Tracks::zeros(v, t, n);
        let mut seen = vec![false; v * t * n];
        for ([vi, fi, pi], [x, y, vis, conf]) in rows {
            let i = (vi * t + fi) * n + pi;
            if std::mem::replace(&mut seen[i], true) {
                return Err(Error::Input(format!(
                    "{}: view {vi} frame {fi} point {pi} appears twice",
                    path.display()
                )));
            }
            out.tracks[2 * i] = x;
            out.tracks[2 * i + 1] = y;
            out.visibility[i] = vis;
            out.confidence[i] = conf;
        }
        Ok(out)
    }

    /// Writes the JSON of the module docs.
    pub fn write_json(&self, path: &Path, threshold: f32, view_names: &[String]) -> Result<()> {
        let (v, t, n) = (self.views, self.frames, self.points);
        let mut s = String::new();
        let names: Vec<String> = (0..v)
            .map(|i| {
                view_names
                    .get(i)
                    .cloned()
                    .unwrap_or_else(|| format!("view_{i}"))
            })
            .collect();
        let _ = write!(
            s,
            "{{\"format\":\"mvtap-tracks\",\"version\":1,\"views\":{v},\"frames\":{t},\"points\":{n},\"view_names\":{},\"threshold\":",
            serde_json::to_string(&names).unwrap_or_else(|_| "[]".into())
        );
        json_num(&mut s, threshold);
        // One nested [V][T][N] array of `item(i)`.
        let nested = |s: &mut String, key: &str, item: &dyn Fn(&mut String, usize)| {
            let _ = write!(s, ",\"{key}\":[");
            for vi in 0..v {
                s.push_str(if vi > 0 { ",[" } else { "[" });
                for fi in 0..t {
                    s.push_str(if fi > 0 { ",[" } else { "[" });
                    for pi in 0..n {
                        if pi > 0 {
                            s.push(',');
                        }
                        item(s, (vi * t + fi) * n + pi);
                    }
                    s.push(']');
                }
                s.push(']');
            }
            s.push(']');
        };
        nested(&mut s, "tracks", &|s, i| {
            s.push('[');
            json_num(s, self.tracks[2 * i]);
            s.push(',');
            json_num(s, self.tracks[2 * i + 1]);
            s.push(']');
        });
        nested(&mut s, "visibility", &|s, i| {
            json_num(s, self.visibility[i])
        });
        nested(&mut s, "confidence", &|s, i| {
            json_num(s, self.confidence[i])
        });
        nested(&mut s, "visible", &|s, i| {
            s.push_str(if self.visible_at(i, threshold) {
                "true"
            } else {
                "false"
            })
        });
        s.push_str("}\n");
        std::fs::write(path, s).map_err(io_err(path))
    }

    /// Reads a JSON written by [`Tracks::write_json`] (`null` reads as
    /// NaN). Errors name the file.
    pub fn from_json(path: &Path) -> Result<Self> {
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
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let bad = |m: String| Error::Input(format!("{}: {m}", path.display()));
        let doc: Doc = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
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
fn is_visible(visibility: f32, confidence: f32, threshold: f32) -> bool {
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
