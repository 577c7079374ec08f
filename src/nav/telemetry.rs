//! TELEMETRY.csv: a flight's altimeter, altitude and attitude readings, each row at its
//! own time, for the navigator (and the truth, for scoring).
//!
//! A header row, then one row per reading time, comma-separated; columns by name, in
//! any order:
//!
//! | column | unit | meaning | range |
//! |---|---|---|---|
//! | `t_s` | s | time (required; strictly increasing) | [0, 1e10] |
//! | `agl_m` | m | radar altimeter: height above the ground | (0, 1e5] |
//! | `alt_m` | m | altitude above the DEM's vertical datum | (−1e3, 1e5] |
//! | `roll_deg`, `pitch_deg`, `yaw_deg` | ° | airframe attitude, z-y-x Euler angles relative to NED (all three or none) | roll, yaw [−360, 360]; pitch [−90, 90] |
//! | `qw`, `qx`, `qy`, `qz` | | airframe attitude, the quaternion body → NED (all four or none) | `\|q\|` within [`QUATERNION_NORM_TOLERANCE`] of 1 |
//! | `truth_x_m`, `truth_y_m` | m | true position in the map frame, for scoring (both or none) | [−1e8, 1e8] |
//!
//! The attitude conventions (body x forward, y right, z down; yaw, then pitch, then
//! roll) are [`crate::vision::mount`]'s, as autopilots report them (MAVLink ATTITUDE,
//! ATTITUDE_QUATERNION). A quaternion is normalised on read; the tolerance on its norm
//! (1e-3) admits components rounded to 4 decimals (a norm error up to 2e-4) and refuses
//! a wrong column order or a missing component.
//!
//! An empty cell is no reading in that column on that row: a row may carry any subset
//! of the readings (an altimeter at 10 Hz and an attitude at 50 Hz share one file), but
//! the cells of one group (the three angles, the four quaternion components, the two
//! truth coordinates) are all given or all empty, and a row gives its attitude at most
//! once (Euler angles or a quaternion). An unknown column, a column named twice, half a
//! group in the header or on a row, a cell that is not a finite number, a value outside
//! its range, and a time equal to or earlier than the previous row's are errors naming
//! the file, the line and the column.

// `!(a > b)` is deliberate: it is also true when a value is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::csv_input;
use crate::error::{Error, FormatKind, Location, Result};
use crate::toml_input::Range;
use crate::vision::mount::AirframeAttitude;
use csv::StringRecord;
use nalgebra::{Quaternion, UnitQuaternion};
use std::path::Path;

/// Range of `t_s` (also of `frames.csv`'s times).
pub const TIME_RANGE: Range = Range::closed(0.0, 1e10, "s");
/// Range of `agl_m`.
pub const AGL_RANGE: Range = Range::above(0.0, 1e5, "m");
/// Range of `alt_m`.
pub const ALT_RANGE: Range = Range::above(-1e3, 1e5, "m");
/// Range of `roll_deg` and `yaw_deg`.
pub const ROLL_YAW_RANGE: Range = Range::closed(-360.0, 360.0, "°");
/// Range of `pitch_deg`.
pub const PITCH_RANGE: Range = Range::closed(-90.0, 90.0, "°");
/// Range of `truth_x_m` and `truth_y_m`.
pub const TRUTH_RANGE: Range = Range::closed(-1e8, 1e8, "m");
/// How far the norm of a row's quaternion may be from 1 (see the module docs).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// The columns of TELEMETRY.csv, in the order [`Telemetry::to_csv`] writes them.
pub const COLUMNS: [&str; 12] = [
    "t_s",
    "agl_m",
    "alt_m",
    "roll_deg",
    "pitch_deg",
    "yaw_deg",
    "qw",
    "qx",
    "qy",
    "qz",
    "truth_x_m",
    "truth_y_m",
];

/// The index in [`COLUMNS`] of the first column of each group, and its size.
const EULER: (usize, usize) = (3, 3);
const QUATERNION: (usize, usize) = (6, 4);
const TRUTH: (usize, usize) = (10, 2);

