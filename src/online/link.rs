//! The runner's side of the wire: telemetry events in, fixes out.
//!
//! A [`TelemetrySource`] (a telemetry CSV played at its times, MAVLink on UDP)
//! yields [`LinkEvent`]s stamped with their arrival time; a [`FixSink`] (MAVLink
//! `GPS_INPUT` / `ODOMETRY`, NDJSON, CSV) takes one [`Fix`] per estimate and a
//! heartbeat tick. Both report what they counted and refused in [`LinkCounters`].

use crate::error::Result;
use crate::pmf::integrity::Integrity;
use crate::vision::mount::AirframeAttitude;
use std::time::{Duration, Instant};

/// One telemetry reading or command as it arrived. `t_s` is on the source's clock
/// (MAVLink: `time_boot_ms` / 1000); the runner maps it to the frames' clock with a
/// stated offset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LinkEvent {
    /// The airframe's attitude (NED).
    Attitude {
        t_s: f64,
        attitude: AirframeAttitude,
    },
    /// A downward range (radar or laser altimeter), m above ground.
    Altimeter { t_s: f64, agl_m: f64 },
    /// Altitude above the DEM's vertical datum, m.
    Altitude { t_s: f64, alt_m: f64 },
    /// Re-initialise the filter at a new fix: map-frame position (m) and its 1σ (m).
    Reset {
        t_s: f64,
        xy_m: [f64; 2],
        sigma_m: f64,
    },
}

/// An event and when it arrived (monotonic clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arrived {
    pub at: Instant,
    pub event: LinkEvent,
}

/// What a source or sink counted (shown in the status line and the summary).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkCounters {
    /// Messages or rows accepted.
    pub accepted: u64,
    /// Parsed but not used (a message type vtrn does not read).
    pub ignored: u64,
    /// From another system or component id.
    pub wrong_sender: u64,
    /// Truncated, malformed or failing the CRC.
    pub malformed: u64,
    /// Unsigned, wrongly signed or replayed while a key is set.
    pub unauthenticated: u64,
    /// Commands refused (unsigned with a key set, or not understood).
    pub refused_commands: u64,
    /// Sends that failed (peer gone, buffer full).
    pub send_errors: u64,
    /// From the right sender, authenticated, but a value outside its range (a range
    /// beyond the sensor's own min/max, a non-finite angle, a quaternion far from unit
    /// norm): not used.
    pub out_of_range: u64,
}

/// A source of telemetry events.
pub trait TelemetrySource {
    /// Every event that arrives within `timeout` (an empty vector when none did);
    /// an error only when the source is broken beyond recovery.
    fn poll(&mut self, timeout: Duration) -> Result<Vec<Arrived>>;
    /// What it has counted so far.
    fn counters(&self) -> LinkCounters;
    /// `true` once a finite source (a file) has given everything.
    fn finished(&self) -> bool {
        false
    }
    /// The time (source's clock, s) up to which every event has been delivered, when
    /// the source knows it (a file played at its times); `None` (the default) when
    /// only the events themselves tell (the runner then takes the newest event's time).
    fn horizon_s(&self) -> Option<f64> {
        None
    }
}

/// One estimate as handed to the autopilot or a log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// Frame time (s, frames' clock).
    pub t_s: f64,
    /// Map-frame position (m) and its covariance (m²).
    pub xy_m: [f64; 2],
    pub cov_m2: [[f64; 2]; 2],
    /// WGS84 latitude and longitude (degrees) when the DEM's frame converts to it.
    pub lat_lon_deg: Option<[f64; 2]>,
    /// Altitude above the DEM's datum used at this frame (m), when known.
    pub alt_m: Option<f64>,
    pub integrity: Integrity,
    /// Wall-clock latency from the frame's arrival to this fix (s).
    pub latency_s: f64,
}

/// A consumer of fixes.
pub trait FixSink {
    /// Hands over one fix (written and flushed, or sent, before returning).
    fn fix(&mut self, fix: &Fix) -> Result<()>;
    /// Called at least once a second: heartbeat, status text on change.
    fn tick(&mut self, now: Instant, integrity: Integrity) -> Result<()>;
    /// What it has counted so far.
    fn counters(&self) -> LinkCounters;
}
