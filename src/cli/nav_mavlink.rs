//! `vtrn nav --follow`'s MAVLink flags → [`crate::online::mavlink`]'s source and sink
//! (what is read and sent, and the autopilot's parameters: that module's docs).

use crate::error::{Error, Result};
use crate::online::mavlink::{GeoConvert, MavlinkConfig, MavlinkIn, MavlinkOut, OutputSet};
use crate::terrain::Dem;
use clap::Args;
use std::path::PathBuf;

/// What to send per fix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MavSend {
    /// `GPS_INPUT` (ArduPilot, `GPS1_TYPE` = 14); needs a DEM that converts to WGS84.
    GpsInput,
    /// `ODOMETRY` in `MAV_FRAME_LOCAL_NED` about the DEM's centre (PX4 external vision).
    Odometry,
}

/// The MAVLink options of `vtrn nav --follow`.
#[derive(Debug, Clone, Args)]
pub struct MavlinkArgs {
    /// --follow: telemetry (ATTITUDE / ATTITUDE_QUATERNION, DISTANCE_SENSOR facing down,
    /// ALTITUDE > GLOBAL_POSITION_INT > VFR_HUD) and resets from MAVLink 2 on UDP,
    /// listening on this address only (a wildcard needs --mavlink-allow-wildcard).
    #[arg(long, value_name = "udpin:HOST:PORT")]
    pub mavlink_in: Option<String>,
    /// --follow: HEARTBEAT at 1 Hz, STATUSTEXT on each integrity change and one fix per
    /// estimate (--mavlink-send) to this address.
    #[arg(long, value_name = "udpout:HOST:PORT")]
    pub mavlink_out: Option<String>,
    /// MAVLink 2 signing key (32 raw bytes or 64 hex digits): everything sent is
    /// signed; only correctly signed, fresh messages are accepted.
    #[arg(long, value_name = "FILE")]
    pub mavlink_key: Option<PathBuf>,
    /// vtrn's own MAVLink system id.
    #[arg(long, default_value_t = 1)]
    pub sysid: u8,
    /// vtrn's own component id (197: MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY).
    #[arg(long, default_value_t = 197)]
    pub compid: u8,
    /// The autopilot's system id: the only sender accepted.
    #[arg(long, default_value_t = 1)]
    pub peer_sysid: u8,
    /// The autopilot's component id.
    #[arg(long, default_value_t = 1)]
    pub peer_compid: u8,
    /// Fix messages sent per estimate (comma-separated).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "gps-input")]
    pub mavlink_send: Vec<MavSend>,
    /// Allow a wildcard --mavlink-in address (0.0.0.0, ::): anyone on the network can
    /// then reach it (use --mavlink-key).
    #[arg(long)]
    pub mavlink_allow_wildcard: bool,
}

impl MavlinkArgs {
    /// Whether any MAVLink endpoint was asked for.
    pub fn any(&self) -> bool {
        self.mavlink_in.is_some() || self.mavlink_out.is_some()
    }
}

/// The endpoints' configuration over `dem` (its map ↔ WGS84 conversion, needed for
/// `GPS_INPUT` and for resets given in latitude/longitude).
pub fn config(a: &MavlinkArgs, dem: &Dem) -> Result<MavlinkConfig> {
    let outputs = OutputSet {
        gps_input: a.mavlink_send.contains(&MavSend::GpsInput),
        odometry: a.mavlink_send.contains(&MavSend::Odometry),
    };
    let geo = match GeoConvert::for_dem(dem) {
        Ok(g) => Some(g),
        Err(e) if outputs.gps_input && a.mavlink_out.is_some() => {
            return Err(Error::invalid(
                "--mavlink-send gps-input",
                format!("{e} (send odometry instead)"),
            ))
        }
        Err(_) => None,
    };
    let key = a
        .mavlink_key
        .as_deref()
        .map(MavlinkConfig::read_key)
        .transpose()?;
    Ok(MavlinkConfig {
        own_sysid: a.sysid,
        own_compid: a.compid,
        peer_sysid: a.peer_sysid,
        peer_compid: a.peer_compid,
        key,
        outputs,
        geo,
        allow_wildcard: a.mavlink_allow_wildcard,
        ..MavlinkConfig::default()
    })
}

/// The source and the sink asked for.
pub fn open(
    a: &MavlinkArgs,
    cfg: &MavlinkConfig,
) -> Result<(Option<MavlinkIn>, Option<MavlinkOut>)> {
    let input = a
        .mavlink_in
        .as_deref()
        .map(|addr| MavlinkIn::bind(addr, cfg))
        .transpose()?;
    let output = a
        .mavlink_out
        .as_deref()
        .map(|addr| MavlinkOut::connect(addr, cfg))
        .transpose()?;
    Ok((input, output))
}
