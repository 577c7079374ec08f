//! Helpers shared by the CSV readers (the sensor log, telemetry, `frames.csv`): one
//! reader configuration, the reader's own errors at their line, a header checked
//! against the known column names, numeric cells that are finite numbers, and times
//! that increase strictly; every error names the file and the line (and the column
//! where there is one).

// `!(a > b)` is deliberate: it is also true when a value is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::error::{Error, FormatKind, Location, Result};
use csv::StringRecord;
use std::path::Path;

/// A CSV reader over `bytes`: a header row, fields trimmed; `flexible` lets a row have
/// fewer or more fields than the header (missing ones read as empty), else such a row
/// is an error at its line.
pub fn reader(bytes: &[u8], flexible: bool) -> csv::Reader<&[u8]> {
    csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(flexible)
        .trim(csv::Trim::All)
        .from_reader(bytes)
}

/// A CSV reader's error as a format error of `path` at its line (the whole file when
/// it has none).
pub fn error(path: &Path, e: csv::Error) -> Error {
    let line = e.position().map(|p| p.line() as usize).unwrap_or(0);
    let at = if line > 0 {
        Location::Line(line)
    } else {
        Location::Whole
    };
    Error::format(path, at, FormatKind::BadValue, e.to_string())
}

/// The 1-based line a record starts on (the header is line 1; 0 when unknown).
pub fn line_of(rec: &StringRecord) -> usize {
    rec.position().map(|p| p.line() as usize).unwrap_or(0)
}

/// Where each of the `known` columns is in the header (`None`: absent). A column not in
/// `known`, or one named twice, is an error on line 1 naming it (so that a typo is not
/// silently ignored).
pub fn columns<const N: usize>(
    headers: &StringRecord,
    known: [&str; N],
    path: &Path,
) -> Result<[Option<usize>; N]> {
    let unknown: Vec<&str> = headers.iter().filter(|h| !known.contains(h)).collect();
    if let Some(first) = unknown.first() {
        return Err(Error::format(
            path,
            Location::LineColumn(1, (*first).into()),
            FormatKind::Header,
            format!(
                "unknown column(s) `{}` (the columns are {})",
                unknown.join("`, `"),
                known.join(", ")
            ),
        ));
    }
    let mut at = [None; N];
    for (k, name) in known.iter().enumerate() {
        let mut found = headers.iter().enumerate().filter(|(_, h)| h == name);
        at[k] = found.next().map(|(i, _)| i);
        if found.next().is_some() {
            return Err(Error::format(
                path,
                Location::LineColumn(1, (*name).into()),
                FormatKind::Header,
                format!("column `{name}` appears twice in the header"),
            ));
        }
    }
    Ok(at)
}

/// Cell `k` (column `name`) of a record on `line`: `None` when empty, else a finite
/// number, or an error naming the line and column (not a number, NaN or infinite).
pub fn number(
    rec: &StringRecord,
    k: usize,
    name: &str,
    line: usize,
    path: &Path,
) -> Result<Option<f64>> {
    let at = || Location::LineColumn(line, name.into());
    let s = rec.get(k).unwrap_or("");
    if s.is_empty() {
        return Ok(None);
    }
    let v: f64 = s.parse().map_err(|_| {
        Error::format(
            path,
            at(),
            FormatKind::NotNumeric,
            format!("`{}` is not a number", shown(s)),
        )
    })?;
    if !v.is_finite() {
        return Err(Error::format(
            path,
            at(),
            FormatKind::BadValue,
            format!("`{s}`: expected a finite number"),
        ));
    }
    Ok(Some(v))
}

/// Checks that the time `t` (column `name` on `line`) comes strictly after the
/// previous row's `(line, time)`: an equal time is a repeat, an earlier one goes
/// backwards; the error names both lines and both times.
pub fn check_increasing(
    path: &Path,
    name: &str,
    line: usize,
    t: f64,
    prev: Option<(usize, f64)>,
) -> Result<()> {
    match prev {
        Some((prev_line, prev_t)) if !(t > prev_t) => {
            let what = if t == prev_t {
                "repeats"
            } else {
                "goes back from"
            };
            Err(Error::format(
                path,
                Location::LineColumn(line, name.into()),
                FormatKind::BadValue,
                format!(
                    "{name} = {t} s {what} {prev_t} s on line {prev_line}: times must increase strictly"
                ),
            ))
        }
        _ => Ok(()),
    }
}

/// The error of a file (`what`, e.g. "the log") that has a header but no rows.
pub fn header_only(path: &Path, what: &str) -> Error {
    Error::format(
        path,
        Location::Whole,
        FormatKind::Missing,
        format!("{what} has a header but no rows"),
    )
}

/// A field as shown in an error: control characters escaped (a quoted field may hold
/// line breaks, and an error is one line) and at most [`SHOWN_CHARS`] characters.
pub fn shown(s: &str) -> String {
    let mut out: String = s
        .chars()
        .take(SHOWN_CHARS)
        .flat_map(char::escape_debug)
        .collect();
    if s.chars().count() > SHOWN_CHARS {
        out.push('…');
    }
    out
}

/// The most characters of a field an error shows.
pub const SHOWN_CHARS: usize = 40;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_cells() {
        let p = Path::new("x.csv");
        let mut rdr = reader(b"a,b\n1,\n", false);
        let h = rdr.headers().unwrap().clone();
        assert_eq!(
            columns(&h, ["b", "a", "c"], p).unwrap(),
            [Some(1), Some(0), None]
        );
        let e = columns(&h, ["a"], p).unwrap_err().to_string();
        assert!(
            e.contains("x.csv line 1, column `b`") && e.contains("unknown"),
            "{e}"
        );
        let twice = StringRecord::from(vec!["a", "a"]);
        let e = columns(&twice, ["a"], p).unwrap_err().to_string();
        assert!(e.contains("twice"), "{e}");
        let rec = rdr.records().next().unwrap().unwrap();
        assert_eq!(line_of(&rec), 2);
        assert_eq!(number(&rec, 0, "a", 2, p).unwrap(), Some(1.0));
        assert_eq!(number(&rec, 1, "b", 2, p).unwrap(), None);
        let bad = StringRecord::from(vec!["inf"]);
        assert!(number(&bad, 0, "a", 2, p).is_err());
        let e = check_increasing(p, "t_s", 3, 1.0, Some((2, 1.0))).unwrap_err();
        assert!(e.to_string().contains("line 3, column `t_s`"), "{e}");
        assert!(check_increasing(p, "t_s", 3, 1.5, Some((2, 1.0))).is_ok());
    }
}
