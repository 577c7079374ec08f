//! The frames of a flight and their times: a directory of images, timed by a
//! `frames.csv` or by a frame rate.
//!
//! `frames.csv` has the header `frame,t_s` and one row per frame: `frame` the file name
//! of an image (PNG, JPEG or TIFF, [`crate::fsio::IMAGE_EXTENSIONS`]) in the frames
//! directory, `t_s` its time in seconds (in [`TIME_RANGE`]: the telemetry's clock).
//! Every listed file must exist, the names must be unique, the times increase strictly,
//! and every image in the directory must be listed (an image left out is more likely a
//! mistake than a frame to skip). Without a `frames.csv` the frames are the directory's
//! images in file-name order at `t_k = k / rate`.
//!
//! `vtrn simulate --frames DIR` writes `DIR/frames.csv` ([`FRAMES_CSV`]).

use super::telemetry::TIME_RANGE;
use crate::csv_input;
use crate::error::{Error, FormatKind, Location, Result};
use crate::fsio;
use crate::toml_input::Range;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The file name of the frames' times in a frames directory.
pub const FRAMES_CSV: &str = "frames.csv";
/// Range of a frame rate (Hz).
pub const FRAME_RATE_RANGE: Range = Range::above(0.0, 1e4, "Hz");

/// `DIR/frames.csv` when it is a file: the `frames_csv` a caller gives
/// [`frame_times`] by default.
pub fn default_frames_csv(dir: &Path) -> Option<PathBuf> {
    Some(dir.join(FRAMES_CSV)).filter(|p| p.is_file())
}

/// The frames of `dir` with their times (s), in time order: from `frames_csv` (format in
/// the module docs; an error names the csv, the line and the file), or without one the
/// directory's images in name order at `t = k / frame_rate_hz`. Giving both, or
/// neither, is an error (it says to give --frame-rate or a frames.csv).
pub fn frame_times(
    dir: &Path,
    frames_csv: Option<&Path>,
    frame_rate_hz: Option<f64>,
) -> Result<Vec<(PathBuf, f64)>> {
    let frames = match (frames_csv, frame_rate_hz) {
        (Some(csv), None) => read_frames_csv(csv, dir)?,
        (None, Some(rate)) => {
            if !FRAME_RATE_RANGE.contains(rate) {
                return Err(Error::invalid(
                    "frame rate",
                    format!("{rate} Hz: must lie in (0, 1e4] Hz"),
                ));
            }
            let images = fsio::image_files(dir)?;
            (0..images.len())
                .map(|k| k as f64 / rate)
                .zip(images)
                .map(|(t, p)| (p, t))
                .collect()
        }
        (Some(csv), Some(_)) => {
            return Err(Error::invalid(
                "frame times",
                format!(
                    "both a frame rate and {} time the frames of {}: give --frame-rate or a frames.csv, not both",
                    csv.display(),
                    dir.display()
                ),
            ))
        }
        (None, None) => {
            return Err(Error::invalid(
                "frame times",
                format!(
                    "{} has no {FRAMES_CSV}: give --frame-rate or a frames.csv",
                    dir.display()
                ),
            ))
        }
    };
    if frames.is_empty() {
        return Err(Error::invalid(
            "frames",
            format!("no frames (PNG, JPEG or TIFF) in {}", dir.display()),
        ));
    }
    Ok(frames)
}

