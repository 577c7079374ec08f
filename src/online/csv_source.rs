//! A TELEMETRY.csv played as a [`TelemetrySource`]: each row's readings arrive when
//! the play clock reaches the row's time.
//!
//! The play clock starts at the source's creation: row `t_s` is due at
//! `start + (t_s − t_first) / speed` (`t_first` the first row's time; `speed` 1 is real
//! time, 0 gives every row at once). [`TelemetrySource::horizon_s`] is the telemetry
//! time the play clock has reached: everything up to it has been delivered. Each row
//! gives up to three events (attitude, altimeter, altitude) at its time; truth columns
//! are not telemetry and are not played.

use super::link::{Arrived, LinkCounters, LinkEvent, TelemetrySource};
use crate::error::{Error, Result};
use crate::nav::telemetry::Telemetry;
use std::time::{Duration, Instant};

/// A telemetry file played at its times (module docs).
pub struct CsvSource {
    telemetry: Telemetry,
    next: usize,
    start: Instant,
    speed: f64,
    /// The play clock at the last delivery: every row up to it was delivered.
    delivered_until: Option<f64>,
    counters: LinkCounters,
}

impl CsvSource {
    /// Plays `telemetry` from now at `speed` (finite, ≥ 0; 0 = all at once).
    pub fn new(telemetry: Telemetry, speed: f64) -> Result<CsvSource> {
        if !(speed.is_finite() && speed >= 0.0) {
            return Err(Error::invalid(
                "--play-speed",
                format!("{speed}: must be finite and ≥ 0 (0 = every row at once)"),
            ));
        }
        Ok(CsvSource {
            telemetry,
            next: 0,
            start: Instant::now(),
            speed,
            delivered_until: None,
            counters: LinkCounters::default(),
        })
    }

    /// The telemetry time the play clock has reached at `now`.
    fn clock_s(&self, now: Instant) -> f64 {
        let t0 = self.telemetry.rows.first().map_or(0.0, |r| r.t_s);
        if self.speed == 0.0 {
            return f64::INFINITY;
        }
        t0 + now.duration_since(self.start).as_secs_f64() * self.speed
    }

    /// When row `i` is due.
    fn due(&self, i: usize) -> Option<Instant> {
        let t0 = self.telemetry.rows.first()?.t_s;
        let r = self.telemetry.rows.get(i)?;
        if self.speed == 0.0 {
            return Some(self.start);
        }
        Some(self.start + Duration::from_secs_f64(((r.t_s - t0) / self.speed).max(0.0)))
    }

    /// The events of the rows due at `now`, stamped `now`.
    fn due_events(&mut self, now: Instant) -> Vec<Arrived> {
        let clock = self.clock_s(now);
        let mut out = Vec::new();
        while let Some(r) = self
            .telemetry
            .rows
            .get(self.next)
            .filter(|r| r.t_s <= clock)
        {
            let t_s = r.t_s;
            if let Some(attitude) = r.attitude {
                out.push(LinkEvent::Attitude { t_s, attitude });
            }
            if let Some(agl_m) = r.agl_m {
                out.push(LinkEvent::Altimeter { t_s, agl_m });
            }
            if let Some(alt_m) = r.alt_m {
                out.push(LinkEvent::Altitude { t_s, alt_m });
            }
            self.next += 1;
        }
        self.delivered_until = Some(clock);
        self.counters.accepted += out.len() as u64;
        out.into_iter()
            .map(|event| Arrived { at: now, event })
            .collect()
    }
}

impl TelemetrySource for CsvSource {
    fn poll(&mut self, timeout: Duration) -> Result<Vec<Arrived>> {
        let now = Instant::now();
        let got = self.due_events(now);
        if !got.is_empty() || self.finished() {
            return Ok(got);
        }
        let wake = self
            .due(self.next)
            .map_or(now + timeout, |d| d.min(now + timeout));
        std::thread::sleep(wake.saturating_duration_since(now));
        Ok(self.due_events(Instant::now()))
    }

    fn counters(&self) -> LinkCounters {
        self.counters
    }

    fn finished(&self) -> bool {
        self.next >= self.telemetry.rows.len()
    }

    fn horizon_s(&self) -> Option<f64> {
        self.delivered_until
    }
}
