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
//! missing column, a non-numeric, NaN or infinite field, or a non-increasing `t` is
//! refused with an error naming the line and the column.

use crate::error::{Error, FormatKind, Location, Result};
use std::path::Path;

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
    let text = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse(&text, path)
}

/// Parses sensor-log CSV bytes (`path` names the source in errors).
pub fn parse(bytes: &[u8], path: &Path) -> Result<Vec<LogRow>> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(bytes);
    let csv_err = |e: csv::Error| {
        let line = e.position().map(|p| p.line() as usize).unwrap_or(0);
        let at = if line > 0 {
            Location::Line(line)
        } else {
            Location::Whole
        };
        Error::format(path, at, FormatKind::BadValue, e.to_string())
    };
    let headers = rdr.headers().map_err(csv_err)?.clone();
    let col = |name: &str| headers.iter().position(|h| h == name);
    let mut idx = [0usize; 5];
    for (k, name) in REQUIRED.iter().enumerate() {
        idx[k] = col(name).ok_or_else(|| {
            Error::format(
                path,
                Location::Line(1),
                FormatKind::Missing,
                format!(
                    "no `{name}` column in the header (need t, dx, dy, alt, agl; optional true_x, true_y, q_xx, q_xy, q_yy)"
                ),
            )
        })?;
    }
    let pair = |a: &str, b: &str| -> Result<Option<(usize, usize)>> {
        match (col(a), col(b)) {
            (Some(x), Some(y)) => Ok(Some((x, y))),
            (None, None) => Ok(None),
            _ => Err(Error::format(
                path,
                Location::Line(1),
                FormatKind::Missing,
                format!("`{a}` and `{b}` must both be present or both absent"),
            )),
        }
    };
    let truth_idx = pair("true_x", "true_y")?;
    let q_idx = match (col("q_xx"), col("q_xy"), col("q_yy")) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        (None, None, None) => None,
        _ => {
            return Err(Error::format(
                path,
                Location::Line(1),
                FormatKind::Missing,
                "`q_xx`, `q_xy` and `q_yy` must all be present or all absent",
            ))
        }
    };
    let mut rows: Vec<LogRow> = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(csv_err)?;
        let line = rec.position().map(|p| p.line() as usize).unwrap_or(0);
        let field = |k: usize, name: &str, optional: bool| -> Result<Option<f64>> {
            let s = rec.get(k).unwrap_or("");
            if s.is_empty() {
                if optional {
                    return Ok(None);
                }
                return Err(Error::format(
                    path,
                    Location::LineColumn(line, name.into()),
                    FormatKind::Missing,
                    "empty field: expected a number",
                ));
            }
            let v: f64 = s.parse().map_err(|_| {
                Error::format(
                    path,
                    Location::LineColumn(line, name.into()),
                    FormatKind::NotNumeric,
                    format!("`{s}` is not a number"),
                )
            })?;
            if !v.is_finite() {
                return Err(Error::format(
                    path,
                    Location::LineColumn(line, name.into()),
                    FormatKind::BadValue,
                    format!("`{s}`: expected a finite number"),
                ));
            }
            Ok(Some(v))
        };
        let req = |k: usize| -> Result<f64> {
            Ok(field(idx[k], REQUIRED[k], false)?.expect("required field is Some"))
        };
        let t = req(0)?;
        if let Some(prev) = rows.last() {
            if t <= prev.t {
                return Err(Error::format(
                    path,
                    Location::LineColumn(line, "t".into()),
                    FormatKind::BadValue,
                    format!("t = {t} s does not increase (previous row: {} s)", prev.t),
                ));
            }
        }
        let agl = field(idx[4], "agl", true)?;
        let truth = match truth_idx {
            Some((a, b)) => {
                let x = field(a, "true_x", true)?;
                let y = field(b, "true_y", true)?;
                match (x, y) {
                    (Some(x), Some(y)) => Some([x, y]),
                    (None, None) => None,
                    _ => {
                        return Err(Error::format(
                            path,
                            Location::LineColumn(line, "true_x".into()),
                            FormatKind::Missing,
                            "true_x and true_y must both be given or both empty",
                        ))
                    }
                }
            }
            None => None,
        };
        let q = match q_idx {
            Some([a, b, c]) => {
                let xx = field(a, "q_xx", false)?.expect("required");
                let xy = field(b, "q_xy", false)?.expect("required");
                let yy = field(c, "q_yy", false)?.expect("required");
                if !(xx >= 0.0 && yy >= 0.0 && xx * yy - xy * xy >= -1e-9 * xx * yy) {
                    return Err(Error::format(
                        path,
                        Location::LineColumn(line, "q_xx".into()),
                        FormatKind::BadValue,
                        "q_xx, q_xy, q_yy do not form a positive semi-definite covariance",
                    ));
                }
                Some([[xx, xy], [xy, yy]])
            }
            None => None,
        };
        rows.push(LogRow {
            line,
            t,
            dx: req(1)?,
            dy: req(2)?,
            alt: req(3)?,
            agl,
            truth,
            q,
        });
    }
    if rows.is_empty() {
        return Err(Error::format(
            path,
            Location::Whole,
            FormatKind::Missing,
            "the log has a header but no rows",
        ));
    }
    Ok(rows)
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
    crate::fsio::write_atomic(path, to_csv(rows).as_bytes())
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
        let e = p("t,dx,dy,alt,agl\n0,0,0,1,2\n1,0,NaN,1,2\n").unwrap_err();
        assert!(e.to_string().contains("column `dy`"), "{e}");
        let e = p("t,dx,dy,alt,agl\n0,0,0,1,2\n0,0,0,1,2\n").unwrap_err();
        assert!(e.to_string().contains("line 3, column `t`"), "{e}");
        let e = p("t,dx,dy,alt,agl\n0,0,0,1,2\n1,0,0\n").unwrap_err();
        assert!(e.to_string().contains("line 3"), "{e}");
        assert!(p("t,dx,dy,alt,agl\n").is_err());
    }
}
