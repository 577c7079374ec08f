//! A simulated flight's telemetry as a real flight logs it (the navigator's
//! TELEMETRY.csv, [`crate::nav::telemetry`]), and its frames' times (`frames.csv`,
//! [`crate::nav::frames`]): what `vtrn simulate --frames` writes beside the frames.
//!
//! One telemetry row per frame, at the frame's time: `agl_m` the radar altimeter's
//! reading (the sensor log's `agl`, bias and noise included), `alt_m` the flight
//! altitude (the log's `alt`), the truth (the log's `true_x`, `true_y`) and the
//! airframe's attitude: with `[attitude] source = "ahrs"` and `ahrs_sigma_deg > 0` the
//! AHRS readings the simulator's VO used ([`Flight::ahrs`], camera-to-map rotations)
//! turned into airframe Euler angles through the default nadir mount
//! ([`CameraMount::body_to_ned_of`]), so that a navigator reading the file sees the
//! attitudes the simulator's VO saw; otherwise the true attitude of the level flight:
//! roll 0, pitch 0, yaw the track's heading ([`headings`]).

use crate::nav::telemetry::{Telemetry, TelemetryRow};
use crate::sim::plan::headings;
use crate::sim::scenario::{AttitudeSource, Scenario};
use crate::sim::sensors::Flight;
use crate::vision::mount::{AirframeAttitude, CameraMount};

/// The telemetry of `flight`, a flight of `scn` (see the module docs).
pub fn flight_telemetry(scn: &Scenario, flight: &Flight) -> Telemetry {
    let noisy_ahrs =
        scn.attitude.source == AttitudeSource::Ahrs && scn.attitude.ahrs_sigma_deg > 0.0;
    let mount = CameraMount::default();
    let yaw = headings(&flight.truth);
    let rows = flight
        .log
        .iter()
        .enumerate()
        .map(|(k, row)| {
            let (roll_rad, pitch_rad, yaw_rad) = if noisy_ahrs {
                mount.body_to_ned_of(&flight.ahrs[k]).euler_angles()
            } else {
                (0.0, 0.0, yaw[k])
            };
            TelemetryRow {
                line: k + 2,
                t_s: row.t,
                agl_m: row.agl,
                alt_m: Some(row.alt),
                attitude: Some(AirframeAttitude::Euler {
                    roll_rad,
                    pitch_rad,
                    yaw_rad,
                }),
                truth: row.truth,
            }
        })
        .collect();
    Telemetry { rows }
}

/// The `frames.csv` rows of `flight`'s frames: frame k's file name (`name(k)`) and its
/// time, one per log row.
pub fn frame_list(flight: &Flight, name: impl Fn(usize) -> String) -> Vec<(String, f64)> {
    flight
        .log
        .iter()
        .enumerate()
        .map(|(k, row)| (name(k), row.t))
        .collect()
}
