//! Query points from a file: CSV or JSON (detected by content), grouped
//! into the scene's `[V][N][3]` (t, x, y) layout.
//!
//! * CSV: a header naming the columns `view,t,x,y` and optionally `point`
//!   (any order), then one row per query; `#` comments and blank lines are
//!   skipped.
//! * JSON: a list of objects `{"view": ..., "t": ..., "x": ..., "y": ...,
//!   "point": ...}` (`point` optional), or an object whose `queries` is
//!   that list.
//!
//! `view` is a view name or index (a name match wins); `t` the frame
//! (an integer in [0, T)); (x, y) pixels with centres at integers, inside
//! the frame ([-0.5, W-0.5] x [-0.5, H-0.5]). Rows with the same `point`
//! are one scene point seen in several views; without `point` the n-th
//! query of each view is point n. A point not queried in a view gets the
//! "not queried" frame T there (what lifting and MV-TAP read).

use std::collections::HashMap;
use std::path::Path;

use serde_json::Value;

use super::input_file::{finite_f32, read_text, InputFileError};

/// What the queries are checked against.
#[derive(Debug, Clone, Copy)]
pub struct QueryRequest<'a> {
    /// View names in the scene's order (an npz scene: "0", "1", ...).
    pub views: &'a [String],
    /// Frames T.
    pub frames: usize,
    /// Frame width W in pixels.
    pub width: usize,
    /// Frame height H in pixels.
    pub height: usize,
}

/// Queries in the scene's layout.
#[derive(Debug, Clone, PartialEq)]
pub struct Queries {
    /// `[V][N][3]` (t, x, y); t = T where a point is not queried.
    pub queries: Vec<f32>,
    /// Points N.
    pub points: usize,
}

/// One query as read, before grouping.
struct Row {
    /// Where it is, for messages: `line N` or `query N`.
    at: Where,
    view: usize,
    point: Option<String>,
    t: f32,
    x: f32,
    y: f32,
}

#[derive(Clone, Copy)]
enum Where {
    Line(usize),
    Entry(usize),
}

fn fail(path: &Path, at: Where, m: String) -> InputFileError {
    match at {
        Where::Line(l) => InputFileError::at(path, l, m),
        Where::Entry(i) => InputFileError::new(path, format!("query {i}: {m}")),
    }
}

/// Writes `[V][N][3]` (t, x, y) queries as the CSV [`read_queries`] reads:
/// header `point,view,t,x,y`, one row per view in which a point is queried
/// (t < `frames`), views by `view_names` (quoted where a name holds a comma
/// or a quote), values written so that they read back bit for bit; the
/// file is written atomically ([`crate::io::output`]).
pub fn write_queries_csv(
    path: &Path,
    queries: &[f32],
    view_names: &[String],
    frames: usize,
) -> Result<(), InputFileError> {
    let views = view_names.len();
    if views == 0 || !queries.len().is_multiple_of(views * 3) {
        return Err(InputFileError::new(
            path,
            format!(
                "{} query values do not fill {views} views x N x 3",
                queries.len()
            ),
        ));
    }
    let n = queries.len() / (views * 3);
    super::output::write_atomic(path, |out| {
        let mut w = csv::Writer::from_writer(out);
        w.write_record(["point", "view", "t", "x", "y"])?;
        for p in 0..n {
            for (v, name) in view_names.iter().enumerate() {
                let q = &queries[(v * n + p) * 3..][..3];
                if (q[0].trunc() as usize) < frames {
                    w.write_record([
                        &p.to_string(),
                        name,
                        &q[0].trunc().to_string(),
                        &q[1].to_string(),
                        &q[2].to_string(),
                    ])?;
                }
            }
        }
        w.flush()
    })
    .map_err(|e| InputFileError::new(path, e.to_string()))
}

/// Reads CSV or JSON queries (by content: JSON starts with `[` or `{`).
pub fn read_queries(path: &Path, request: &QueryRequest<'_>) -> Result<Queries, InputFileError> {
    parse_queries(path, &read_text(path)?, request)
}

/// [`read_queries`] on text already read (`path` names it in messages).
pub fn parse_queries(
    path: &Path,
    text: &str,
    request: &QueryRequest<'_>,
) -> Result<Queries, InputFileError> {
    let head = text.trim_start();
    let rows = if head.starts_with('[') || head.starts_with('{') {
        parse_json(path, text, request)?
    } else {
        parse_csv(path, text, request)?
    };
    group(path, rows, request)
}

