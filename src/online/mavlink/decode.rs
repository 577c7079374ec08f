//! Accepted MAVLink messages → [`LinkEvent`]s.
//!
//! | message | event | field, unit | accepted when |
//! |---|---|---|---|
//! | `ATTITUDE` | `Attitude` (Euler) | `roll`, `pitch`, `yaw`, rad | finite, `\|roll\|, \|yaw\|` ≤ 2π, `\|pitch\|` ≤ π/2 |
//! | `ATTITUDE_QUATERNION` | `Attitude` (quaternion) | `q1..q4` = w, x, y, z | `\|q\|` within 1e-3 of 1 (then normalised) |
//! | `DISTANCE_SENSOR`, `orientation` = `MAV_SENSOR_ROTATION_PITCH_270` (facing down) | `Altimeter` | `current_distance`, cm → m | `min_distance` ≤ current ≤ `max_distance`, > 0 |
//! | `ALTITUDE` | `Altitude` | `altitude_amsl`, m | within (−1 km, 100 km] |
//! | `GLOBAL_POSITION_INT` | `Altitude` | `alt`, mm AMSL → m | same |
//! | `VFR_HUD` | `Altitude` | `alt`, m | same |
//!
//! A distance sensor facing another way is ignored; a value outside its range is
//! counted as out of range, not used.
//!
//! **Altitude.** The DEMs vtrn reads carry heights above mean sea level (EGM96 for
//! SRTM and DTED), so the altitude read is the autopilot's AMSL one, from the best
//! source the autopilot sends: `ALTITUDE.altitude_amsl` (explicitly AMSL, PX4 sends
//! it) before `GLOBAL_POSITION_INT.alt` (MSL in mm, both autopilots send it) before
//! `VFR_HUD.alt` (MSL by the spec, but older ArduPilot versions send it relative to
//! home). Once a better source has been seen, the worse ones are ignored, so that two
//! sources with different offsets are never mixed. In a GPS-denied flight these come
//! from the barometer (vtrn's `GPS_INPUT` marks its altitude as ignored, so its own
//! output never feeds back into them).
//!
//! **Time.** `t_s` is the autopilot's boot time, `time_boot_ms / 1000` (s). A message
//! without one (`VFR_HUD`, `ALTITUDE` whose `time_usec` is a UNIX time, a command)
//! takes the last boot time seen plus the monotonic time since it arrived; before any
//! boot time has arrived it is ignored. The runner maps boot time to the frames' clock
//! with its stated offset.
//!
//! **Reset.** `MAV_CMD_EXTERNAL_POSITION_ESTIMATE` (43003; "an external position
//! estimate ... for occasional position resets") in a `COMMAND_LONG` (param5/param6
//! latitude/longitude in degrees) or a `COMMAND_INT` (x/y in degE7, any global frame),
//! param3 the 1σ accuracy in metres, addressed to vtrn's system id and its component id
//! (or 0, every component). It becomes `Reset` at the position converted to map metres
//! (acknowledged `MAV_RESULT_ACCEPTED`); it is refused `DENIED` with a position that
//! does not convert or an accuracy that is not a finite positive number, `FAILED`
//! without a map conversion, `TEMPORARILY_REJECTED` before any boot time arrived. Any
//! other command is refused `UNSUPPORTED`; a command for another system is ignored.

use super::geoconv::GeoConvert;
use crate::nav::telemetry::{AGL_RANGE, ALT_RANGE, QUATERNION_NORM_TOLERANCE};
use crate::online::link::LinkEvent;
use crate::vision::mount::AirframeAttitude;
use mavlink::dialects::common::{self as mav, MavCmd, MavMessage, MavResult};
use nalgebra::{Quaternion, UnitQuaternion};
use std::f64::consts::{FRAC_PI_2, TAU};
use std::time::Instant;

/// Slack (rad) on the angle limits for the rounding of `f32` π/2 and 2π.
const ANGLE_SLACK_RAD: f64 = 1e-6;
/// Largest reset accuracy accepted (m).
pub const MAX_RESET_SIGMA_M: f64 = 1e6;

