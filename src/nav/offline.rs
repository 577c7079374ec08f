//! A recorded flight through a [`Navigator`]: telemetry rows and frames, each at its
//! own times, handed over in time order (what `vtrn nav` does with files, and what a
//! test does with frames held in memory).
//!
//! Before frame k at `t_k` the navigator is given every telemetry row with
//! `t_s ≤ t_k + window` (so that the attitude at `t_k` can be interpolated between the
//! samples around it and the altimeter reading nearest `t_k` within the window is
//! there); the row's airframe attitude enters through the camera's mount
//! ([`CameraMount::camera_to_map`]).

use super::navigator::{NavStep, Navigator};
use super::samples::Series;
use super::telemetry::{Telemetry, TelemetryRow};
use crate::error::Result;
use crate::pmf::Backend;
use crate::vision::image::Gray;
use crate::vision::mount::CameraMount;

/// Runs `nav` over `frames` (time, and a closure that gives the image: read from a
/// file, or taken from memory), feeding the telemetry rows due before each frame;
/// `each(k)` is called after frame k (progress). An error (a frame that does not
/// decode, a sample out of order, a filter failure) stops the run.
pub fn navigate<B: Backend, F: FnOnce() -> Result<Gray>>(
    nav: &mut Navigator<B>,
    telemetry: &Telemetry,
    mount: &CameraMount,
    window_s: f64,
    frames: impl IntoIterator<Item = (f64, F)>,
    mut each: impl FnMut(usize),
) -> Result<Vec<NavStep>> {
    let mut feed = TelemetryFeed {
        rows: &telemetry.rows,
        mount,
        next: 0,
    };
    let mut steps = Vec::new();
    for (k, (t, image)) in frames.into_iter().enumerate() {
        feed.push_until(nav, t + window_s)?;
        steps.push(nav.push_frame(t, image()?)?);
        each(k);
    }
    Ok(steps)
}

/// The telemetry's truth at each time of `times`: the row with a truth nearest in time
/// within `window_s` ([`Series::nearest`]); `None` when some time has none. An error
/// when the rows' times are not increasing (a [`Telemetry`] read from a file always is).
pub fn truth_at(
    telemetry: &Telemetry,
    times: &[f64],
    window_s: f64,
) -> Result<Option<Vec<[f64; 2]>>> {
    let mut truth = Series::new("truth");
    for r in &telemetry.rows {
        if let Some(p) = r.truth {
            truth.push(r.t_s, p)?;
        }
    }
    Ok(times.iter().map(|t| truth.nearest(*t, window_s)).collect())
}

/// The telemetry rows not yet handed to the navigator.
struct TelemetryFeed<'a> {
    rows: &'a [TelemetryRow],
    mount: &'a CameraMount,
    next: usize,
}

impl TelemetryFeed<'_> {
    /// Pushes every row with `t_s ≤ until` not pushed yet.
    fn push_until<B: Backend>(&mut self, nav: &mut Navigator<B>, until: f64) -> Result<()> {
        while let Some(r) = self.rows.get(self.next).filter(|r| r.t_s <= until) {
            if let Some(att) = &r.attitude {
                nav.push_attitude(r.t_s, self.mount.camera_to_map(att))?;
            }
            if let Some(agl) = r.agl_m {
                nav.push_altimeter(r.t_s, agl)?;
            }
            if let Some(alt) = r.alt_m {
                nav.push_altitude(r.t_s, alt)?;
            }
            self.next += 1;
        }
        Ok(())
    }
}
