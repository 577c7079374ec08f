//! The sensor-log CSV.
//!
//! A header row, then one row per filter step. Columns (any order; extra columns are
//! ignored):
//!
//! | column | unit | meaning |
//! |---|---|---|
//! | `t` | s | time, strictly increasing |
//! | `dx`, `dy` | m | odometry displacement east and north from the previous row to this one (ignored on the first row) |
//! | `alt` | m | vehicle altitude above the DEM's vertical datum |
//! | `agl` | m | radar-altimeter height above ground; empty = no measurement this step |
//! | `true_x`, `true_y` | m | optional truth in the map frame, for scoring (both or neither) |
//! | `q_xx`, `q_xy`, `q_yy` | m² | optional per-step odometry covariance (all three or none); the filter adds `noise.odometry_sigma²` to it |
//!
//! The measured terrain height of a row is `alt − (agl − altimeter_bias)`. A log with a
//! missing column, a non-numeric, NaN or infinite field, a value outside its column's
//! physical range ([`COLUMN_RANGES`]), or a non-increasing `t` is refused with an error
//! naming the line, the column and the range.

use crate::csv_input;
use crate::error::{Error, FormatKind, Location, Result};
use std::path::Path;

/// The physical range of each numeric column: (column, lowest, highest, unit). Values
/// outside are refused rather than carried into 300-digit outputs.
pub const COLUMN_RANGES: [(&str, f64, f64, &str); 10] = [
    ("t", -1e9, 1e9, "s"),
    ("dx", -1e5, 1e5, "m"),
    ("dy", -1e5, 1e5, "m"),
    ("alt", -1e4, 1e5, "m"),
    ("agl", -1e3, 1e5, "m"),
    ("true_x", -1e8, 1e8, "m"),
    ("true_y", -1e8, 1e8, "m"),
    ("q_xx", -1e10, 1e10, "m²"),
    ("q_xy", -1e10, 1e10, "m²"),
    ("q_yy", -1e10, 1e10, "m²"),
];

/// One row of a sensor log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRow {
    /// 1-based line in the file (the header is line 1).
    pub line: usize,
    pub t: f64,
    pub dx: f64,
    pub dy: f64,
    pub alt: f64,
    pub agl: Option<f64>,
    pub truth: Option<[f64; 2]>,
    /// Per-step odometry covariance `[[q_xx, q_xy], [q_xy, q_yy]]` (m²).
    pub q: Option<[[f64; 2]; 2]>,
}

impl LogRow {
    /// The measured terrain height `alt − (agl − bias)`, if the row has an altimeter
    /// reading.
    pub fn terrain_height(&self, altimeter_bias: f64) -> Option<f64> {
        self.agl.map(|agl| self.alt - (agl - altimeter_bias))
    }
}

const REQUIRED: [&str; 5] = ["t", "dx", "dy", "alt", "agl"];

/// Reads and validates a sensor log.
pub fn read(path: &Path) -> Result<Vec<LogRow>> {
    let text = crate::fsio::read_bytes(path)?;
    parse(&text, path)
}

/// Parses sensor-log CSV bytes (`path` names the source in errors).
pub fn parse(bytes: &[u8], path: &Path) -> Result<Vec<LogRow>> {
    let mut rdr = csv_input::reader(bytes, true);
    let csv_err = |e: csv::Error| csv_input::error(path, e);
    let headers = rdr.headers().map_err(csv_err)?.clone();
    let cols = Columns::from_header(&headers, path)?;
    let mut rows: Vec<LogRow> = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(csv_err)?;
        let row = cols.row(&rec, rows.last().map(|r| r.t), path)?;
        rows.push(row);
    }
    if rows.is_empty() {
        return Err(csv_input::header_only(path, "the log"));
    }
    Ok(rows)
}

/// Where each column of a log is: the required ones, and the optional truth and
/// covariance groups (all of a group or none).
struct Columns {
    required: [usize; 5],
    truth: Option<(usize, usize)>,
    q: Option<[usize; 3]>,
}

