//! The estimate log: one row per frame met (navigated or discarded), written and
//! flushed as it is made, as CSV or NDJSON, to a file or stdout.
//!
//! Fields (CSV columns in this order; NDJSON keys, absent where the CSV cell is empty):
//! `frame` (file name), `t_s` (frames' clock), `status` (the navigator's: `ok`,
//! `vo_failed:<why>`, `no_attitude`, `no_altimeter`, `no_altitude`; or why the frame was
//! not navigated: `dropped`, `incomplete`, `out_of_order`, `unreadable`, `no_time`,
//! `error`), `integrity` (`converging`, `converged`, `lost`, `reacquiring`), `stale`
//! (`true` when the telemetry was stale: no fix was handed to the autopilot), `x_m`,
//! `y_m`, `var_x_m2`, `cov_xy_m2`, `var_y_m2` (map frame), `lat_deg`, `lon_deg`
//! (geographic DEMs), `vo_method`, `latency_ms` (frame arrival → this row written),
//! `detail` (the error or the decoder's message). Numbers are written in the shortest
//! form that reads back as the same `f64`.

use crate::error::{Error, Result};
use serde::Serialize;
use std::io::Write;
use std::path::Path;

/// One row of the estimate log (module docs).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Row {
    pub frame: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t_s: Option<f64>,
    pub status: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub integrity: Option<&'static str>,
    pub stale: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub y_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub var_x_m2: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cov_xy_m2: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub var_y_m2: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lat_deg: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lon_deg: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vo_method: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_ms: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
}

/// The CSV header (module docs).
pub const CSV_HEADER: &str = "frame,t_s,status,integrity,stale,x_m,y_m,var_x_m2,cov_xy_m2,var_y_m2,lat_deg,lon_deg,vo_method,latency_ms,detail";

impl Row {
    /// The row as a CSV line (with its `\n`).
    pub fn csv_line(&self) -> String {
        let n = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
        let cells = [
            quote(&self.frame),
            n(self.t_s),
            quote(&self.status),
            self.integrity.unwrap_or("").to_string(),
            self.stale.to_string(),
            n(self.x_m),
            n(self.y_m),
            n(self.var_x_m2),
            n(self.cov_xy_m2),
            n(self.var_y_m2),
            n(self.lat_deg),
            n(self.lon_deg),
            self.vo_method.unwrap_or("").to_string(),
            n(self.latency_ms),
            quote(self.detail.as_deref().unwrap_or("")),
        ];
        let mut s = cells.join(",");
        s.push('\n');
        s
    }
}

/// A CSV cell, quoted when it holds a comma, a quote or a line break.
fn quote(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The log's format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFormat {
    Csv,
    Ndjson,
}

impl LogFormat {
    /// NDJSON for a `.ndjson` / `.jsonl` / `.json` name, else CSV.
    pub fn of(path: &Path) -> LogFormat {
        match crate::fsio::lowercase_extension(path).as_str() {
            "ndjson" | "jsonl" | "json" => LogFormat::Ndjson,
            _ => LogFormat::Csv,
        }
    }
}

/// The estimate log (module docs).
pub struct EstimateLog {
    out: Box<dyn Write + Send>,
    format: LogFormat,
    /// The destination, for errors (`-` for stdout).
    name: String,
}

impl EstimateLog {
    /// A log to `path` (`-`: stdout), created now (the CSV header written at once).
    pub fn create(path: &Path, format: LogFormat) -> Result<EstimateLog> {
        let out: Box<dyn Write + Send> = if path == Path::new("-") {
            Box::new(std::io::stdout())
        } else {
            crate::fsio::create_parent_dir(path)?;
            Box::new(std::fs::File::create(path).map_err(|e| Error::io(path, e))?)
        };
        Self::to_writer(out, format, &path.display().to_string())
    }

    /// A log to any writer (`name` for errors).
    pub fn to_writer(out: Box<dyn Write + Send>, format: LogFormat, name: &str) -> Result<Self> {
        let mut log = EstimateLog {
            out,
            format,
            name: name.to_string(),
        };
        if format == LogFormat::Csv {
            log.put(&format!("{CSV_HEADER}\n"))?;
        }
        Ok(log)
    }

    /// Writes and flushes one row.
    pub fn write(&mut self, row: &Row) -> Result<()> {
        let line = match self.format {
            LogFormat::Csv => row.csv_line(),
            LogFormat::Ndjson => {
                let mut s = serde_json::to_string(row)
                    .map_err(|e| Error::invalid("estimate log row", e.to_string()))?;
                s.push('\n');
                s
            }
        };
        self.put(&line)
    }

    fn put(&mut self, s: &str) -> Result<()> {
        self.out
            .write_all(s.as_bytes())
            .and_then(|_| self.out.flush())
            .map_err(|e| Error::io(&self.name, e))
    }
}