/// Reads `csv` (a frames.csv for the images of `dir`) and checks it against the
/// directory (see the module docs).
fn read_frames_csv(csv: &Path, dir: &Path) -> Result<Vec<(PathBuf, f64)>> {
    let bytes = fsio::read_bytes(csv)?;
    let mut rdr = csv_input::reader(&bytes, false);
    let headers = rdr.headers().map_err(|e| csv_input::error(csv, e))?.clone();
    let [frame_col, t_col] = csv_input::columns(&headers, ["frame", "t_s"], csv)?;
    let (Some(frame_col), Some(t_col)) = (frame_col, t_col) else {
        return Err(Error::format(
            csv,
            Location::Line(1),
            FormatKind::Missing,
            "the header must be `frame,t_s`",
        ));
    };
    let mut lines: HashMap<String, usize> = HashMap::new();
    let mut out: Vec<(PathBuf, f64)> = Vec::new();
    let mut prev: Option<(usize, f64)> = None;
    for rec in rdr.records() {
        let rec = rec.map_err(|e| csv_input::error(csv, e))?;
        let line = csv_input::line_of(&rec);
        let name = frame_name(rec.get(frame_col).unwrap_or(""), csv, line, dir)?;
        if let Some(first) = lines.insert(name.clone(), line) {
            return Err(Error::format(
                csv,
                Location::LineColumn(line, "frame".into()),
                FormatKind::BadValue,
                format!("`{name}` is listed twice (first on line {first})"),
            ));
        }
        let t = csv_input::number(&rec, t_col, "t_s", line, csv)?.ok_or_else(|| {
            Error::format(
                csv,
                Location::LineColumn(line, "t_s".into()),
                FormatKind::Missing,
                "empty: every frame needs its time",
            )
        })?;
        TIME_RANGE.check_at(csv, Location::LineColumn(line, "t_s".into()), t)?;
        csv_input::check_increasing(csv, "t_s", line, t, prev)?;
        prev = Some((line, t));
        out.push((dir.join(&name), t));
    }
    if out.is_empty() {
        return Err(csv_input::header_only(csv, "the frames.csv"));
    }
    for image in fsio::image_files(dir)? {
        let name = image.file_name().map(|n| n.to_string_lossy().into_owned());
        if !name.as_ref().is_some_and(|n| lines.contains_key(n)) {
            return Err(Error::format(
                csv,
                Location::Whole,
                FormatKind::Missing,
                format!(
                    "the image {} has no row: list every image of the directory",
                    image.display()
                ),
            ));
        }
    }
    Ok(out)
}

/// The `frame` cell on `line` of `csv`, checked: a plain file name with an image
/// extension, of a file in `dir`.
fn frame_name(cell: &str, csv: &Path, line: usize, dir: &Path) -> Result<String> {
    let err = |kind, why: String| {
        Error::format(csv, Location::LineColumn(line, "frame".into()), kind, why)
    };
    let shown = csv_input::shown(cell);
    if cell.is_empty() {
        return Err(err(
            FormatKind::Missing,
            "empty: expected a file name".into(),
        ));
    }
    if Path::new(cell).file_name().and_then(|n| n.to_str()) != Some(cell) {
        return Err(err(
            FormatKind::BadValue,
            format!("`{shown}` is not a file name (a frame is a file in the frames directory)"),
        ));
    }
    if !fsio::IMAGE_EXTENSIONS.contains(&fsio::lowercase_extension(Path::new(cell)).as_str()) {
        return Err(err(
            FormatKind::BadValue,
            format!("`{shown}` is not an image file (PNG, JPEG or TIFF)"),
        ));
    }
    let path = dir.join(cell);
    if !path.is_file() {
        return Err(err(
            FormatKind::Missing,
            format!("the frame {} does not exist", path.display()),
        ));
    }
    Ok(cell.to_string())
}

/// Writes a frames.csv (`frame,t_s`, one row per `(file name, time in s)`), atomically.
pub fn write_frames_csv(path: &Path, frames: &[(String, f64)]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let io = |e: csv::Error| Error::invalid("frames.csv", e.to_string());
    w.write_record(["frame", "t_s"]).map_err(io)?;
    for (name, t) in frames {
        w.write_record([name.as_str(), t.to_string().as_str()])
            .map_err(io)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| Error::invalid("frames.csv", e.to_string()))?;
    fsio::write_atomic(path, &bytes)
}
