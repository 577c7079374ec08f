//! What an online run counts: frames navigated and discarded, the latency from a
//! frame's arrival to its estimate written, the time converged; the status line and
//! the summary.
//!
//! Latencies go into a histogram of log-spaced bins (1 % wide, from 10 µs to 1000 s):
//! bounded memory over any flight, quantiles to within 1 % (each reported as its bin's
//! upper edge), the maximum exact.

use super::link::LinkCounters;
use super::order::QueueCounters;
use crate::pmf::integrity::Integrity;
use serde::Serialize;

/// Smallest latency binned (s); below it counts in the first bin.
const HIST_MIN_S: f64 = 1e-5;
/// Relative width of a bin.
const HIST_RATIO: f64 = 1.01;
/// Bins: 10 µs · 1.01^n reaches 1000 s at n ≈ 1852.
const HIST_BINS: usize = 1853;

/// A latency histogram (module docs).
#[derive(Debug, Clone)]
pub struct Latency {
    bins: Vec<u64>,
    count: u64,
    max_s: f64,
}

impl Default for Latency {
    fn default() -> Self {
        Latency {
            bins: vec![0; HIST_BINS],
            count: 0,
            max_s: 0.0,
        }
    }
}

impl Latency {
    /// Adds one latency (s); a non-finite or negative one counts as 0.
    pub fn add(&mut self, s: f64) {
        let s = if s.is_finite() { s.max(0.0) } else { 0.0 };
        let i = if s <= HIST_MIN_S {
            0
        } else {
            ((s / HIST_MIN_S).ln() / HIST_RATIO.ln()).ceil() as usize
        };
        self.bins[i.min(HIST_BINS - 1)] += 1;
        self.count += 1;
        self.max_s = self.max_s.max(s);
    }

    /// The `q`-quantile (0..=1) as its bin's upper edge (s), at most the maximum;
    /// `None` before the first latency.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        if self.count == 0 {
            return None;
        }
        let want = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= want {
                let edge = HIST_MIN_S * HIST_RATIO.powi(i as i32);
                return Some(edge.min(self.max_s));
            }
        }
        Some(self.max_s)
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    pub fn max_s(&self) -> f64 {
        self.max_s
    }
}

/// The run's counters.
#[derive(Debug, Clone, Default)]
pub struct Stats {
    pub processed: u64,
    /// Discarded frames by reason (follow's [`super::follow::Discard`] names, and
    /// `no_time`, `frame_error`).
    pub dropped: u64,
    pub incomplete: u64,
    pub out_of_order: u64,
    pub unreadable: u64,
    pub no_time: u64,
    /// Frames the navigator refused (an error: wrong size, a filter failure).
    pub frame_errors: u64,
    /// Frames navigated with stale telemetry (no fix handed to the sinks).
    pub stale: u64,
    pub resets: u64,
    pub latency: Latency,
    /// Frame-clock seconds with a converged fix, and in all (between navigated frames).
    pub converged_s: f64,
    pub flown_s: f64,
    /// Fixes a sink refused, output lines that could not be written.
    pub sink_errors: u64,
    pub output_errors: u64,
}

/// The summary printed at the end (and written as JSON with `--summary`).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub frames_processed: u64,
    pub frames_dropped: u64,
    pub frames_incomplete: u64,
    pub frames_out_of_order: u64,
    pub frames_unreadable: u64,
    pub frames_without_time: u64,
    pub frame_errors: u64,
    pub frames_stale: u64,
    pub resets: u64,
    pub latency_p50_ms: Option<f64>,
    pub latency_p99_ms: Option<f64>,
    pub latency_max_ms: Option<f64>,
    pub converged_s: f64,
    pub flown_s: f64,
    pub last_integrity: Integrity,
    pub telemetry: QueueCounters,
    pub source: LinkCounters,
    pub sinks: Vec<LinkCounters>,
    pub sink_errors: u64,
    pub output_errors: u64,
    /// Why `--record` stopped, if it did.
    pub record_failed: Option<String>,
}

impl Stats {
    /// The summary with the counters of the link's ends.
    pub fn summary(
        &self,
        last: Integrity,
        telemetry: QueueCounters,
        source: LinkCounters,
        sinks: Vec<LinkCounters>,
        record_failed: Option<String>,
    ) -> Summary {
        let ms = |s: Option<f64>| s.map(|s| s * 1e3);
        let l = &self.latency;
        Summary {
            frames_processed: self.processed,
            frames_dropped: self.dropped,
            frames_incomplete: self.incomplete,
            frames_out_of_order: self.out_of_order,
            frames_unreadable: self.unreadable,
            frames_without_time: self.no_time,
            frame_errors: self.frame_errors,
            frames_stale: self.stale,
            resets: self.resets,
            latency_p50_ms: ms(l.quantile(0.5)),
            latency_p99_ms: ms(l.quantile(0.99)),
            latency_max_ms: ms((l.count() > 0).then_some(l.max_s())),
            converged_s: self.converged_s,
            flown_s: self.flown_s,
            last_integrity: last,
            telemetry,
            source,
            sinks,
            sink_errors: self.sink_errors,
            output_errors: self.output_errors,
            record_failed,
        }
    }
}

/// `12.3 ms`, or `-` when there is none.
fn ms(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.1} ms"))
}

impl Summary {
    /// The status line (stderr, every few seconds): integrity, frames, latency, links.
    pub fn status_line(&self, stale: bool) -> String {
        let links: u64 = self.sinks.iter().map(|c| c.send_errors).sum();
        let s = &self.source;
        format!(
            "vtrn nav: {}{} | frames {} navigated, {} dropped, {} skipped | latency p50 {} p99 {} max {} | telemetry {} given, {} late, {} refused | link in {} ok, {} wrong sender, {} malformed, {} unauthenticated, {} out of range, {} refused commands | send errors {}",
            self.last_integrity.name(),
            if stale { " (telemetry stale)" } else { "" },
            self.frames_processed,
            self.frames_dropped,
            self.frames_incomplete + self.frames_out_of_order + self.frames_unreadable + self.frames_without_time + self.frame_errors,
            ms(self.latency_p50_ms),
            ms(self.latency_p99_ms),
            ms(self.latency_max_ms),
            self.telemetry.given,
            self.telemetry.late,
            self.telemetry.refused,
            s.accepted,
            s.wrong_sender,
            s.malformed,
            s.unauthenticated,
            s.out_of_range,
            s.refused_commands,
            links + self.sink_errors,
        )
    }

    /// The summary's lines (printed on stderr at the end).
    pub fn lines(&self) -> Vec<String> {
        let share = if self.flown_s > 0.0 {
            100.0 * self.converged_s / self.flown_s
        } else {
            0.0
        };
        let mut out = vec![
            format!(
                "frames: {} navigated, {} dropped (busy), {} incomplete, {} out of order, {} unreadable, {} without a time, {} refused by the navigator; {} with stale telemetry",
                self.frames_processed, self.frames_dropped, self.frames_incomplete, self.frames_out_of_order,
                self.frames_unreadable, self.frames_without_time, self.frame_errors, self.frames_stale
            ),
            format!(
                "latency (frame arrival → estimate written): median {}, p99 {}, max {}",
                ms(self.latency_p50_ms), ms(self.latency_p99_ms), ms(self.latency_max_ms)
            ),
            format!(
                "converged {:.1} s of {:.1} s ({share:.0} %); last status {}; {} resets",
                self.converged_s, self.flown_s, self.last_integrity.name(), self.resets
            ),
        ];
        if let Some(why) = &self.record_failed {
            out.push(format!("--record stopped: {why}"));
        }
        out
    }
}