/// The range of a column ([`COLUMNS`]); the quaternion's components are checked by
/// their norm.
fn range_of(name: &str) -> Option<Range> {
    match name {
        "t_s" => Some(TIME_RANGE),
        "agl_m" => Some(AGL_RANGE),
        "alt_m" => Some(ALT_RANGE),
        "roll_deg" | "yaw_deg" => Some(ROLL_YAW_RANGE),
        "pitch_deg" => Some(PITCH_RANGE),
        "truth_x_m" | "truth_y_m" => Some(TRUTH_RANGE),
        _ => None,
    }
}

/// One row of TELEMETRY.csv.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TelemetryRow {
    /// 1-based line in the file (the header is line 1).
    pub line: usize,
    /// Time (s).
    pub t_s: f64,
    /// Radar altimeter: height above the ground (m).
    pub agl_m: Option<f64>,
    /// Altitude above the DEM's vertical datum (m).
    pub alt_m: Option<f64>,
    /// The airframe's attitude (Euler angles in radians, or the normalised quaternion).
    pub attitude: Option<AirframeAttitude>,
    /// True position in the map frame (m), for scoring.
    pub truth: Option<[f64; 2]>,
}

/// A flight's telemetry (format in the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Telemetry {
    /// The rows, in time order (strictly increasing `t_s`).
    pub rows: Vec<TelemetryRow>,
}

impl Telemetry {
    /// Reads and checks a TELEMETRY.csv file.
    pub fn read(path: &Path) -> Result<Telemetry> {
        Self::parse(&crate::fsio::read_bytes(path)?, path)
    }

    /// Parses TELEMETRY.csv bytes (`path` names the source in errors).
    pub fn parse(bytes: &[u8], path: &Path) -> Result<Telemetry> {
        let mut rdr = csv_input::reader(bytes, false);
        let headers = rdr
            .headers()
            .map_err(|e| csv_input::error(path, e))?
            .clone();
        let cols = Columns::from_header(&headers, path)?;
        let mut rows: Vec<TelemetryRow> = Vec::new();
        for rec in rdr.records() {
            let rec = rec.map_err(|e| csv_input::error(path, e))?;
            let row = Cells {
                rec: &rec,
                line: csv_input::line_of(&rec),
                path,
            }
            .row(&cols)?;
            let prev = rows.last().map(|r| (r.line, r.t_s));
            csv_input::check_increasing(path, "t_s", row.line, row.t_s, prev)?;
            rows.push(row);
        }
        if rows.is_empty() {
            return Err(csv_input::header_only(path, "the telemetry"));
        }
        Ok(Telemetry { rows })
    }

    /// The telemetry as TELEMETRY.csv: `t_s` and every column some row has a reading
    /// in ([`COLUMNS`] order; Euler angles in degrees, each number in the shortest form
    /// that reads back as the same `f64`). Parsing it gives these rows back (the lines
    /// renumbered; an Euler angle to the last bit or so of its degree conversion).
    pub fn to_csv(&self) -> String {
        let rows = &self.rows;
        let has = |f: fn(&TelemetryRow) -> bool| rows.iter().any(f);
        let shown = [
            true,
            has(|r| r.agl_m.is_some()),
            has(|r| r.alt_m.is_some()),
            has(|r| matches!(r.attitude, Some(AirframeAttitude::Euler { .. }))),
            has(|r| matches!(r.attitude, Some(AirframeAttitude::Quaternion(_)))),
            has(|r| r.truth.is_some()),
        ];
        let mut s = String::new();
        let header: Vec<&[&str]> = groups()
            .iter()
            .zip(shown)
            .filter(|(_, on)| *on)
            .map(|(g, _)| *g)
            .collect();
        s.push_str(&header.concat().join(","));
        s.push('\n');
        for r in rows {
            let cells: Vec<String> = row_cells(r)
                .iter()
                .zip(shown)
                .filter(|(_, on)| *on)
                .flat_map(|(c, _)| c.clone())
                .collect();
            s.push_str(&cells.join(","));
            s.push('\n');
        }
        s
    }

