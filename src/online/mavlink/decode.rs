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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::LocalFrame;
    use mav::{MavFrame, MavSensorOrientation};

    fn decoder() -> Decoder {
        Decoder::new(
            (1, 197),
            Some(GeoConvert::local(LocalFrame::new(47.25, 9.34))),
        )
    }

    fn gpi(t: u32, alt_mm: i32) -> MavMessage {
        MavMessage::GLOBAL_POSITION_INT(mav::GLOBAL_POSITION_INT_DATA {
            time_boot_ms: t,
            alt: alt_mm,
            ..Default::default()
        })
    }

    #[test]
    fn altitude_keeps_to_the_best_source_seen() {
        let (mut d, at) = (decoder(), Instant::now());
        let hud = |alt| {
            MavMessage::VFR_HUD(mav::VFR_HUD_DATA {
                alt,
                ..Default::default()
            })
        };
        // No boot time yet: VFR_HUD has no time of its own.
        assert_eq!(d.decode(&hud(900.0), at), Outcome::Ignored);
        let e = d.decode(&gpi(5000, 1_234_500), at);
        assert_eq!(
            e,
            Outcome::Event(LinkEvent::Altitude {
                t_s: 5.0,
                alt_m: 1234.5
            })
        );
        assert_eq!(d.decode(&hud(900.0), at), Outcome::Ignored, "worse source");
        let alt = MavMessage::ALTITUDE(mav::ALTITUDE_DATA {
            time_usec: 6_000_000,
            altitude_amsl: 1240.0,
            ..Default::default()
        });
        let e = d.decode(&alt, at);
        assert_eq!(
            e,
            Outcome::Event(LinkEvent::Altitude {
                t_s: 6.0,
                alt_m: 1240.0
            })
        );
        assert_eq!(d.decode(&gpi(7000, 1_234_500), at), Outcome::Ignored);
        // A UNIX-time ALTITUDE takes the boot clock (5 s at `at`).
        let unix = MavMessage::ALTITUDE(mav::ALTITUDE_DATA {
            time_usec: 1_700_000_000_000_000,
            altitude_amsl: f32::NAN,
            ..Default::default()
        });
        assert_eq!(d.decode(&unix, at), Outcome::OutOfRange, "NaN altitude");
    }

    #[test]
    fn ranges_refuse_what_a_sensor_cannot_mean() {
        let (mut d, at) = (decoder(), Instant::now());
        let ds = |cur, orientation| {
            MavMessage::DISTANCE_SENSOR(mav::DISTANCE_SENSOR_DATA {
                time_boot_ms: 10,
                min_distance: 20,
                max_distance: 4000,
                current_distance: cur,
                orientation,
                ..Default::default()
            })
        };
        let down = MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270;
        assert_eq!(
            d.decode(&ds(10, down), at),
            Outcome::OutOfRange,
            "below min"
        );
        assert_eq!(d.decode(&ds(u16::MAX, down), at), Outcome::OutOfRange);
        assert_eq!(
            d.decode(&ds(100, MavSensorOrientation::MAV_SENSOR_ROTATION_NONE), at),
            Outcome::Ignored
        );
        let q = |w: f32| {
            MavMessage::ATTITUDE_QUATERNION(mav::ATTITUDE_QUATERNION_DATA {
                q1: w,
                ..Default::default()
            })
        };
        assert_eq!(d.decode(&q(0.99), at), Outcome::OutOfRange, "|q| = 0.99");
        assert!(matches!(d.decode(&q(1.0005), at), Outcome::Event(_)));
        let att = |pitch: f32| {
            MavMessage::ATTITUDE(mav::ATTITUDE_DATA {
                pitch,
                ..Default::default()
            })
        };
        assert!(matches!(
            d.decode(&att(std::f32::consts::FRAC_PI_2), at),
            Outcome::Event(_)
        ));
        assert_eq!(d.decode(&att(1.6), at), Outcome::OutOfRange);
        assert_eq!(d.decode(&att(f32::NAN), at), Outcome::OutOfRange);
    }

    fn reset(target: (u8, u8), command: MavCmd, lat: f32, sigma: f32) -> MavMessage {
        MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
            target_system: target.0,
            target_component: target.1,
            command,
            param3: sigma,
            param5: lat,
            param6: 9.34,
            ..Default::default()
        })
    }

    #[test]
    fn reset_commands_and_their_answers() {
        let (mut d, at) = (decoder(), Instant::now());
        let ext = MavCmd::MAV_CMD_EXTERNAL_POSITION_ESTIMATE;
        let result = |o: Outcome| match o {
            Outcome::Command { result, reset, .. } => (result, reset.is_some()),
            other => panic!("{other:?}"),
        };
        let early = d.decode(&reset((1, 197), ext, 47.25, 20.0), at);
        assert_eq!(
            result(early),
            (MavResult::MAV_RESULT_TEMPORARILY_REJECTED, false)
        );
        d.decode(&gpi(1000, 0), at);
        let later = at + std::time::Duration::from_millis(500);
        let ok = d.decode(&reset((1, 0), ext, 47.25, 20.0), later);
        let Outcome::Command {
            reset: Some(LinkEvent::Reset { t_s, xy_m, sigma_m }),
            ..
        } = ok
        else {
            panic!("{ok:?}");
        };
        assert!(
            (t_s - 1.5).abs() < 1e-9 && sigma_m == 20.0 && xy_m[1].abs() < 1e-9,
            "{ok:?}"
        );
        for (msg, want) in [
            (
                reset((1, 197), ext, 47.25, f32::NAN),
                MavResult::MAV_RESULT_DENIED,
            ),
            (
                reset((1, 197), ext, 47.25, -1.0),
                MavResult::MAV_RESULT_DENIED,
            ),
            (
                reset((1, 197), ext, 95.0, 20.0),
                MavResult::MAV_RESULT_DENIED,
            ),
            (
                reset((1, 197), MavCmd::MAV_CMD_USER_1, 47.25, 20.0),
                MavResult::MAV_RESULT_UNSUPPORTED,
            ),
        ] {
            assert_eq!(result(d.decode(&msg, later)), (want, false));
        }
        assert_eq!(
            d.decode(&reset((2, 197), ext, 47.25, 20.0), later),
            Outcome::Ignored
        );
        assert_eq!(
            d.decode(&reset((1, 5), ext, 47.25, 20.0), later),
            Outcome::Ignored
        );
        let mut no_geo = Decoder::new((1, 197), None);
        no_geo.decode(&gpi(1000, 0), at);
        let r = result(no_geo.decode(&reset((1, 197), ext, 47.25, 20.0), at));
        assert_eq!(r, (MavResult::MAV_RESULT_FAILED, false));
        let local = MavMessage::COMMAND_INT(mav::COMMAND_INT_DATA {
            target_system: 1,
            command: ext,
            frame: MavFrame::MAV_FRAME_LOCAL_NED,
            param3: 20.0,
            ..Default::default()
        });
        assert_eq!(
            result(d.decode(&local, later)),
            (MavResult::MAV_RESULT_DENIED, false)
        );
    }
}
