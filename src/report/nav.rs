//! The estimate CSV of `vtrn nav`: one row per frame, the filter's estimate (the
//! columns of [`super::estimates`]) beside the frame, its status and the VO step used.

use super::estimates::EstimateColumns;
use crate::nav::navigator::{NavStatus, NavStep};
use crate::terrain::Dem;

/// The columns after the estimate's.
const NAV_COLUMNS: &str =
    "status,vo_method,vo_frontend,vo_inliers,vo_dx,vo_dy,vo_var_x,vo_cov_xy,vo_var_y";

/// The CSV: `frame`, the estimate columns of [`EstimateColumns`] (with `err_m` when
/// `truth` is given, one position per step), then `status`, and the VO step
/// (`vo_method`, `vo_frontend`, `vo_inliers`, `vo_dx`, `vo_dy` in m, `vo_var_x`,
/// `vo_cov_xy`, `vo_var_y` in m²; empty on the first frame). Frame names are quoted
/// as CSV requires.
pub fn nav_csv(
    steps: &[NavStep],
    frames: &[String],
    truth: Option<&[[f64; 2]]>,
    dem: &Dem,
) -> String {
    let columns = EstimateColumns::new(dem, truth.is_some());
    let mut s = format!("frame,{},{NAV_COLUMNS}\n", columns.header());
    for (k, (step, frame)) in steps.iter().zip(frames).enumerate() {
        s.push_str(&quote(frame));
        s.push(',');
        s.push_str(&columns.fields(&step.estimate, truth.map(|t| t[k])));
        s.push(',');
        s.push_str(&status_field(&step.status));
        match &step.vo {
            Some(v) => s.push_str(&format!(
                ",{},{},{},{:.4},{:.4},{:.6},{:.6},{:.6}",
                v.method.name(),
                v.frontend,
                v.inliers,
                v.delta_map[0],
                v.delta_map[1],
                v.cov_map[0][0],
                v.cov_map[0][1],
                v.cov_map[1][1]
            )),
            None => s.push_str(",,,,,,,,"),
        }
        s.push('\n');
    }
    s
}

/// A CSV field, quoted (with doubled quotes) when it holds a comma, a quote or a line
/// break.
fn quote(field: &str) -> String {
    if field.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", field.replace('"', "\"\""))
    } else {
        field.to_string()
    }
}

/// The `status` field: the status's name, and for a failed VO step why, as
/// `vo_failed:<pair status>`.
fn status_field(status: &NavStatus) -> String {
    match status {
        NavStatus::VoFailed(why) => format!("{}:{why}", status.name()),
        other => other.name().to_string(),
    }
}
