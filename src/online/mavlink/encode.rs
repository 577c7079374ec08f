//! The messages vtrn sends, built from a [`Fix`] and the integrity status.
//!
//! **`HEARTBEAT`** (1 Hz): `MAV_TYPE_ONBOARD_CONTROLLER`, `MAV_AUTOPILOT_INVALID`,
//! system status `MAV_STATE_ACTIVE` while converged, `MAV_STATE_STANDBY` otherwise.
//!
//! **`GPS_INPUT`** (per fix): latitude/longitude in degE7 (rounded), `fix_type` 3
//! (`GPS_FIX_TYPE_3D_FIX`) only while the integrity is converged, 1
//! (`GPS_FIX_TYPE_NO_FIX`) otherwise. With `P` the fix's 2×2 covariance (m²):
//!
//! ```text
//! horiz_accuracy = sqrt(λ_max(P))                 (m: the largest 1σ in any horizontal direction)
//! hdop           = sqrt(P_xx + P_yy) / σ_UERE      (DRMS = HDOP · σ_UERE), σ_UERE = 5 m
//! ```
//!
//! `horiz_accuracy` bounds the 1σ along north and along east, which is how ArduPilot's
//! EKF3 uses it (the noise of each horizontal position observation). σ_UERE is the
//! order of a single-frequency receiver's user-equivalent range error, so an autopilot's
//! HDOP gate (ArduPilot `GPS_HDOP_GOOD` = 1.4 at arming) passes only for a fix about as
//! good as a GPS one. vtrn estimates neither altitude nor velocity: `ignore_flags` marks
//! the altitude, VDOP, horizontal and vertical velocity, speed accuracy and vertical
//! accuracy as ignored (the altitude field still carries the telemetry altitude used,
//! or 0). `satellites_visible` is 0 (there are none), `yaw` 0 (not given). The time is
//! the host clock's: `time_usec` in UNIX µs, `time_week` / `time_week_ms` its GPS time
//! (GPS epoch 1980-01-06, [`GPS_LEAP_SECONDS`] leap seconds).
//!
//! **`ODOMETRY`** (per fix): `frame_id` `MAV_FRAME_LOCAL_NED` about an origin (the DEM's
//! centre with a map conversion, else the first fix), `child_frame_id`
//! `MAV_FRAME_BODY_FRD`; x north = map y − origin y, y east = map x − origin x, z
//! unknown. `pose_covariance` (the upper triangle of the 6×6 x, y, z, roll, pitch,
//! yaw covariance, row by row) holds `[0] = P_yy`, `[1] = P_xy`, `[6] = P_xx` (north,
//! east), zero cross terms with the other axes, and NaN for the z and angle variances;
//! z, the quaternion and the velocities are NaN, MAVLink's "unknown" (PX4 reads NaN as
//! "not given"). `quality` is 100 while converged and −1 ("failed") otherwise,
//! `estimator_type` `MAV_ESTIMATOR_TYPE_VISION`.
//!
//! **`STATUSTEXT`** on a change of integrity: `vtrn: converged` (`INFO`), `vtrn:
//! converging` / `vtrn: reacquiring` (`NOTICE`), `vtrn: lost` (`WARNING`).

use crate::online::link::Fix;
use crate::pmf::integrity::{sigma_radius, Integrity};
use mavlink::dialects::common::{self as mav, MavMessage};
use std::time::{SystemTime, UNIX_EPOCH};

/// σ_UERE of the HDOP (m), module docs.
pub const HDOP_UERE_M: f64 = 5.0;
/// GPS − UTC (s) since 2017-01-01 (IERS Bulletin C; none announced since).
pub const GPS_LEAP_SECONDS: u64 = 18;
/// UNIX time (s) of the GPS epoch, 1980-01-06 00:00 UTC.
const GPS_EPOCH_UNIX_S: u64 = 315_964_800;
const WEEK_S: u64 = 604_800;

/// The host clock in UNIX microseconds (0 before 1970).
pub fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

/// GPS week and milliseconds into the week of a UNIX time (µs), module docs.
pub fn gps_week(unix_us: u64) -> (u16, u32) {
    let gps_ms = (unix_us / 1000).saturating_sub(GPS_EPOCH_UNIX_S * 1000) + GPS_LEAP_SECONDS * 1000;
    (
        (gps_ms / (WEEK_S * 1000)) as u16,
        (gps_ms % (WEEK_S * 1000)) as u32,
    )
}

pub fn heartbeat(integrity: Integrity) -> MavMessage {
    MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: mav::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: mav::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: mav::MavModeFlag::empty(),
        system_status: if integrity.usable() {
            mav::MavState::MAV_STATE_ACTIVE
        } else {
            mav::MavState::MAV_STATE_STANDBY
        },
        mavlink_version: 3,
    })
}

