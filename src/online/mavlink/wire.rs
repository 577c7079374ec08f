//! MAVLink 2 frames on a UDP datagram: checking what arrives (framing, CRC, sender,
//! signature) and building what is sent (sequence, signature).
//!
//! A datagram may hold several frames back to back. Each is checked in this order,
//! the first failure deciding its [`Verdict`]:
//!
//! 1. framing: a MAVLink 2 start byte `0xFD`, no incompatibility flag but "signed"
//!    (the MAVLink spec says to drop unknown ones), and the whole frame present; else
//!    `Malformed` and the rest of the datagram is dropped (its frame boundaries are
//!    lost). A MAVLink 1 frame (`0xFE`) is `Version1` (vtrn speaks MAVLink 2 only:
//!    signing needs it, and ArduPilot and PX4 speak it by default).
//! 2. message id: one outside the common dialect is `Unknown` (its CRC cannot be
//!    checked without the dialect's CRC extra byte).
//! 3. CRC-16/MCRF4XX with the message's CRC extra: `Malformed` on a mismatch.
//! 4. sender: not the configured (system, component) → `WrongSender`.
//! 5. signature (with a key): the MAVLink 2 signing check of the `mavlink` crate
//!    ([`mavlink::SigningData::verify_signature`]): the 48-bit timestamp (10 µs units
//!    since 2015-01-01 00:00 UTC) must be newer than the last accepted one of the same
//!    (link id, system, component) stream, a new stream no more than a minute older
//!    than the newest timestamp seen, and the signature must equal the first 6 bytes of
//!    `SHA-256(key ‖ header ‖ payload ‖ CRC ‖ link id ‖ timestamp)`. Unsigned,
//!    wrongly signed and replayed frames are `Unauthenticated`.
//! 6. payload: decoded by the dialect (a value outside an enum is `Malformed`).
//!
//! Sending signs with the same formula. The timestamp comes from one process-wide
//! clock ([`next_timestamp`]): the system time in 10 µs units, but always at least one
//! more than the last one used, so that the telemetry source's acknowledgements and
//! the fix sink's messages (two sockets, one sender id and link id) never reuse a
//! timestamp, which the peer would reject as a replay.

use mavlink::dialects::common::MavMessage;
use mavlink::{
    MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, SigningConfig, SigningData,
};
use std::sync::atomic::{AtomicU64, Ordering};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const IFLAG_SIGNED: u8 = 0x01;
/// STX + 9 header bytes.
const V2_HEADER: usize = 10;
const CRC_LEN: usize = 2;
const SIGNATURE_LEN: usize = 13;
/// COMMAND_INT and COMMAND_LONG.
pub const COMMAND_IDS: [u32; 2] = [75, 76];

/// What one frame of a datagram turned out to be (module docs).
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    Accept(MavMessage),
    Malformed,
    Version1,
    Unknown,
    WrongSender,
    /// Unsigned, wrongly signed or replayed; `command` when it was a COMMAND_INT or
    /// COMMAND_LONG.
    Unauthenticated {
        command: bool,
    },
}

/// Checks frames from one peer (module docs).
pub struct Receiver {
    peer: (u8, u8),
    signing: Option<SigningData>,
}

impl Receiver {
    /// Accepts frames from `peer` = (system, component); with a `key`, only signed ones.
    pub fn new(peer: (u8, u8), key: Option<[u8; 32]>) -> Receiver {
        Receiver {
            peer,
            signing: key.map(|k| SigningData::from_config(SigningConfig::new(k, 0, true, false))),
        }
    }

    /// Whether a key is set (only signed frames are accepted).
    pub fn signed(&self) -> bool {
        self.signing.is_some()
    }

    /// The accepted (system, component).
    pub fn peer(&self) -> (u8, u8) {
        self.peer
    }

    /// The verdicts of every frame in `datagram`, in order (module docs).
    pub fn datagram(&self, datagram: &[u8]) -> Vec<Verdict> {
        let mut out = Vec::new();
        let mut rest = datagram;
        while !rest.is_empty() {
            let Some(len) = frame_len(rest) else {
                out.push(Verdict::Malformed);
                break;
            };
            let (frame, tail) = rest.split_at(len);
            rest = tail;
            if frame[0] == STX_V1 {
                out.push(Verdict::Version1);
                continue;
            }
            let verdict = self.frame(frame);
            let stop = verdict == Verdict::Malformed;
            out.push(verdict);
            if stop {
                break;
            }
        }
        out
    }

