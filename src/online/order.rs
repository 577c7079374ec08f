//! The order in which telemetry meets the frames online, the rule that makes an
//! online run and `vtrn nav` on its recording give the same estimates, bit for bit.
//!
//! # The rule
//!
//! Telemetry events are held, sorted by time on the frames' clock
//! (`t = t_source + offset`), until a frame takes them. Frame `k` at `t_k` is navigated
//! once the telemetry has *reached* `t_k + lead` (an event at or after it has arrived,
//! the source says everything up to it was delivered, or the source is finished), or
//! once it has waited `telemetry_wait` for that; it is then given every held event
//! with `t ≤ t_k + lead`, in time order — exactly what `vtrn nav --lead-s <lead>`
//! gives frame `k` from the recorded TELEMETRY.csv. An event that arrives later with
//! `t ≤ t_k + lead` of a frame already navigated (or at or before the last time of its
//! kind) is *late*: dropped and counted, never given to the navigator, so that no
//! frame's inputs depend on when things arrived beyond this rule.
//!
//! # What is given is what is recorded
//!
//! An event is canonicalised before it is held, to the value that its TELEMETRY.csv
//! cells read back as: a time in [`TIME_RANGE`], readings in their columns' ranges
//! (else refused and counted); Euler angles to radians `r` for which a degree value `d`
//! exists with `d.to_radians() == r` (the nearest few `f64` around `r.to_degrees()`
//! are tried, else `r` becomes `r.to_degrees().to_radians()`), written as `d`; a
//! quaternion normalised as the reader normalises it, its components written as given.

use super::link::{Arrived, LinkEvent};
use crate::nav::telemetry::QUATERNION_NORM_TOLERANCE;
use crate::nav::telemetry::{AGL_RANGE, ALT_RANGE, PITCH_RANGE, ROLL_YAW_RANGE, TIME_RANGE};
use crate::vision::mount::AirframeAttitude;
use nalgebra::UnitQuaternion;
use std::time::Instant;

/// A telemetry reading, canonicalised (module docs), on the frames' clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    pub t_s: f64,
    pub at: Instant,
    pub value: Value,
}

/// What a reading carries. `Euler` keeps the degrees it is recorded as.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    Euler {
        rad: [f64; 3],
        deg: [f64; 3],
    },
    Quaternion {
        q: UnitQuaternion<f64>,
        raw: [f64; 4],
    },
    Altimeter(f64),
    Altitude(f64),
}

impl Value {
    /// 0 attitude, 1 altimeter, 2 altitude (each kind's times must increase).
    pub fn kind(&self) -> usize {
        match self {
            Value::Euler { .. } | Value::Quaternion { .. } => 0,
            Value::Altimeter(_) => 1,
            Value::Altitude(_) => 2,
        }
    }

    /// The kind's name in outputs: `attitude`, `altimeter`, `altitude`.
    pub fn kind_name(&self) -> &'static str {
        ["attitude", "altimeter", "altitude"][self.kind()]
    }

    /// The attitude as the navigator is given it.
    pub fn attitude(&self) -> Option<AirframeAttitude> {
        match *self {
            Value::Euler { rad, .. } => Some(AirframeAttitude::Euler {
                roll_rad: rad[0],
                pitch_rad: rad[1],
                yaw_rad: rad[2],
            }),
            Value::Quaternion { q, .. } => Some(AirframeAttitude::Quaternion(q)),
            _ => None,
        }
    }
}

/// A reset command as it arrived (frames' clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResetCmd {
    pub t_s: f64,
    pub at: Instant,
    pub xy_m: [f64; 2],
    pub sigma_m: f64,
}

/// What the queue counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct QueueCounters {
    /// Held, then given to a frame.
    pub given: u64,
    /// Arrived too late for the rule (module docs).
    pub late: u64,
    /// Out of range, non-finite, or a bad quaternion.
    pub refused: u64,
}