/// A point id as the user means it: a number is the same id however it is
/// written (`1`, `1.0`, `01`, `"1"`), anything else is the text itself;
/// an empty id is an error.
fn point_id(raw: &str) -> Result<String, String> {
    let s = raw.trim();
    if s.is_empty() {
        return Err(
            "the point id is empty (give every query an id, or leave the column out)".into(),
        );
    }
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x.fract() == 0.0 && x.abs() < 9.0e15 => {
            Ok(format!("{}", x as i64))
        }
        Ok(x) if x.is_finite() => Ok(format!("{x}")),
        _ => Ok(s.to_string()),
    }
}

fn view_index(request: &QueryRequest<'_>, s: &str) -> Result<usize, String> {
    if let Some(v) = request.views.iter().position(|n| n == s) {
        return Ok(v);
    }
    match s.parse::<usize>() {
        Ok(v) if v < request.views.len() => Ok(v),
        _ => Err(format!(
            "view `{s}` is neither a view name ({}) nor an index below {}",
            request.views.join(", "),
            request.views.len()
        )),
    }
}

/// Checks one query's frame and position.
fn check(request: &QueryRequest<'_>, t: f64, x: f64, y: f64) -> Result<(), String> {
    let (w, h, tn) = (request.width as f64, request.height as f64, request.frames);
    if !(t.is_finite() && x.is_finite() && y.is_finite()) {
        return Err(format!("t, x, y must be finite, got ({t}, {x}, {y})"));
    }
    for (what, v) in [("x", x), ("y", y)] {
        if v != 0.0 {
            finite_f32(v).map_err(|m| format!("{what}: {m}"))?;
        }
    }
    if t < 0.0 || t.fract() != 0.0 || t >= tn as f64 {
        return Err(format!("frame t = {t} is not an integer in [0, {tn})"));
    }
    if !(x >= -0.5 && x <= w - 0.5 && y >= -0.5 && y <= h - 0.5) {
        return Err(format!(
            "({x}, {y}) lies outside the {}x{} frame (pixel centres at integers: x in [-0.5, {}], y in [-0.5, {}])",
            request.width,
            request.height,
            w - 0.5,
            h - 0.5
        ));
    }
    Ok(())
}

fn parse_csv(
    path: &Path,
    text: &str,
    request: &QueryRequest<'_>,
) -> Result<Vec<Row>, InputFileError> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let line_of = |r: &csv::StringRecord| r.position().map_or(0, |p| p.line() as usize);
    let mut records = reader.records().filter(|r| match r {
        Ok(r) => !r.iter().all(str::is_empty),
        Err(_) => true,
    });
    let not_csv = |e: csv::Error| {
        let line = e.position().map_or(0, |p| p.line() as usize);
        InputFileError::at(path, line, format!("not CSV: {e}"))
    };
    let Some(header) = records.next().transpose().map_err(not_csv)? else {
        return Err(InputFileError::new(
            path,
            "no header: expected `view,t,x,y`",
        ));
    };
    let hline = line_of(&header);
    let cols: Vec<String> = header.iter().map(str::to_lowercase).collect();
    let col = |name: &str| cols.iter().position(|c| c == name);
    let (Some(cv), Some(ct), Some(cx), Some(cy)) = (col("view"), col("t"), col("x"), col("y"))
    else {
        return Err(InputFileError::at(
            path,
            hline,
            format!(
                "the header `{}` must name the columns view, t, x, y (and optionally point)",
                header.iter().collect::<Vec<_>>().join(",")
            ),
        ));
    };
    let cp = col("point");
    let mut rows = Vec::new();
    for record in records {
        let f = record.map_err(not_csv)?;
        let at = Where::Line(line_of(&f));
        if f.len() != cols.len() {
            return Err(fail(
                path,
                at,
                format!("{} fields, the header has {}", f.len(), cols.len()),
            ));
        }
        let num = |i: usize, what: &str| {
            f[i].parse::<f64>()
                .map_err(|_| fail(path, at, format!("{what} `{}` is not a number", &f[i])))
        };
        let view = view_index(request, &f[cv]).map_err(|m| fail(path, at, m))?;
        let (t, x, y) = (num(ct, "t")?, num(cx, "x")?, num(cy, "y")?);
        check(request, t, x, y).map_err(|m| fail(path, at, m))?;
        rows.push(Row {
            at,
            view,
            point: cp
                .map(|i| point_id(&f[i]))
                .transpose()
                .map_err(|m| fail(path, at, m))?,
            t: t as f32,
            x: x as f32,
            y: y as f32,
        });
    }
    Ok(rows)
}