    /// Writes [`Telemetry::to_csv`] to `path`, atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        crate::fsio::write_csv(path, &self.to_csv())
    }

    /// The time of the last row (s), `None` when there are no rows.
    pub fn end_s(&self) -> Option<f64> {
        self.rows.last().map(|r| r.t_s)
    }
}

/// The six column groups of [`COLUMNS`]: t_s, agl_m, alt_m, the Euler angles, the
/// quaternion, the truth.
fn groups() -> [&'static [&'static str]; 6] {
    [
        &COLUMNS[0..1],
        &COLUMNS[1..2],
        &COLUMNS[2..3],
        &COLUMNS[EULER.0..EULER.0 + EULER.1],
        &COLUMNS[QUATERNION.0..QUATERNION.0 + QUATERNION.1],
        &COLUMNS[TRUTH.0..TRUTH.0 + TRUTH.1],
    ]
}

/// A row's cells per group of [`groups`] (empty strings where it has no reading).
fn row_cells(r: &TelemetryRow) -> [Vec<String>; 6] {
    let num = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
    let many = |v: Option<Vec<f64>>, n: usize| match v {
        Some(v) => v.iter().map(|x| x.to_string()).collect(),
        None => vec![String::new(); n],
    };
    let (euler, quat) = match r.attitude {
        Some(AirframeAttitude::Euler {
            roll_rad,
            pitch_rad,
            yaw_rad,
        }) => (
            Some(vec![
                roll_rad.to_degrees(),
                pitch_rad.to_degrees(),
                yaw_rad.to_degrees(),
            ]),
            None,
        ),
        Some(AirframeAttitude::Quaternion(q)) => (None, Some(vec![q.w, q.i, q.j, q.k])),
        None => (None, None),
    };
    [
        vec![r.t_s.to_string()],
        vec![num(r.agl_m)],
        vec![num(r.alt_m)],
        many(euler, EULER.1),
        many(quat, QUATERNION.1),
        many(r.truth.map(|t| t.to_vec()), TRUTH.1),
    ]
}

/// Where the columns of a TELEMETRY.csv are (indices into its records).
struct Columns {
    t_s: usize,
    agl_m: Option<usize>,
    alt_m: Option<usize>,
    euler: Option<Vec<usize>>,
    quaternion: Option<Vec<usize>>,
    truth: Option<Vec<usize>>,
}

impl Columns {
    /// Finds the columns of a header (line 1 of `path`): `t_s` required, no unknown or
    /// repeated column, each group whole or absent.
    fn from_header(headers: &StringRecord, path: &Path) -> Result<Columns> {
        let at = csv_input::columns(headers, COLUMNS, path)?;
        let t_s = at[0].ok_or_else(|| {
            Error::format(
                path,
                Location::Line(1),
                FormatKind::Missing,
                format!(
                    "no `t_s` column in the header (the columns are {})",
                    COLUMNS.join(", ")
                ),
            )
        })?;
        let group = |(first, n): (usize, usize)| -> Result<Option<Vec<usize>>> {
            let found: Vec<Option<usize>> = at[first..first + n].to_vec();
            if found.iter().all(Option::is_some) {
                return Ok(Some(found.into_iter().flatten().collect()));
            }
            match found.iter().position(Option::is_some) {
                None => Ok(None),
                Some(_) => Err(Error::format(
                    path,
                    Location::Line(1),
                    FormatKind::Missing,
                    format!(
                        "the columns {} go together: all of them or none (the header has {})",
                        COLUMNS[first..first + n].join(", "),
                        present(&COLUMNS[first..first + n], &found)
                    ),
                )),
            }
        };
        Ok(Columns {
            t_s,
            agl_m: at[1],
            alt_m: at[2],
            euler: group(EULER)?,
            quaternion: group(QUATERNION)?,
            truth: group(TRUTH)?,
        })
    }
}

/// The names of `names` whose column was `found`, comma-separated.
fn present(names: &[&str], found: &[Option<usize>]) -> String {
    let have: Vec<&str> = names
        .iter()
        .zip(found)
        .filter(|(_, f)| f.is_some())
        .map(|(n, _)| *n)
        .collect();
    have.join(", ")
}

/// One data record with what its errors name: the file and the line.
struct Cells<'a> {
    rec: &'a StringRecord,
    line: usize,
    path: &'a Path,
}

