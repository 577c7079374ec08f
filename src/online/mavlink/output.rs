//! [`MavlinkOut`]: heartbeat, status text and one position message per fix to the
//! autopilot, on a UDP socket that never blocks navigation.

use super::config::{parse_address, MavlinkConfig, OutputSet};
use super::encode;
use super::geoconv::GeoConvert;
use super::input::net_error;
use super::wire::Sender;
use crate::error::{Error, Result};
use crate::online::link::{Fix, FixSink, LinkCounters};
use crate::pmf::integrity::Integrity;
use mavlink::dialects::common::MavMessage;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// The heartbeat period.
pub const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);

/// MAVLink fix sink ([`super`] docs). Every message counts in
/// [`LinkCounters::accepted`] when sent and in [`LinkCounters::send_errors`] when the
/// send fails (peer gone, buffer full: the socket is non-blocking) or the fix is not
/// finite; neither ever makes [`FixSink::fix`] or [`FixSink::tick`] fail.
pub struct MavlinkOut {
    socket: UdpSocket,
    tx: Sender,
    outputs: OutputSet,
    geo: Option<GeoConvert>,
    counters: LinkCounters,
    next_heartbeat: Option<Instant>,
    last_status: Option<Integrity>,
    /// The ODOMETRY origin (map metres), set on the first fix without a conversion.
    origin: Option<[f64; 2]>,
}

impl MavlinkOut {
    /// Sends to `addr`, `udpout:HOST:PORT`, from an ephemeral port (on loopback when
    /// the target is). `GPS_INPUT` needs `cfg.geo`.
    pub fn connect(addr: &str, cfg: &MavlinkConfig) -> Result<MavlinkOut> {
        let sa = parse_address(addr, &["udpout"])?;
        if cfg.outputs.gps_input && cfg.geo.is_none() {
            return Err(Error::invalid(
                "MAVLink outputs",
                "GPS_INPUT needs latitude/longitude: the DEM's map conversion is missing",
            ));
        }
        let local = SocketAddr::new(local_ip(&sa), 0);
        let socket = UdpSocket::bind(local).map_err(|e| net_error(&local, "bind", e))?;
        socket
            .connect(sa)
            .and_then(|_| socket.set_nonblocking(true))
            .map_err(|e| net_error(&sa, "send to", e))?;
        Ok(MavlinkOut {
            socket,
            tx: Sender::new(cfg.own_sysid, cfg.own_compid, cfg.key, cfg.link_id),
            outputs: cfg.outputs,
            geo: cfg.geo,
            counters: LinkCounters::default(),
            next_heartbeat: None,
            last_status: None,
            origin: cfg.geo.map(|g| g.origin_xy_m),
        })
    }

    fn send(&mut self, msg: &MavMessage) {
        let bytes = self.tx.encode(msg);
        match self.socket.send(&bytes) {
            Ok(_) => self.counters.accepted += 1,
            Err(_) => self.counters.send_errors += 1,
        }
    }

    /// STATUSTEXT when `integrity` differs from the last one announced.
    fn announce(&mut self, integrity: Integrity) {
        if self.last_status != Some(integrity) {
            self.last_status = Some(integrity);
            self.send(&encode::status_text(integrity));
        }
    }
}

/// The address to send from: loopback for a loopback target, else any.
fn local_ip(target: &SocketAddr) -> IpAddr {
    match (target.ip().is_loopback(), target.is_ipv4()) {
        (true, true) => Ipv4Addr::LOCALHOST.into(),
        (true, false) => Ipv6Addr::LOCALHOST.into(),
        (false, true) => Ipv4Addr::UNSPECIFIED.into(),
        (false, false) => Ipv6Addr::UNSPECIFIED.into(),
    }
}

impl FixSink for MavlinkOut {
    /// STATUSTEXT on a change of integrity, then `GPS_INPUT` and/or `ODOMETRY`.
    fn fix(&mut self, fix: &Fix) -> Result<()> {
        self.announce(fix.integrity);
        if !encode::finite(fix) {
            self.counters.send_errors += 1;
            return Ok(());
        }
        let now = encode::unix_us();
        if let (true, Some(geo)) = (self.outputs.gps_input, self.geo) {
            let ll = geo.to_wgs84(fix.xy_m);
            self.send(&encode::gps_input(fix, ll, now));
        }
        if self.outputs.odometry {
            let origin = *self.origin.get_or_insert(fix.xy_m);
            self.send(&encode::odometry(fix, origin, now));
        }
        Ok(())
    }

    /// STATUSTEXT on a change of integrity; HEARTBEAT once per [`HEARTBEAT_PERIOD`]
    /// (on schedule, re-timed after a gap of more than a period).
    fn tick(&mut self, now: Instant, integrity: Integrity) -> Result<()> {
        self.announce(integrity);
        let due = self.next_heartbeat.is_none_or(|t| now >= t);
        if !due {
            return Ok(());
        }
        let next = self.next_heartbeat.map_or(now, |t| t) + HEARTBEAT_PERIOD;
        self.next_heartbeat = Some(if next <= now {
            now + HEARTBEAT_PERIOD
        } else {
            next
        });
        self.send(&encode::heartbeat(integrity));
        Ok(())
    }

    fn counters(&self) -> LinkCounters {
        self.counters
    }
}