pub fn status_text(integrity: Integrity) -> MavMessage {
    use mav::MavSeverity as S;
    let severity = match integrity {
        Integrity::Converged => S::MAV_SEVERITY_INFO,
        Integrity::Lost => S::MAV_SEVERITY_WARNING,
        Integrity::Converging | Integrity::Reacquiring => S::MAV_SEVERITY_NOTICE,
    };
    MavMessage::STATUSTEXT(mav::STATUSTEXT_DATA {
        severity,
        text: format!("vtrn: {}", integrity.name()).as_str().into(),
        ..Default::default()
    })
}

/// Whether the fix's position and covariance are finite (nothing else is sent).
pub fn finite(fix: &Fix) -> bool {
    fix.xy_m
        .iter()
        .chain(fix.cov_m2.iter().flatten())
        .all(|v| v.is_finite())
}

/// `GPS_INPUT` of `fix` at `lat_lon_deg` (module docs), stamped `unix_us`.
pub fn gps_input(fix: &Fix, lat_lon_deg: [f64; 2], unix_us: u64) -> MavMessage {
    use mav::GpsInputIgnoreFlags as I;
    let p = &fix.cov_m2;
    let (time_week, time_week_ms) = gps_week(unix_us);
    MavMessage::GPS_INPUT(mav::GPS_INPUT_DATA {
        time_usec: unix_us,
        time_week_ms,
        time_week,
        lat: (lat_lon_deg[0] * 1e7).round() as i32,
        lon: (lat_lon_deg[1] * 1e7).round() as i32,
        alt: fix.alt_m.unwrap_or(0.0) as f32,
        hdop: ((p[0][0] + p[1][1]).max(0.0).sqrt() / HDOP_UERE_M) as f32,
        horiz_accuracy: sigma_radius(p) as f32,
        ignore_flags: I::GPS_INPUT_IGNORE_FLAG_ALT
            | I::GPS_INPUT_IGNORE_FLAG_VDOP
            | I::GPS_INPUT_IGNORE_FLAG_VEL_HORIZ
            | I::GPS_INPUT_IGNORE_FLAG_VEL_VERT
            | I::GPS_INPUT_IGNORE_FLAG_SPEED_ACCURACY
            | I::GPS_INPUT_IGNORE_FLAG_VERTICAL_ACCURACY,
        gps_id: 0,
        fix_type: if fix.integrity.usable() {
            mav::GpsFixType::GPS_FIX_TYPE_3D_FIX
        } else {
            mav::GpsFixType::GPS_FIX_TYPE_NO_FIX
        },
        satellites_visible: 0,
        ..Default::default()
    })
}

/// `ODOMETRY` of `fix` about `origin_xy_m` (module docs), stamped `unix_us`.
pub fn odometry(fix: &Fix, origin_xy_m: [f64; 2], unix_us: u64) -> MavMessage {
    let p = &fix.cov_m2;
    let mut pose = [0f32; 21];
    pose[0] = p[1][1] as f32;
    pose[1] = p[0][1] as f32;
    pose[6] = p[0][0] as f32;
    for i in [11, 15, 18, 20] {
        pose[i] = f32::NAN;
    }
    let mut vel = [0f32; 21];
    vel[0] = f32::NAN;
    MavMessage::ODOMETRY(mav::ODOMETRY_DATA {
        time_usec: unix_us,
        x: (fix.xy_m[1] - origin_xy_m[1]) as f32,
        y: (fix.xy_m[0] - origin_xy_m[0]) as f32,
        z: f32::NAN,
        q: [f32::NAN; 4],
        vx: f32::NAN,
        vy: f32::NAN,
        vz: f32::NAN,
        rollspeed: f32::NAN,
        pitchspeed: f32::NAN,
        yawspeed: f32::NAN,
        pose_covariance: pose,
        velocity_covariance: vel,
        frame_id: mav::MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: mav::MavFrame::MAV_FRAME_BODY_FRD,
        estimator_type: mav::MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION,
        quality: if fix.integrity.usable() { 100 } else { -1 },
        ..Default::default()
    })
}

/// `COMMAND_ACK` of `command` with `result`, addressed to `target` (system, component).
pub fn command_ack(command: mav::MavCmd, result: mav::MavResult, target: (u8, u8)) -> MavMessage {
    MavMessage::COMMAND_ACK(mav::COMMAND_ACK_DATA {
        command,
        result,
        target_system: target.0,
        target_component: target.1,
        ..Default::default()
    })
}