/// The held telemetry (module docs).
#[derive(Debug, Default)]
pub struct TelemetryQueue {
    offset_s: f64,
    /// Set the offset from the first reading (its arrival since this instant less its
    /// own time), when given.
    auto_from: Option<Instant>,
    held: Vec<Reading>,
    resets: Vec<ResetCmd>,
    /// The newest time seen (frames' clock), and each kind's last time taken.
    newest_s: Option<f64>,
    last_of_kind: [Option<f64>; 3],
    /// `t_k + lead` of the last frame navigated.
    taken_until: Option<f64>,
    pub counters: QueueCounters,
    /// Refusals and late arrivals not yet collected (what, t_s, why).
    rejected: Vec<(&'static str, f64, &'static str)>,
}

impl TelemetryQueue {
    /// A queue mapping the source's clock to the frames' by `+ offset_s`.
    pub fn new(offset_s: f64) -> TelemetryQueue {
        TelemetryQueue {
            offset_s,
            ..Default::default()
        }
    }

    /// A queue whose offset is set by the first reading: its arrival (s since `start`)
    /// less its own time (a reading's latency on the link enters the offset).
    pub fn auto_offset(start: Instant) -> TelemetryQueue {
        TelemetryQueue {
            auto_from: Some(start),
            ..Default::default()
        }
    }

    /// The offset in use (s): frames' clock = source's clock + offset.
    pub fn offset_s(&self) -> f64 {
        self.offset_s
    }

    /// Takes in what arrived; resets are held apart (see [`TelemetryQueue::resets`]).
    pub fn ingest(&mut self, events: &[Arrived]) {
        for a in events {
            if let Some(start) = self.auto_from.take() {
                let since = a.at.saturating_duration_since(start).as_secs_f64();
                self.offset_s = since - event_time(&a.event);
            }
            if let LinkEvent::Reset { t_s, xy_m, sigma_m } = a.event {
                self.resets.push(ResetCmd {
                    t_s: t_s + self.offset_s,
                    at: a.at,
                    xy_m,
                    sigma_m,
                });
                continue;
            }
            match canonical(&a.event, self.offset_s) {
                Some((t_s, value)) => self.hold(Reading {
                    t_s,
                    at: a.at,
                    value,
                }),
                None => {
                    self.counters.refused += 1;
                    self.rejected
                        .push((kind_of(&a.event), event_time(&a.event), "refused"));
                }
            }
        }
    }

    /// Holds one reading in time order, unless it is late.
    fn hold(&mut self, r: Reading) {
        let k = r.value.kind();
        let late = self.taken_until.is_some_and(|u| r.t_s <= u)
            || self.last_of_kind[k].is_some_and(|l| r.t_s <= l)
            || self
                .held
                .iter()
                .any(|h| h.value.kind() == k && h.t_s == r.t_s);
        if late {
            self.counters.late += 1;
            self.rejected.push((r.value.kind_name(), r.t_s, "late"));
            return;
        }
        self.newest_s = Some(self.newest_s.map_or(r.t_s, |n| n.max(r.t_s)));
        let at = self.held.partition_point(|h| h.t_s <= r.t_s);
        self.held.insert(at, r);
    }

    /// Whether the telemetry has reached `t` (module docs): an event at or after it
    /// was seen, or the source's own horizon (frames' clock, when it has one) is there.
    pub fn reached(&self, t: f64, source_horizon_s: Option<f64>) -> bool {
        self.newest_s.is_some_and(|n| n >= t)
            || source_horizon_s.is_some_and(|h| h + self.offset_s >= t)
    }

    /// The held readings with `t ≤ until` in time order, taken out; later arrivals at
    /// or before `until` are late from now on.
    pub fn take_until(&mut self, until: f64) -> Vec<Reading> {
        let n = self.held.partition_point(|h| h.t_s <= until);
        let out: Vec<Reading> = self.held.drain(..n).collect();
        for r in &out {
            self.last_of_kind[r.value.kind()] = Some(r.t_s);
        }
        self.counters.given += out.len() as u64;
        self.taken_until = Some(self.taken_until.map_or(until, |u| u.max(until)));
        out
    }

    /// The resets that arrived, taken out.
    pub fn resets(&mut self) -> Vec<ResetCmd> {
        std::mem::take(&mut self.resets)
    }