impl Cells<'_> {
    /// The record as a row (each value checked; see the module docs).
    fn row(&self, c: &Columns) -> Result<TelemetryRow> {
        let t_s = self.value(c.t_s, "t_s")?.ok_or_else(|| {
            Error::format(
                self.path,
                self.at("t_s"),
                FormatKind::Missing,
                "empty: every row needs its time",
            )
        })?;
        let euler = self.group(c.euler.as_deref(), EULER)?;
        let quaternion = self.group(c.quaternion.as_deref(), QUATERNION)?;
        let attitude = match (euler, quaternion) {
            (Some(_), Some(_)) => {
                return Err(Error::format(
                    self.path,
                    self.at("qw"),
                    FormatKind::BadValue,
                    "the row gives the attitude twice (roll_deg, pitch_deg, yaw_deg and qw, qx, qy, qz): give one",
                ))
            }
            (Some(e), None) => Some(AirframeAttitude::Euler {
                roll_rad: e[0].to_radians(),
                pitch_rad: e[1].to_radians(),
                yaw_rad: e[2].to_radians(),
            }),
            (None, Some(q)) => Some(self.quaternion(&q)?),
            (None, None) => None,
        };
        let opt = |k: Option<usize>, name: &str| k.map_or(Ok(None), |k| self.value(k, name));
        Ok(TelemetryRow {
            line: self.line,
            t_s,
            agl_m: opt(c.agl_m, "agl_m")?,
            alt_m: opt(c.alt_m, "alt_m")?,
            attitude,
            truth: self.group(c.truth.as_deref(), TRUTH)?.map(|t| [t[0], t[1]]),
        })
    }

    /// The place of column `name` on this line.
    fn at(&self, name: &str) -> Location {
        Location::LineColumn(self.line, name.into())
    }

    /// Cell `k` (column `name`): `None` when empty, else a finite number in the
    /// column's range.
    fn value(&self, k: usize, name: &str) -> Result<Option<f64>> {
        let v = csv_input::number(self.rec, k, name, self.line, self.path)?;
        if let (Some(v), Some(range)) = (v, range_of(name)) {
            range.check_at(self.path, self.at(name), v)?;
        }
        Ok(v)
    }

    /// The values of a column group (`cols`: its indices, absent when the header has
    /// none; `(first, n)`: its names in [`COLUMNS`]): all given, or all empty (`None`).
    fn group(
        &self,
        cols: Option<&[usize]>,
        (first, n): (usize, usize),
    ) -> Result<Option<Vec<f64>>> {
        let Some(cols) = cols else {
            return Ok(None);
        };
        let names = &COLUMNS[first..first + n];
        let mut vals = Vec::with_capacity(n);
        for (&k, name) in cols.iter().zip(names) {
            vals.push(self.value(k, name)?);
        }
        if vals.iter().all(Option::is_none) {
            return Ok(None);
        }
        if let Some(empty) = vals.iter().position(Option::is_none) {
            return Err(Error::format(
                self.path,
                self.at(names[empty]),
                FormatKind::Missing,
                format!(
                    "empty, but the row gives others of {} (all of them or none)",
                    names.join(", ")
                ),
            ));
        }
        Ok(Some(vals.into_iter().flatten().collect()))
    }

    /// The normalised quaternion of `(w, x, y, z)`; a norm further than
    /// [`QUATERNION_NORM_TOLERANCE`] from 1 is an error.
    fn quaternion(&self, q: &[f64]) -> Result<AirframeAttitude> {
        let q = Quaternion::new(q[0], q[1], q[2], q[3]);
        let norm = q.norm();
        if !((norm - 1.0).abs() <= QUATERNION_NORM_TOLERANCE) {
            return Err(Error::format(
                self.path,
                self.at("qw"),
                FormatKind::BadValue,
                format!(
                    "|q| = {norm}: a unit quaternion's norm must be within {QUATERNION_NORM_TOLERANCE} of 1"
                ),
            ));
        }
        Ok(AirframeAttitude::Quaternion(
            UnitQuaternion::from_quaternion(q),
        ))
    }
}