impl Columns {
    /// Finds the columns of a header (line 1 of `path`).
    fn from_header(headers: &csv::StringRecord, path: &Path) -> Result<Columns> {
        let col = |name: &str| headers.iter().position(|h| h == name);
        let header_err =
            |why: String| Error::format(path, Location::Line(1), FormatKind::Missing, why);
        let mut required = [0usize; 5];
        for (k, name) in REQUIRED.iter().enumerate() {
            required[k] = col(name).ok_or_else(|| {
                header_err(format!(
                    "no `{name}` column in the header (need t, dx, dy, alt, agl; optional true_x, true_y, q_xx, q_xy, q_yy)"
                ))
            })?;
        }
        let truth = match (col("true_x"), col("true_y")) {
            (Some(x), Some(y)) => Some((x, y)),
            (None, None) => None,
            _ => {
                return Err(header_err(
                    "`true_x` and `true_y` must both be present or both absent".into(),
                ))
            }
        };
        let q = match (col("q_xx"), col("q_xy"), col("q_yy")) {
            (Some(a), Some(b), Some(c)) => Some([a, b, c]),
            (None, None, None) => None,
            _ => {
                return Err(header_err(
                    "`q_xx`, `q_xy` and `q_yy` must all be present or all absent".into(),
                ))
            }
        };
        Ok(Columns { required, truth, q })
    }

    /// Parses one record; `prev_t` is the previous row's time (t must increase).
    fn row(&self, rec: &csv::StringRecord, prev_t: Option<f64>, path: &Path) -> Result<LogRow> {
        let line = csv_input::line_of(rec);
        let field =
            |k: usize, name: &str, optional: bool| field(rec, k, name, optional, line, path);
        let at = |name: &str| Location::LineColumn(line, name.into());
        let req = |k: usize| -> Result<f64> {
            Ok(field(self.required[k], REQUIRED[k], false)?.expect("required field is Some"))
        };
        let t = req(0)?;
        if let Some(prev) = prev_t {
            if t <= prev {
                return Err(Error::format(
                    path,
                    at("t"),
                    FormatKind::BadValue,
                    format!("t = {t} s does not increase (previous row: {prev} s)"),
                ));
            }
        }
        let agl = field(self.required[4], "agl", true)?;
        let truth = match self.truth {
            Some((a, b)) => match (field(a, "true_x", true)?, field(b, "true_y", true)?) {
                (Some(x), Some(y)) => Some([x, y]),
                (None, None) => None,
                _ => {
                    return Err(Error::format(
                        path,
                        at("true_x"),
                        FormatKind::Missing,
                        "true_x and true_y must both be given or both empty",
                    ))
                }
            },
            None => None,
        };
        let q = match self.q {
            Some([a, b, c]) => {
                let xx = field(a, "q_xx", false)?.expect("required");
                let xy = field(b, "q_xy", false)?.expect("required");
                let yy = field(c, "q_yy", false)?.expect("required");
                if !(xx >= 0.0 && yy >= 0.0 && xx * yy - xy * xy >= -1e-9 * xx * yy) {
                    return Err(Error::format(
                        path,
                        at("q_xx"),
                        FormatKind::BadValue,
                        "q_xx, q_xy, q_yy do not form a positive semi-definite covariance",
                    ));
                }
                Some([[xx, xy], [xy, yy]])
            }
            None => None,
        };
        Ok(LogRow {
            line,
            t,
            dx: req(1)?,
            dy: req(2)?,
            alt: req(3)?,
            agl,
            truth,
            q,
        })
    }
}

/// Field `k` (column `name`) of a record on `line`: `None` when empty and `optional`,
/// else a finite number or an error naming the line and column.
fn field(
    rec: &csv::StringRecord,
    k: usize,
    name: &str,
    optional: bool,
    line: usize,
    path: &Path,
) -> Result<Option<f64>> {
    let at = || Location::LineColumn(line, name.into());
    let Some(v) = csv_input::number(rec, k, name, line, path)? else {
        if optional {
            return Ok(None);
        }
        return Err(Error::format(
            path,
            at(),
            FormatKind::Missing,
            "empty field: expected a number",
        ));
    };
    if let Some(&(_, lo, hi, unit)) = COLUMN_RANGES.iter().find(|r| r.0 == name) {
        if !(lo..=hi).contains(&v) {
            return Err(Error::format(
                path,
                at(),
                FormatKind::BadValue,
                format!("{v} {unit} is outside [{lo:e}, {hi:e}] {unit}"),
            ));
        }
    }
    Ok(Some(v))
}