    /// The refused and late readings since the last call (kind, time, why).
    pub fn rejected(&mut self) -> Vec<(&'static str, f64, &'static str)> {
        std::mem::take(&mut self.rejected)
    }

    /// Readings held (bounded by what arrives within `lead` plus the wait).
    pub fn held(&self) -> usize {
        self.held.len()
    }

    /// The newest reading's time (frames' clock).
    pub fn newest_s(&self) -> Option<f64> {
        self.newest_s
    }

    /// The latest time of a reading given to a frame so far (frames' clock).
    pub fn last_given_s(&self) -> Option<f64> {
        self.last_of_kind.iter().flatten().copied().reduce(f64::max)
    }
}

fn kind_of(e: &LinkEvent) -> &'static str {
    match e {
        LinkEvent::Attitude { .. } => "attitude",
        LinkEvent::Altimeter { .. } => "altimeter",
        LinkEvent::Altitude { .. } => "altitude",
        LinkEvent::Reset { .. } => "reset",
    }
}

fn event_time(e: &LinkEvent) -> f64 {
    match *e {
        LinkEvent::Attitude { t_s, .. }
        | LinkEvent::Altimeter { t_s, .. }
        | LinkEvent::Altitude { t_s, .. }
        | LinkEvent::Reset { t_s, .. } => t_s,
    }
}

/// The event on the frames' clock as its TELEMETRY.csv cells read back (module docs);
/// `None` when it is out of range. Never called with a reset.
pub fn canonical(e: &LinkEvent, offset_s: f64) -> Option<(f64, Value)> {
    let t = event_time(e) + offset_s;
    if !TIME_RANGE.contains(t) {
        return None;
    }
    let value = match *e {
        LinkEvent::Altimeter { agl_m, .. } => {
            (AGL_RANGE.contains(agl_m) && agl_m < 1e5).then_some(Value::Altimeter(agl_m))?
        }
        LinkEvent::Altitude { alt_m, .. } => {
            (ALT_RANGE.contains(alt_m) && alt_m < 1e5).then_some(Value::Altitude(alt_m))?
        }
        LinkEvent::Attitude { attitude, .. } => canonical_attitude(&attitude)?,
        LinkEvent::Reset { .. } => return None,
    };
    Some((t, value))
}

/// An attitude as its cells read back (module docs), `None` out of range.
fn canonical_attitude(a: &AirframeAttitude) -> Option<Value> {
    match *a {
        AirframeAttitude::Euler {
            roll_rad,
            pitch_rad,
            yaw_rad,
        } => {
            let mut rad = [0.0; 3];
            let mut deg = [0.0; 3];
            let ranges = [ROLL_YAW_RANGE, PITCH_RANGE, ROLL_YAW_RANGE];
            for (i, r) in [roll_rad, pitch_rad, yaw_rad].into_iter().enumerate() {
                let (rr, d) = degrees_of(r)?;
                if !ranges[i].contains(d) {
                    return None;
                }
                (rad[i], deg[i]) = (rr, d);
            }
            Some(Value::Euler { rad, deg })
        }
        AirframeAttitude::Quaternion(q) => {
            let raw = [q.w, q.i, q.j, q.k];
            let quat = nalgebra::Quaternion::new(raw[0], raw[1], raw[2], raw[3]);
            let norm = quat.norm();
            ((norm - 1.0).abs() <= QUATERNION_NORM_TOLERANCE).then(|| Value::Quaternion {
                q: UnitQuaternion::from_quaternion(quat),
                raw,
            })
        }
    }
}

/// Radians `r` and degrees `d` with `d.to_radians() == r` exactly: `r` itself when one
/// of the few `f64` around `r.to_degrees()` maps back to it, else the round trip of
/// `r`; `None` for a non-finite angle.
pub fn degrees_of(r: f64) -> Option<(f64, f64)> {
    if !r.is_finite() {
        return None;
    }
    let d0 = r.to_degrees();
    let (mut up, mut down) = (d0, d0);
    for _ in 0..4 {
        for d in [up, down] {
            if d.to_radians() == r {
                return Some((r, d));
            }
        }
        up = up.next_up();
        down = down.next_down();
    }
    Some((d0.to_radians(), d0))
}