/// What one accepted message meant.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Event(LinkEvent),
    /// A message or command vtrn does not use (or not addressed to it).
    Ignored,
    /// A reading with a value outside its range.
    OutOfRange,
    /// A command for vtrn: the acknowledgement, and the reset when accepted.
    Command {
        command: MavCmd,
        result: MavResult,
        reset: Option<LinkEvent>,
    },
}

/// Turns messages into events (module docs).
pub struct Decoder {
    own: (u8, u8),
    geo: Option<GeoConvert>,
    /// The last boot time (s) and when it arrived.
    boot: Option<(f64, Instant)>,
    /// The best altitude source seen: 0 ALTITUDE, 1 GLOBAL_POSITION_INT, 2 VFR_HUD.
    alt_rank: u8,
}

impl Decoder {
    pub fn new(own: (u8, u8), geo: Option<GeoConvert>) -> Decoder {
        Decoder {
            own,
            geo,
            boot: None,
            alt_rank: u8::MAX,
        }
    }

    /// The meaning of `msg`, which arrived at `at` (module docs).
    pub fn decode(&mut self, msg: &MavMessage, at: Instant) -> Outcome {
        match msg {
            MavMessage::ATTITUDE(a) => {
                let t_s = self.boot_time(a.time_boot_ms, at);
                euler(a).map_or(Outcome::OutOfRange, |attitude| {
                    Outcome::Event(LinkEvent::Attitude { t_s, attitude })
                })
            }
            MavMessage::ATTITUDE_QUATERNION(q) => {
                let t_s = self.boot_time(q.time_boot_ms, at);
                quaternion(q).map_or(Outcome::OutOfRange, |attitude| {
                    Outcome::Event(LinkEvent::Attitude { t_s, attitude })
                })
            }
            MavMessage::DISTANCE_SENSOR(d) => self.distance(d, at),
            MavMessage::ALTITUDE(a) => {
                let t = (a.time_usec < 1_000_000_000_000_000)
                    .then_some(a.time_usec as f64 / 1e6)
                    .or_else(|| self.now(at));
                self.altitude(0, t, a.altitude_amsl as f64)
            }
            MavMessage::GLOBAL_POSITION_INT(g) => {
                let t = self.boot_time(g.time_boot_ms, at);
                self.altitude(1, Some(t), g.alt as f64 / 1000.0)
            }
            MavMessage::VFR_HUD(v) => self.altitude(2, self.now(at), v.alt as f64),
            MavMessage::COMMAND_LONG(c) => self.command(
                (c.target_system, c.target_component),
                c.command,
                Some([c.param5 as f64, c.param6 as f64]),
                c.param3 as f64,
                at,
            ),
            MavMessage::COMMAND_INT(c) => {
                let ll = global_frame(c.frame).then_some([c.x as f64 / 1e7, c.y as f64 / 1e7]);
                self.command(
                    (c.target_system, c.target_component),
                    c.command,
                    ll,
                    c.param3 as f64,
                    at,
                )
            }
            _ => Outcome::Ignored,
        }
    }

    /// Records a boot time and returns it in seconds.
    fn boot_time(&mut self, time_boot_ms: u32, at: Instant) -> f64 {
        let t = time_boot_ms as f64 / 1000.0;
        self.boot = Some((t, at));
        t
    }

    /// The boot time at `at`, from the last one seen (module docs).
    fn now(&self, at: Instant) -> Option<f64> {
        self.boot
            .map(|(t, seen)| t + at.saturating_duration_since(seen).as_secs_f64())
    }

