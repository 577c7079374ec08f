//! Configuration helpers shared by every TOML reader (filter configuration,
//! scenarios, camera files): parsing with errors that name the line, and range checks
//! that name the key (or, [`Range::check_at`], any other place, such as a CSV cell).

use crate::error::{Error, FormatKind, Location, Result};
use std::path::Path;

/// 1-based line of a byte offset in `text`.
pub fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// Parses TOML into `T`, mapping syntax and type errors to a line of `path`.
pub fn parse_toml<T: serde::de::DeserializeOwned>(text: &str, path: &Path) -> Result<T> {
    toml::from_str(text).map_err(|e| {
        let at = e
            .span()
            .map(|s| Location::Line(line_of(text, s.start)))
            .unwrap_or(Location::Whole);
        Error::format(
            path,
            at,
            FormatKind::BadValue,
            // serde says "field" for what a TOML file calls a key.
            e.message().trim().replace("unknown field", "unknown key"),
        )
    })
}

/// Checks `lo ≤ v ≤ hi` (or `lo < v` when `open_lo`), naming `key` in the error.
pub fn check_range(
    path: &Path,
    key: &str,
    v: f64,
    lo: f64,
    hi: f64,
    open_lo: bool,
    unit: &str,
) -> Result<()> {
    let range = (lo, hi, open_lo, unit);
    check_range_at(path, Location::Key(key.into()), v, range)
}

/// Checks `v` against `(lo, hi, open_lo, unit)`, naming `at` in the error: the body of
/// [`check_range`] and [`Range::check_at`].
fn check_range_at(
    path: &Path,
    at: Location,
    v: f64,
    (lo, hi, open_lo, unit): (f64, f64, bool, &str),
) -> Result<()> {
    let ok = v.is_finite() && (if open_lo { v > lo } else { v >= lo }) && v <= hi;
    if ok {
        return Ok(());
    }
    let lb = if open_lo { "(" } else { "[" };
    Err(Error::format(
        path,
        at,
        FormatKind::BadValue,
        format!("{} is outside {lb}{lo}, {hi}] {unit}", show(v)),
    ))
}

/// A value as an error message shows it: plain up to a million, in scientific notation
/// beyond (so that 1e308 is not printed as a 309-digit number).
fn show(v: f64) -> String {
    if v.is_finite() && v.abs() >= 1e6 {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// A range of valid values for one configuration key, stated once beside the field it
/// bounds (the field's doc names it) and read by the check: `[lo, hi]`, or `(lo, hi]`
/// when `open_lo`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// Lower bound.
    pub lo: f64,
    /// Upper bound (inclusive).
    pub hi: f64,
    /// Whether `lo` itself is excluded.
    pub open_lo: bool,
    /// Unit named in errors (empty for dimensionless values).
    pub unit: &'static str,
}

impl Range {
    /// `[lo, hi]`.
    pub const fn closed(lo: f64, hi: f64, unit: &'static str) -> Range {
        Range {
            lo,
            hi,
            open_lo: false,
            unit,
        }
    }

    /// `(lo, hi]`.
    pub const fn above(lo: f64, hi: f64, unit: &'static str) -> Range {
        Range {
            lo,
            hi,
            open_lo: true,
            unit,
        }
    }

    /// Whether `v` is finite and inside the range.
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite()
            && (if self.open_lo {
                v > self.lo
            } else {
                v >= self.lo
            })
            && v <= self.hi
    }

    /// Checks `v`, naming `key` of `path` in the error (see [`check_range`]).
    pub fn check(&self, path: &Path, key: &str, v: f64) -> Result<()> {
        check_range(path, key, v, self.lo, self.hi, self.open_lo, self.unit)
    }

    /// Checks `v`, naming the place `at` of `path` in the error (a CSV line and
    /// column, say); the message is [`Range::check`]'s.
    pub fn check_at(&self, path: &Path, at: Location, v: f64) -> Result<()> {
        check_range_at(path, at, v, (self.lo, self.hi, self.open_lo, self.unit))
    }
}

/// Re-labels the key of a [`Location::Key`] error with `prefix` (e.g. `filter.` when a
/// table is nested in a scenario); other errors pass through.
pub fn prefix_key(e: Error, prefix: &str) -> Error {
    match e {
        Error::Format {
            path,
            at: Location::Key(k),
            kind,
            detail,
        } => Error::Format {
            path,
            at: Location::Key(format!("{prefix}{k}")),
            kind,
            detail,
        },
        e => e,
    }
}