    /// Steps 2–6 of the module docs on one whole MAVLink 2 frame.
    fn frame(&self, frame: &[u8]) -> Verdict {
        let mut buf = [0u8; mavlink::consts::MAX_FRAME_SIZE];
        buf[..frame.len()].copy_from_slice(frame);
        let raw = MAVLinkV2MessageRaw::from_bytes_unparsed(buf);
        let id = raw.message_id();
        if MavMessage::default_message_from_id(id).is_none() {
            return Verdict::Unknown;
        }
        if !raw.has_valid_crc::<MavMessage>() {
            return Verdict::Malformed;
        }
        if (raw.system_id(), raw.component_id()) != (self.peer.0 as u32, self.peer.1) {
            return Verdict::WrongSender;
        }
        if let Some(s) = &self.signing {
            if !s.verify_signature(&raw) {
                return Verdict::Unauthenticated {
                    command: COMMAND_IDS.contains(&id),
                };
            }
        }
        match MavMessage::parse(MavlinkVersion::V2, id, raw.payload()) {
            Ok(m) => Verdict::Accept(m),
            Err(_) => Verdict::Malformed,
        }
    }
}

/// The length of the frame at the start of `bytes`, when it is a whole MAVLink 1 or 2
/// frame with no unknown incompatibility flag (module docs, step 1).
fn frame_len(bytes: &[u8]) -> Option<usize> {
    let len = match bytes.first()? {
        &STX_V1 => 8 + *bytes.get(1)? as usize,
        &STX_V2 => {
            let iflags = *bytes.get(2)?;
            if iflags & !IFLAG_SIGNED != 0 {
                return None;
            }
            let sig = if iflags & IFLAG_SIGNED != 0 {
                SIGNATURE_LEN
            } else {
                0
            };
            V2_HEADER + *bytes.get(1)? as usize + CRC_LEN + sig
        }
        _ => return None,
    };
    (bytes.len() >= len).then_some(len)
}

/// Builds frames from one sender id (module docs).
pub struct Sender {
    sysid: u8,
    compid: u8,
    sequence: u8,
    key: Option<[u8; 32]>,
    link_id: u8,
}

impl Sender {
    pub fn new(sysid: u8, compid: u8, key: Option<[u8; 32]>, link_id: u8) -> Sender {
        Sender {
            sysid,
            compid,
            sequence: 0,
            key,
            link_id,
        }
    }

    /// The bytes of `msg` as the next frame: sequence number, and signed with a key.
    pub fn encode(&mut self, msg: &MavMessage) -> Vec<u8> {
        let header = MavHeader {
            system_id: self.sysid as u32,
            component_id: self.compid,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut raw = MAVLinkV2MessageRaw::new();
        match &self.key {
            None => raw.serialize_message(header, msg),
            Some(key) => {
                raw.serialize_message_for_signing(header, msg);
                let ts = next_timestamp().to_le_bytes();
                raw.signature_timestamp_bytes_mut()
                    .copy_from_slice(&ts[..6]);
                *raw.signature_link_id_mut() = self.link_id;
                let mut sig = [0u8; 6];
                raw.calculate_signature(key, &mut sig);
                raw.signature_value_mut().copy_from_slice(&sig);
            }
        }
        raw.raw_bytes().to_vec()
    }
}

/// The last signing timestamp handed out in this process.
static LAST_TIMESTAMP: AtomicU64 = AtomicU64::new(0);

/// Seconds from 1970-01-01 to 2015-01-01 00:00 UTC, the signing epoch.
const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;

/// The next signing timestamp: the system time in 10 µs since 2015-01-01, and more
/// than every one handed out before in this process (module docs).
pub fn next_timestamp() -> u64 {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0);
    let now = now.saturating_sub(SIGNING_EPOCH_UNIX_S * 1_000_000) / 10;
    let mut last = LAST_TIMESTAMP.load(Ordering::Relaxed);
    loop {
        let ts = now.max(last + 1);
        match LAST_TIMESTAMP.compare_exchange_weak(last, ts, Ordering::AcqRel, Ordering::Relaxed) {
            Ok(_) => return ts,
            Err(seen) => last = seen,
        }
    }
}
