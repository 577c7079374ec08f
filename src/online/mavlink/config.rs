//! What a MAVLink endpoint is configured with: ids, key, outputs, the map ↔ WGS84
//! conversion, and the `udpin:` / `udpout:` address forms.

use super::geoconv::GeoConvert;
use crate::error::{Error, FormatKind, Location, Result};
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::Path;

/// Which messages [`super::MavlinkOut`] sends per fix (the heartbeat and status text
/// are always sent).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OutputSet {
    /// `GPS_INPUT` (ArduPilot `GPS1_TYPE` = 14, MAV); needs [`MavlinkConfig::geo`].
    pub gps_input: bool,
    /// `ODOMETRY` in `MAV_FRAME_LOCAL_NED` (PX4 external vision).
    pub odometry: bool,
}

impl Default for OutputSet {
    /// `GPS_INPUT` only.
    fn default() -> Self {
        OutputSet {
            gps_input: true,
            odometry: false,
        }
    }
}

/// The configuration both [`super::MavlinkIn`] and [`super::MavlinkOut`] take.
#[derive(Debug, Clone, PartialEq)]
pub struct MavlinkConfig {
    /// vtrn's own system and component ids (sent in every header). Defaults 1 and
    /// 197 (`MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY`), the autopilot's system.
    pub own_sysid: u8,
    pub own_compid: u8,
    /// The only sender accepted: the autopilot's system and component ids.
    /// Defaults 1 and 1 (`MAV_COMP_ID_AUTOPILOT1`).
    pub peer_sysid: u8,
    pub peer_compid: u8,
    /// MAVLink 2 signing key: with one, everything sent is signed and only correctly
    /// signed, fresh messages are accepted ([`super`] docs, "Who may talk to it").
    pub key: Option<[u8; 32]>,
    /// The signing link id of what vtrn sends (default 0).
    pub link_id: u8,
    pub outputs: OutputSet,
    /// Map metres ↔ WGS84 (for `GPS_INPUT` and for resets given in latitude/longitude).
    pub geo: Option<GeoConvert>,
    /// Allow a wildcard listen address (`0.0.0.0`, `::`); refused unless set.
    pub allow_wildcard: bool,
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        MavlinkConfig {
            own_sysid: 1,
            own_compid: 197,
            peer_sysid: 1,
            peer_compid: 1,
            key: None,
            link_id: 0,
            outputs: OutputSet::default(),
            geo: None,
            allow_wildcard: false,
        }
    }
}

impl MavlinkConfig {
    /// Reads a signing key: exactly 32 raw bytes, or 64 hexadecimal digits (any case)
    /// with an optional trailing newline. Anything else is an error naming the file.
    pub fn read_key(path: &Path) -> Result<[u8; 32]> {
        let bytes = crate::fsio::read_bytes(path)?;
        if bytes.len() == 32 {
            let mut k = [0u8; 32];
            k.copy_from_slice(&bytes);
            return Ok(k);
        }
        let text = bytes.strip_suffix(b"\n").unwrap_or(&bytes);
        let text = text.strip_suffix(b"\r").unwrap_or(text);
        if text.len() != 64 {
            return Err(Error::format(
                path,
                Location::Whole,
                FormatKind::WrongSize,
                format!(
                    "{} bytes: a key is 32 raw bytes or 64 hexadecimal digits",
                    bytes.len()
                ),
            ));
        }
        let mut k = [0u8; 32];
        for (i, pair) in text.chunks(2).enumerate() {
            let hex = std::str::from_utf8(pair).ok();
            k[i] = hex
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .ok_or_else(|| {
                    Error::format(
                        path,
                        Location::Byte(2 * i as u64),
                        FormatKind::NotNumeric,
                        "expected two hexadecimal digits",
                    )
                })?;
        }
        Ok(k)
    }
}

/// The socket address of `addr` given as `PREFIX:HOST:PORT` (`HOST` an IP address,
/// `[v6]`, or a name such as `localhost`), for one of the `prefixes` (`udpin`,
/// `udpout`, ...).
pub fn parse_address(addr: &str, prefixes: &[&str]) -> Result<SocketAddr> {
    let bad = |why: String| Error::invalid(format!("MAVLink address `{addr}`"), why);
    let forms = prefixes.join(":HOST:PORT or ");
    let rest = prefixes
        .iter()
        .find_map(|p| addr.strip_prefix(p).and_then(|r| r.strip_prefix(':')))
        .ok_or_else(|| bad(format!("expected {forms}:HOST:PORT")))?;
    let mut found = rest
        .to_socket_addrs()
        .map_err(|e| bad(format!("`{rest}` is not HOST:PORT ({e})")))?;
    found
        .next()
        .ok_or_else(|| bad(format!("`{rest}` resolves to no address")))
}

/// Refuses a wildcard listen address unless `allow` (see [`MavlinkConfig::allow_wildcard`]).
pub fn check_listen(sa: &SocketAddr, allow: bool) -> Result<()> {
    if sa.ip().is_unspecified() && !allow {
        return Err(Error::invalid(
            "MAVLink listen address",
            format!(
                "{sa} listens on every interface: give the one address to listen on \
                 (default loopback), or allow a wildcard explicitly"
            ),
        ));
    }
    Ok(())
}