/// The largest per-step odometry σ (m) of a log: the square root of the largest
/// eigenvalue of any row's `q`; 0 without covariances.
pub fn largest_step_sigma_m(rows: &[LogRow]) -> f64 {
    rows.iter()
        .filter_map(|r| r.q)
        .map(|[[a, b], [_, c]]| {
            let m = 0.5 * (a + c);
            (m + (0.5 * (a - c)).hypot(b)).max(0.0).sqrt()
        })
        .fold(0.0, f64::max)
}

/// Formats rows as sensor-log CSV (with truth and covariance columns when every row
/// has them).
pub fn to_csv(rows: &[LogRow]) -> String {
    let truth = rows.iter().all(|r| r.truth.is_some());
    let q = rows.iter().all(|r| r.q.is_some());
    let mut s = String::from("t,dx,dy,alt,agl");
    if truth {
        s.push_str(",true_x,true_y");
    }
    if q {
        s.push_str(",q_xx,q_xy,q_yy");
    }
    s.push('\n');
    for r in rows {
        s.push_str(&format!("{},{},{},{},", r.t, r.dx, r.dy, r.alt));
        if let Some(a) = r.agl {
            s.push_str(&format!("{a}"));
        }
        if truth {
            let [x, y] = r.truth.expect("checked");
            s.push_str(&format!(",{x},{y}"));
        }
        if q {
            let c = r.q.expect("checked");
            s.push_str(&format!(",{},{},{}", c[0][0], c[0][1], c[1][1]));
        }
        s.push('\n');
    }
    s
}

/// Writes rows as a sensor log, atomically.
pub fn write(path: &Path, rows: &[LogRow]) -> Result<()> {
    crate::fsio::write_csv(path, &to_csv(rows))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> Result<Vec<LogRow>> {
        parse(s.as_bytes(), Path::new("log.csv"))
    }

    #[test]
    fn parses_and_round_trips() {
        let rows = p(
            "t,dx,dy,alt,agl,extra,true_x,true_y\n0,0,0,2000,1500,x,1,2\n1,30,0.5,2000,,y,31,2\n",
        )
        .unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[1].agl, None);
        assert_eq!(rows[0].truth, Some([1.0, 2.0]));
        assert_eq!(rows[0].terrain_height(0.7), Some(2000.0 - 1499.3));
        assert_eq!(rows[1].line, 3);
        let back = p(&to_csv(&rows)).unwrap();
        assert_eq!(back[1].dx, 30.0);
        assert_eq!(back[1].truth, rows[1].truth);
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = p("t,dx,dy,alt\n0,0,0,1\n").unwrap_err();
        assert_eq!(e.format_kind(), Some(FormatKind::Missing));
        assert!(e.to_string().contains("agl"), "{e}");
        let e = p("t,dx,dy,alt,agl\n0,0,0,1,2\n1,abc,0,1,2\n").unwrap_err();
        assert!(e.to_string().contains("line 3, column `dx`"), "{e}");
        assert_eq!(e.format_kind(), Some(FormatKind::NotNumeric));
        let e = p("t,dx,dy,alt,agl\n0,0,0,1,2\n1,1e300,0,1,2\n").unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("line 3, column `dx`") && m.contains("1e5"),
            "{m}"
        );
        // A quoted field across lines: the error is still one short line.
        let e = p("t,dx,dy,alt,agl\n0,0,0,1,2\n1,\"0\n2,3,4,5,6\n7\",0,1,2\n").unwrap_err();
        let m = e.to_string();
        assert!(
            !m.contains('\n') && m.contains("\\n") && m.contains("`dx`"),
            "{m}"
        );
        let e = p("t,dx,dy,alt,agl\n0,0,0,1,2\n1,0,NaN,1,2\n").unwrap_err();
        assert!(e.to_string().contains("column `dy`"), "{e}");
        let e = p("t,dx,dy,alt,agl\n0,0,0,1,2\n0,0,0,1,2\n").unwrap_err();
        assert!(e.to_string().contains("line 3, column `t`"), "{e}");
        let e = p("t,dx,dy,alt,agl\n0,0,0,1,2\n1,0,0\n").unwrap_err();
        assert!(e.to_string().contains("line 3"), "{e}");
        assert!(p("t,dx,dy,alt,agl\n").is_err());
    }
}
