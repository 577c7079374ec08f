//! MAVLink 2 on UDP: telemetry and resets from the autopilot ([`MavlinkIn`], a
//! [`TelemetrySource`]), position fixes, heartbeat and status to it ([`MavlinkOut`], a
//! [`FixSink`]), with the `mavlink` crate's common dialect.
//!
//! - [`config`]: [`MavlinkConfig`] (ids, key, outputs, map conversion), the address forms.
//! - [`wire`]: framing, CRC, sender and signature checks, signing of what is sent.
//! - [`decode`]: messages → [`LinkEvent`]s: which message and field gives what, the
//!   altitude source and why, the boot-time clock, the reset command.
//! - [`encode`]: `HEARTBEAT`, `GPS_INPUT`, `ODOMETRY`, `STATUSTEXT`, `COMMAND_ACK`
//!   fields, with the accuracy formulas.
//! - [`geoconv`] and [`utm`]: map metres ↔ WGS84.
//!
//! # Who may talk to it
//!
//! [`MavlinkIn`] listens only on the address given (`udpin:127.0.0.1:14550`): a
//! wildcard (`0.0.0.0`, `::`) is refused unless [`MavlinkConfig::allow_wildcard`]. It
//! accepts only frames from the configured peer (system and component id). With a key
//! ([`MavlinkConfig::read_key`], 32 bytes) every frame sent is signed (MAVLink 2
//! signing: a 48-bit timestamp in 10 µs since 2015-01-01, the first 6 bytes of
//! SHA-256 over key, header, payload, CRC, link id and timestamp) and only frames
//! correctly signed with that key, with a timestamp newer than the last one accepted
//! from the same (link id, system, component), are accepted. Unsigned, wrongly signed
//! and replayed frames are dropped unanswered and counted `unauthenticated` (and
//! `refused_commands` when they were commands). Without a key, resets are accepted
//! from the configured peer: set a key on any link that others can reach. Everything
//! counted is in [`LinkCounters`]: `malformed` (bad framing, CRC, payload),
//! `wrong_sender`, `unauthenticated`, `refused_commands`, `out_of_range`, `ignored`
//! (messages vtrn does not read, MAVLink 1 frames without a key), `send_errors`.
//! Nothing received can panic: every length is checked before it is used.
//!
//! The signing uses the `mavlink` crate's own check
//! ([`mavlink::SigningData::verify_signature`]) on receive and its signature formula
//! ([`mavlink::MAVLinkV2MessageRaw::calculate_signature`]) on send, with vtrn's
//! process-wide timestamp ([`wire::next_timestamp`]) so that the two sockets never
//! reuse one.
//!
//! # On the aircraft: what each output needs
//!
//! **ArduPilot, `GPS_INPUT`** (vtrn as a MAVLink GPS; `OutputSet { gps_input: true, .. }`):
//!
//! | parameter | value | why |
//! |---|---|---|
//! | `GPS1_TYPE` (`GPS_TYPE` before 4.5) | 14 (MAV) | GPS 1 is fed by `GPS_INPUT` (`gps_id` 0) |
//! | `EK3_SRC1_POSXY` | 3 (GPS) | horizontal position from it |
//! | `EK3_SRC1_VELXY` | 0 (None), or 5 (optical flow) | vtrn sends no velocity (flagged ignored; a GPS source would read zeros) |
//! | `EK3_SRC1_POSZ` | 1 (Baro) | vtrn sends no altitude (flagged ignored) |
//! | `EK3_SRC1_VELZ` | 0 (None) | likewise |
//! | `EK3_GPS_CHECK` | 0 | vtrn reports 0 satellites; its HDOP follows the covariance |
//! | `GPS1_DELAY_MS` (`GPS_DELAY_MS` before 4.5) | frame exposure → fix latency | the EKF fuses the fix at its time |
//! | `SERIALn_PROTOCOL` | 2 (MAVLink 2) | on the companion's port (or a mavlink-router UDP endpoint) |
//!
//! **PX4, `ODOMETRY`** (external vision; `OutputSet { odometry: true, .. }`):
//!
//! | parameter | value | why |
//! |---|---|---|
//! | `EKF2_EV_CTRL` | 1 | horizontal position only (no vertical, velocity or yaw) |
//! | `EKF2_EV_QMIN` | 1 | drops the fixes vtrn marks `quality` −1 (not converged) |
//! | `EKF2_EV_NOISE_MD` | 0 | use the message's covariance (`EKF2_EVP_NOISE` bounds it below) |
//! | `EKF2_EV_DELAY` | frame exposure → fix latency (ms) | |
//! | `EKF2_GPS_CTRL` | 0 | no GNSS |
//! | `EKF2_HGT_REF` | 0 (baro) | vtrn sends no z |
//! | `MAV_n_CONFIG`, `MAV_n_MODE` | the companion's port, Onboard | |
//!
//! The ODOMETRY frame is `MAV_FRAME_LOCAL_NED` about the DEM's centre
//! ([`GeoConvert::origin_xy_m`]); to geo-reference PX4's local frame, set its EKF
//! origin there from the ground station (`MAV_CMD_DO_SET_GLOBAL_ORIGIN`). Signing on the
//! autopilot side is set up as usual (ArduPilot and PX4 take the key from the ground
//! station's `SETUP_SIGNING`); vtrn's key file holds the same 32 bytes.

pub mod config;
pub mod decode;
pub mod encode;
pub mod geoconv;
pub mod input;
pub mod output;
pub mod utm;
pub mod wire;

pub use config::{MavlinkConfig, OutputSet};
pub use geoconv::GeoConvert;
pub use input::MavlinkIn;
pub use output::MavlinkOut;

#[allow(unused_imports)] // named by the docs above
use crate::online::link::{FixSink, LinkCounters, LinkEvent, TelemetrySource};