fn parse_json(
    path: &Path,
    text: &str,
    request: &QueryRequest<'_>,
) -> Result<Vec<Row>, InputFileError> {
    let root: Value = super::json_strict::parse(text)
        .map_err(|e| InputFileError::at(path, e.line(), format!("invalid JSON: {e}")))?;
    let list = match &root {
        Value::Array(a) => a,
        Value::Object(o) => o.get("queries").and_then(Value::as_array).ok_or_else(|| {
            InputFileError::new(
                path,
                "expected a list of queries or an object with `queries`",
            )
        })?,
        _ => return Err(InputFileError::new(path, "expected a list of queries")),
    };
    let mut rows = Vec::new();
    for (i, q) in list.iter().enumerate() {
        let at = Where::Entry(i);
        let o = q
            .as_object()
            .ok_or_else(|| fail(path, at, "expected an object {view, t, x, y}".into()))?;
        let num = |k: &str| {
            o.get(k)
                .and_then(Value::as_f64)
                .ok_or_else(|| fail(path, at, format!("`{k}` is missing or not a number")))
        };
        let view = match o.get("view") {
            Some(Value::String(s)) => view_index(request, s),
            Some(Value::Number(n)) => view_index(request, &n.to_string()),
            _ => Err("`view` (a name or an index) is missing".into()),
        }
        .map_err(|m| fail(path, at, m))?;
        let (t, x, y) = (num("t")?, num("x")?, num("y")?);
        check(request, t, x, y).map_err(|m| fail(path, at, m))?;
        let point = match o.get("point") {
            None => None,
            Some(Value::String(s)) => Some(point_id(s).map_err(|m| fail(path, at, m))?),
            Some(Value::Number(n)) => {
                Some(point_id(&n.to_string()).map_err(|m| fail(path, at, m))?)
            }
            Some(_) => {
                return Err(fail(
                    path,
                    at,
                    "`point` must be a number or a string".into(),
                ))
            }
        };
        rows.push(Row {
            at,
            view,
            point,
            t: t as f32,
            x: x as f32,
            y: y as f32,
        });
    }
    Ok(rows)
}

/// Groups rows into `[V][N][3]`: by `point` id in order of first
/// appearance, else the n-th row of each view is point n.
fn group(
    path: &Path,
    rows: Vec<Row>,
    request: &QueryRequest<'_>,
) -> Result<Queries, InputFileError> {
    let v = request.views.len();
    if rows.is_empty() {
        return Err(InputFileError::new(path, "no queries"));
    }
    let with_ids = rows.iter().filter(|r| r.point.is_some()).count();
    if with_ids != 0 && with_ids != rows.len() {
        return Err(InputFileError::new(
            path,
            "give `point` for every query or for none",
        ));
    }
    let mut column = Vec::with_capacity(rows.len());
    if with_ids > 0 {
        let mut ids: HashMap<&str, usize> = HashMap::new();
        for r in &rows {
            let next = ids.len();
            column.push(*ids.entry(r.point.as_deref().expect("ids")).or_insert(next));
        }
    } else {
        let mut count = vec![0usize; v];
        for r in &rows {
            column.push(count[r.view]);
            count[r.view] += 1;
        }
    }
    let n = column.iter().max().map_or(0, |m| m + 1);
    let mut q = vec![0.0f32; v * n * 3];
    for chunk in q.chunks_exact_mut(3) {
        chunk[0] = request.frames as f32;
    }
    let mut filled: HashMap<(usize, usize), Where> = HashMap::new();
    for (r, &p) in rows.iter().zip(&column) {
        if filled.insert((r.view, p), r.at).is_some() {
            return Err(fail(
                path,
                r.at,
                format!(
                    "point {} is queried twice in view {}",
                    r.point.as_deref().unwrap_or(&p.to_string()),
                    request.views[r.view]
                ),
            ));
        }
        q[(r.view * n + p) * 3..][..3].copy_from_slice(&[r.t, r.x, r.y]);
    }
    Ok(Queries {
        queries: q,
        points: n,
    })
}
