//! The estimate CSV of a replay, and its error statistics against the log's truth.

use crate::pmf::filter::Estimate;
use crate::sensor_log::LogRow;
use crate::terrain::Dem;

/// The estimate CSV: `t,x,y,var_x,cov_xy,var_y,map_x,map_y,log_evidence,cells,flags`,
/// then `border_mass`, then `lat,lon` for geographic DEMs, then `err_m` when the log
/// has truth, then `offset_m,offset_sigma_m` when the filter estimates the altitude −
/// DEM-datum offset (`[altimeter] offset_sigma > 0`). An empty `log_evidence` means no
/// update was applied.
pub fn estimates_csv(est: &[Estimate], rows: &[LogRow], dem: &Dem) -> String {
    let columns = EstimateColumns::new(dem, rows.iter().all(|r| r.truth.is_some()))
        .with_offset(est.iter().any(|e| e.offset.is_some()));
    let mut s = columns.header();
    s.push('\n');
    for (e, r) in est.iter().zip(rows) {
        s.push_str(&columns.fields(e, r.truth));
        s.push('\n');
    }
    s
}

/// The columns of an estimate row ([`estimates_csv`]), shared by every writer of
/// filter estimates: which optional columns a file has is fixed by its header.
#[derive(Debug, Clone, Copy)]
pub struct EstimateColumns {
    /// The DEM's local frame, for `lat,lon` (geographic DEMs only).
    geo: Option<crate::geo::LocalFrame>,
    /// Whether rows carry the truth (`err_m`).
    truth: bool,
    /// Whether rows carry the offset estimate (`offset_m,offset_sigma_m`).
    offset: bool,
}

impl EstimateColumns {
    /// The columns for estimates over `dem`, with `err_m` when `truth`.
    pub fn new(dem: &Dem, truth: bool) -> EstimateColumns {
        EstimateColumns {
            geo: dem.frame().copied(),
            truth,
            offset: false,
        }
    }

    /// The same columns, with `offset_m,offset_sigma_m` last when `offset` (an estimate
    /// without one then leaves them empty).
    pub fn with_offset(self, offset: bool) -> EstimateColumns {
        EstimateColumns { offset, ..self }
    }

    /// The header line (no newline).
    pub fn header(&self) -> String {
        let mut s = String::from(
            "t,x,y,var_x,cov_xy,var_y,map_x,map_y,log_evidence,cells,flags,border_mass",
        );
        if self.geo.is_some() {
            s.push_str(",lat,lon");
        }
        if self.truth {
            s.push_str(",err_m");
        }
        if self.offset {
            s.push_str(",offset_m,offset_sigma_m");
        }
        s
    }

    /// One estimate's fields (no newline); `truth` is used only when the columns have
    /// `err_m` (and must then be given).
    pub fn fields(&self, e: &Estimate, truth: Option<[f64; 2]>) -> String {
        let m = &e.moments;
        let mut s = format!(
            "{},{:.4},{:.4},{:.6},{:.6},{:.6},{:.4},{:.4},{},{},{},{:.3e}",
            e.t,
            m.mean[0],
            m.mean[1],
            m.cov[0][0],
            m.cov[0][1],
            m.cov[1][1],
            m.mode[0],
            m.mode[1],
            e.log_evidence
                .map(|v| format!("{v:.6}"))
                .unwrap_or_default(),
            e.cells,
            e.flags,
            m.border_mass
        );
        if let Some(f) = self.geo {
            let (lat, lon) = f.to_geographic(m.mean[0], m.mean[1]);
            s.push_str(&format!(",{lat:.8},{lon:.8}"));
        }
        if self.truth {
            let t = truth.expect("a truth for every row when the columns have err_m");
            s.push_str(&format!(
                ",{:.4}",
                (m.mean[0] - t[0]).hypot(m.mean[1] - t[1])
            ));
        }
        if self.offset {
            match e.offset {
                Some(o) => s.push_str(&format!(",{:.4},{:.4}", o.mean_m, o.sigma_m)),
                None => s.push_str(",,"),
            }
        }
        s
    }
}

/// Error statistics of a replay against the log's truth.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ErrorSummary {
    /// Radial error at the last row (m).
    pub final_m: f64,
    /// Radial RMS over all rows (m).
    pub rms_m: f64,
    /// Largest radial error (m).
    pub max_m: f64,
}

/// Radial errors against truth, `None` when the log has none.
pub fn error_summary(est: &[Estimate], rows: &[LogRow]) -> Option<ErrorSummary> {
    let truth: Vec<[f64; 2]> = rows.iter().map(|r| r.truth).collect::<Option<_>>()?;
    error_summary_of(est, &truth)
}

/// Radial errors of `est` against `truth` (one position per estimate, map frame, m),
/// `None` when there is none.
pub fn error_summary_of(est: &[Estimate], truth: &[[f64; 2]]) -> Option<ErrorSummary> {
    let errs: Vec<f64> = est
        .iter()
        .zip(truth)
        .map(|(e, t)| (e.moments.mean[0] - t[0]).hypot(e.moments.mean[1] - t[1]))
        .collect();
    let n = errs.len() as f64;
    Some(ErrorSummary {
        final_m: *errs.last()?,
        rms_m: (errs.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
        max_m: errs.iter().copied().fold(0.0, f64::max),
    })
}
