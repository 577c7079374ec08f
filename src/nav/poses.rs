//! POSES.csv, the per-frame poses of `vtrn vo`: its parser (per frame name the time,
//! height above ground, optional camera attitude and optional altitude, every value
//! checked, an error naming the line and column), the checks a run makes of it
//! against the frames, and its writer (what `vtrn simulate --frames` writes).

// `!(a > b)` is deliberate: it is also true when a value is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::error::{Error, FormatKind, Location, Result};
use crate::fsio;
use crate::vision::pair::CameraAttitude;
use csv::StringRecord;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// One POSES.csv row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub t_s: f64,
    pub agl_m: f64,
    pub attitude: Option<CameraAttitude>,
    pub alt_m: Option<f64>,
}

/// Reads POSES.csv: the pose of each frame, by file name. A frame named twice, a
/// missing column, a value that is not a finite number or is outside its physical
/// range (TELEMETRY.csv's: `agl_m` (0, 1e5] m, `alt_m` (−1e3, 1e5] m, `t_s` [0, 1e10] s,
/// angles [−360, 360]°) is an error.
pub fn parse_poses(path: &Path) -> Result<HashMap<String, Pose>> {
    let bytes = fsio::read_bytes(path)?;
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_reader(bytes.as_slice());
    let headers = rdr.headers().map_err(|e| csv_error(path, e))?.clone();
    let columns = Columns::find(&headers, path)?;
    let mut out = HashMap::new();
    for (k, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| csv_error(path, e))?;
        let line = rec.position().map(|p| p.line() as usize).unwrap_or(k + 2);
        let frame = rec.get(columns.frame).unwrap_or("").to_string();
        let row = Record {
            path,
            headers: &headers,
            rec: &rec,
            line,
        };
        let pose = row.pose(&columns)?;
        if out.insert(frame.clone(), pose).is_some() {
            return Err(Error::format(
                path,
                Location::LineColumn(line, "frame".into()),
                FormatKind::BadValue,
                format!("frame `{frame}` appears twice"),
            ));
        }
    }
    Ok(out)
}

/// A CSV reader's error as a format error at its line (the whole file when it has
/// none).
fn csv_error(path: &Path, e: csv::Error) -> Error {
    let line = e.position().map(|p| p.line() as usize).unwrap_or(0);
    Error::format(
        path,
        if line > 0 {
            Location::Line(line)
        } else {
            Location::Whole
        },
        FormatKind::BadValue,
        e.to_string(),
    )
}

/// Where each field of POSES.csv is (column indices).
struct Columns {
    frame: usize,
    t_s: usize,
    agl_m: usize,
    /// roll_deg, pitch_deg, yaw_deg: all three or none.
    attitude: Option<[usize; 3]>,
    alt_m: Option<usize>,
}

impl Columns {
    /// Finds the columns in the header; a required one missing, or only some of the
    /// attitude angles, is an error on line 1.
    fn find(headers: &StringRecord, path: &Path) -> Result<Columns> {
        let col = |name: &str| headers.iter().position(|h| h == name);
        let missing = |name: &str| {
            Error::format(
                path,
                Location::Line(1),
                FormatKind::Missing,
                format!("no `{name}` column (need frame, t_s, agl_m; optional roll_deg, pitch_deg, yaw_deg, alt_m)"),
            )
        };
        let frame = col("frame").ok_or_else(|| missing("frame"))?;
        let t_s = col("t_s").ok_or_else(|| missing("t_s"))?;
        let agl_m = col("agl_m").ok_or_else(|| missing("agl_m"))?;
        let attitude = match (col("roll_deg"), col("pitch_deg"), col("yaw_deg")) {
            (Some(r), Some(p), Some(y)) => Some([r, p, y]),
            (None, None, None) => None,
            _ => {
                return Err(Error::format(
                    path,
                    Location::Line(1),
                    FormatKind::Missing,
                    "roll_deg, pitch_deg and yaw_deg must all be present or all absent",
                ))
            }
        };
        Ok(Columns {
            frame,
            t_s,
            agl_m,
            attitude,
            alt_m: col("alt_m"),
        })
    }
}

/// One data record of POSES.csv with what its errors name: the file, the header and
/// the line.
struct Record<'a> {
    path: &'a Path,
    headers: &'a StringRecord,
    rec: &'a StringRecord,
    line: usize,
}