    fn distance(&mut self, d: &mav::DISTANCE_SENSOR_DATA, at: Instant) -> Outcome {
        if d.orientation != mav::MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270 {
            return Outcome::Ignored;
        }
        let t_s = self.boot_time(d.time_boot_ms, at);
        let agl_m = d.current_distance as f64 / 100.0;
        let in_range = d.min_distance <= d.current_distance
            && d.current_distance <= d.max_distance
            && AGL_RANGE.contains(agl_m);
        if !in_range {
            return Outcome::OutOfRange;
        }
        Outcome::Event(LinkEvent::Altimeter { t_s, agl_m })
    }

    /// An altitude from the source of `rank` (module docs: only the best one seen).
    fn altitude(&mut self, rank: u8, t: Option<f64>, alt_m: f64) -> Outcome {
        if rank > self.alt_rank {
            return Outcome::Ignored;
        }
        self.alt_rank = rank;
        let Some(t_s) = t else {
            return Outcome::Ignored;
        };
        if !ALT_RANGE.contains(alt_m) {
            return Outcome::OutOfRange;
        }
        Outcome::Event(LinkEvent::Altitude { t_s, alt_m })
    }

    /// A command (module docs, "Reset").
    fn command(
        &self,
        target: (u8, u8),
        command: MavCmd,
        lat_lon: Option<[f64; 2]>,
        sigma_m: f64,
        at: Instant,
    ) -> Outcome {
        if target.0 != self.own.0 || (target.1 != 0 && target.1 != self.own.1) {
            return Outcome::Ignored;
        }
        let refuse = |result| Outcome::Command {
            command,
            result,
            reset: None,
        };
        if command != MavCmd::MAV_CMD_EXTERNAL_POSITION_ESTIMATE {
            return refuse(MavResult::MAV_RESULT_UNSUPPORTED);
        }
        let Some(geo) = &self.geo else {
            return refuse(MavResult::MAV_RESULT_FAILED);
        };
        let xy = lat_lon.and_then(|ll| geo.from_wgs84(ll).ok());
        let sigma_ok = sigma_m > 0.0 && sigma_m <= MAX_RESET_SIGMA_M;
        let (Some(xy_m), true) = (xy, sigma_ok) else {
            return refuse(MavResult::MAV_RESULT_DENIED);
        };
        let Some(t_s) = self.now(at) else {
            return refuse(MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
        };
        Outcome::Command {
            command,
            result: MavResult::MAV_RESULT_ACCEPTED,
            reset: Some(LinkEvent::Reset { t_s, xy_m, sigma_m }),
        }
    }
}

fn euler(a: &mav::ATTITUDE_DATA) -> Option<AirframeAttitude> {
    let (r, p, y) = (a.roll as f64, a.pitch as f64, a.yaw as f64);
    let ok = r.abs() <= TAU + ANGLE_SLACK_RAD
        && y.abs() <= TAU + ANGLE_SLACK_RAD
        && p.abs() <= FRAC_PI_2 + ANGLE_SLACK_RAD;
    ok.then_some(AirframeAttitude::Euler {
        roll_rad: r,
        pitch_rad: p.clamp(-FRAC_PI_2, FRAC_PI_2),
        yaw_rad: y,
    })
}

fn quaternion(q: &mav::ATTITUDE_QUATERNION_DATA) -> Option<AirframeAttitude> {
    let q = Quaternion::new(q.q1 as f64, q.q2 as f64, q.q3 as f64, q.q4 as f64);
    let ok = (q.norm() - 1.0).abs() <= QUATERNION_NORM_TOLERANCE;
    ok.then(|| AirframeAttitude::Quaternion(UnitQuaternion::from_quaternion(q)))
}

/// Whether a COMMAND_INT frame gives x/y as latitude/longitude (the `_INT` names are
/// deprecated synonyms that senders still use).
#[allow(deprecated)]
fn global_frame(f: mav::MavFrame) -> bool {
    use mav::MavFrame as F;
    matches!(
        f,
        F::MAV_FRAME_GLOBAL
            | F::MAV_FRAME_GLOBAL_INT
            | F::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | F::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | F::MAV_FRAME_GLOBAL_TERRAIN_ALT
            | F::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
    )
}
