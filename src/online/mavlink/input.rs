//! [`MavlinkIn`]: telemetry and commands from the autopilot on a UDP socket.

use super::config::{check_listen, parse_address, MavlinkConfig};
use super::decode::{Decoder, Outcome};
use super::encode::command_ack;
use super::wire::{Receiver, Sender, Verdict};
use crate::error::{Error, Result};
use crate::online::link::{Arrived, LinkCounters, TelemetrySource};
use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// Most datagrams read by one [`TelemetrySource::poll`] (a flood cannot hold it).
pub const MAX_DATAGRAMS_PER_POLL: usize = 4096;

/// MAVLink telemetry source: listens on one UDP address and turns the configured
/// peer's messages into events ([`super`] docs). Commands are acknowledged to the
/// address they came from.
pub struct MavlinkIn {
    socket: UdpSocket,
    rx: Receiver,
    tx: Sender,
    decoder: Decoder,
    counters: LinkCounters,
    buf: Vec<u8>,
}

impl MavlinkIn {
    /// Listens on `addr`, `udpin:HOST:PORT` (or `udp:HOST:PORT`); a wildcard host is
    /// refused unless `cfg.allow_wildcard`. Port 0 picks a free port
    /// ([`MavlinkIn::local_addr`]).
    pub fn bind(addr: &str, cfg: &MavlinkConfig) -> Result<MavlinkIn> {
        let sa = parse_address(addr, &["udpin", "udp"])?;
        check_listen(&sa, cfg.allow_wildcard)?;
        let socket = UdpSocket::bind(sa).map_err(|e| net_error(&sa, "listen on", e))?;
        Ok(MavlinkIn {
            socket,
            rx: Receiver::new((cfg.peer_sysid, cfg.peer_compid), cfg.key),
            tx: Sender::new(cfg.own_sysid, cfg.own_compid, cfg.key, cfg.link_id),
            decoder: Decoder::new((cfg.own_sysid, cfg.own_compid), cfg.geo),
            counters: LinkCounters::default(),
            buf: vec![0u8; 65_536],
        })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> Result<SocketAddr> {
        self.socket
            .local_addr()
            .map_err(|e| Error::invalid("MAVLink socket", e.to_string()))
    }

    /// One datagram, waiting up to `wait` (`None`: only what is queued).
    fn recv(&mut self, wait: Option<Duration>) -> Result<Option<(usize, SocketAddr)>> {
        let set = match wait {
            Some(d) if !d.is_zero() => self
                .socket
                .set_nonblocking(false)
                .and_then(|_| self.socket.set_read_timeout(Some(d))),
            _ => self.socket.set_nonblocking(true),
        };
        set.map_err(|e| Error::invalid("MAVLink socket", e.to_string()))?;
        match self.socket.recv_from(&mut self.buf) {
            Ok(got) => Ok(Some(got)),
            Err(e) => match e.kind() {
                // ICMP errors of an earlier acknowledgement, and no data.
                ErrorKind::WouldBlock
                | ErrorKind::TimedOut
                | ErrorKind::Interrupted
                | ErrorKind::ConnectionRefused
                | ErrorKind::ConnectionReset => Ok(None),
                _ => Err(Error::invalid("MAVLink socket", e.to_string())),
            },
        }
    }

    /// Counts and converts the frames of one datagram from `from`.
    fn datagram(&mut self, len: usize, from: SocketAddr, out: &mut Vec<Arrived>) {
        let at = Instant::now();
        let key_set = self.rx.signed();
        for verdict in self.rx.datagram(&self.buf[..len]) {
            let c = &mut self.counters;
            match verdict {
                Verdict::Malformed => c.malformed += 1,
                Verdict::Version1 if key_set => c.unauthenticated += 1,
                Verdict::Version1 | Verdict::Unknown => c.ignored += 1,
                Verdict::WrongSender => c.wrong_sender += 1,
                Verdict::Unauthenticated { command } => {
                    c.unauthenticated += 1;
                    c.refused_commands += command as u64;
                }
                Verdict::Accept(msg) => match self.decoder.decode(&msg, at) {
                    Outcome::Event(event) => {
                        c.accepted += 1;
                        out.push(Arrived { at, event });
                    }
                    Outcome::Ignored => c.ignored += 1,
                    Outcome::OutOfRange => c.out_of_range += 1,
                    Outcome::Command {
                        command,
                        result,
                        reset,
                    } => {
                        match reset {
                            Some(event) => {
                                c.accepted += 1;
                                out.push(Arrived { at, event });
                            }
                            None => c.refused_commands += 1,
                        }
                        self.acknowledge(command, result, from);
                    }
                },
            }
        }
    }

    /// Sends a COMMAND_ACK to `to` (a failure counts as a send error).
    fn acknowledge(
        &mut self,
        command: mavlink::dialects::common::MavCmd,
        result: mavlink::dialects::common::MavResult,
        to: SocketAddr,
    ) {
        let peer = self.rx.peer();
        let bytes = self.tx.encode(&command_ack(command, result, peer));
        if self.socket.send_to(&bytes, to).is_err() {
            self.counters.send_errors += 1;
        }
    }
}

impl TelemetrySource for MavlinkIn {
    /// Waits up to `timeout` for the first event, then reads what is queued (at most
    /// [`MAX_DATAGRAMS_PER_POLL`] datagrams in all).
    fn poll(&mut self, timeout: Duration) -> Result<Vec<Arrived>> {
        let deadline = Instant::now() + timeout;
        let mut out = Vec::new();
        for _ in 0..MAX_DATAGRAMS_PER_POLL {
            let wait = (out.is_empty()).then(|| deadline.saturating_duration_since(Instant::now()));
            let Some((len, from)) = self.recv(wait)? else {
                if out.is_empty() && Instant::now() < deadline {
                    continue;
                }
                break;
            };
            self.datagram(len, from, &mut out);
        }
        Ok(out)
    }

    fn counters(&self) -> LinkCounters {
        self.counters
    }
}

/// An error of the socket at `sa`.
pub fn net_error(sa: &SocketAddr, what: &str, e: std::io::Error) -> Error {
    Error::invalid("MAVLink address", format!("cannot {what} {sa}: {e}"))
}