impl Record<'_> {
    /// The record's pose; the values are read (and checked) in the order agl_m, the
    /// attitude angles, t_s, alt_m, so the first bad one in that order is reported.
    fn pose(&self, c: &Columns) -> Result<Pose> {
        use crate::nav::telemetry::{AGL_RANGE, ALT_RANGE, ROLL_YAW_RANGE, TIME_RANGE};
        let agl_m = self.ranged(c.agl_m, AGL_RANGE)?;
        let attitude = match c.attitude {
            Some([r, p, y]) => Some(CameraAttitude {
                roll_deg: self.ranged(r, ROLL_YAW_RANGE)?,
                pitch_deg: self.ranged(p, ROLL_YAW_RANGE)?,
                yaw_deg: self.ranged(y, ROLL_YAW_RANGE)?,
            }),
            None => None,
        };
        Ok(Pose {
            t_s: self.ranged(c.t_s, TIME_RANGE)?,
            agl_m,
            attitude,
            alt_m: c.alt_m.map(|k| self.ranged(k, ALT_RANGE)).transpose()?,
        })
    }

    /// The number in column `c`, checked against its physical range (TELEMETRY.csv's:
    /// [`crate::nav::telemetry`]).
    fn ranged(&self, c: usize, range: crate::toml_input::Range) -> Result<f64> {
        let v = self.number(c)?;
        let name = self.headers.get(c).unwrap_or("?").to_string();
        range.check_at(self.path, Location::LineColumn(self.line, name), v)?;
        Ok(v)
    }

    /// The finite number in column `c`.
    fn number(&self, c: usize) -> Result<f64> {
        let name = self.headers.get(c).unwrap_or("?").to_string();
        let s = self.rec.get(c).unwrap_or("");
        let v: f64 = s.parse().map_err(|_| {
            Error::format(
                self.path,
                Location::LineColumn(self.line, name.clone()),
                FormatKind::NotNumeric,
                format!("expected a number, found `{s}`"),
            )
        })?;
        if !v.is_finite() {
            return Err(Error::format(
                self.path,
                Location::LineColumn(self.line, name),
                FormatKind::BadValue,
                format!("{v} is not finite"),
            ));
        }
        Ok(v)
    }
}

/// The pose of each of `frames` from POSES.csv at `path`, in frame order; a frame
/// without a row is an error naming it.
pub fn frame_poses(path: &Path, frames: &[PathBuf]) -> Result<Vec<Pose>> {
    let map = parse_poses(path)?;
    frames
        .iter()
        .map(|f| {
            let name = file_name(f);
            map.get(&name).copied().ok_or_else(|| {
                Error::format(
                    path,
                    Location::Whole,
                    FormatKind::Missing,
                    format!("no row for frame `{name}` ({})", f.display()),
                )
            })
        })
        .collect()
}

/// What a sensor log (`log`, asked for by the option `what`) needs of the poses of
/// `frames` read from `path`: poses with an attitude and an altitude for every frame,
/// and times that increase from frame to frame.
pub fn check_log_poses(
    what: &str,
    log: &Path,
    path: &Path,
    poses: Option<&[Pose]>,
    frames: &[PathBuf],
) -> Result<()> {
    let complete = |p: &[Pose]| p.iter().all(|q| q.attitude.is_some() && q.alt_m.is_some());
    let Some(poses) = poses.filter(|p| complete(p)) else {
        return Err(Error::invalid(
            what,
            format!(
                "{}: needs --poses with roll_deg, pitch_deg, yaw_deg and alt_m (east/north need the attitude, the sensor log needs the altitude)",
                log.display()
            ),
        ));
    };
    for (w, f) in poses.windows(2).zip(&frames[1..]) {
        if !(w[1].t_s > w[0].t_s) {
            return Err(Error::format(
                path,
                Location::Whole,
                FormatKind::BadValue,
                format!(
                    "t_s of frame `{}` is not after the previous frame's (the sensor log needs increasing times)",
                    file_name(f)
                ),
            ));
        }
    }
    Ok(())
}

/// POSES.csv text of `rows` (frame name, pose; an attitude and an altitude in every
/// row), through the `csv` writer (a name with a comma, a quote or a line break is
/// quoted); numbers in Rust's shortest round-trip form.
pub fn poses_csv(rows: &[(String, Pose)]) -> Result<String> {
    let mut w = csv::WriterBuilder::new().from_writer(Vec::new());
    let bad = |e: csv::Error| Error::invalid("POSES.csv", e.to_string());
    w.write_record([
        "frame",
        "t_s",
        "agl_m",
        "roll_deg",
        "pitch_deg",
        "yaw_deg",
        "alt_m",
    ])
    .map_err(bad)?;
    for (name, p) in rows {
        let a = p.attitude.unwrap_or(CameraAttitude {
            roll_deg: f64::NAN,
            pitch_deg: f64::NAN,
            yaw_deg: f64::NAN,
        });
        let alt = p.alt_m.unwrap_or(f64::NAN);
        let nums = [p.t_s, p.agl_m, a.roll_deg, a.pitch_deg, a.yaw_deg, alt];
        let mut rec = vec![name.clone()];
        rec.extend(nums.iter().map(|v| v.to_string()));
        w.write_record(&rec).map_err(bad)?;
    }
    let bytes = w.into_inner().map_err(|e| bad(e.into_error().into()))?;
    String::from_utf8(bytes).map_err(|e| Error::invalid("POSES.csv", e.to_string()))
}

/// The file name of `p` (lossy UTF-8), empty when it has none: a frame's name in
/// POSES.csv, VO.csv and EST.csv.
pub fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}
