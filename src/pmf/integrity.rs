//! Integrity: whether a fix may be used, from the filter's own statistics.
//!
//! [`IntegrityMonitor::observe`] is fed every [`Estimate`] in order and returns one
//! [`Integrity`] per estimate. The rule (first that applies):
//!
//! - **Lost**: the step re-acquired ([`Flags::REACQUIRED`]), or at least
//!   `lost_large_innovations` of the last `window` updates had a large innovation
//!   ([`Flags::LARGE_INNOVATION`]).
//! - **Re-acquiring**: after a lost status, until the converged test below has held
//!   for `hold` consecutive estimates.
//! - **Converged**: the horizontal 1σ radius `sqrt(λ_max(P))` is at most
//!   `converged_sigma_m` and no large innovation was seen in the last `hold` updates,
//!   for `hold` consecutive estimates.
//! - **Converging**: otherwise (the start of a flight).
//!
//! Estimates without an update (no altimeter) change the counters only through the
//! covariance; they never make a status better than the last one by themselves.

use super::filter::{Estimate, Flags};

/// A fix's integrity status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrity {
    Converging,
    Converged,
    Lost,
    Reacquiring,
}

impl Integrity {
    /// The name written in outputs: `converging`, `converged`, `lost`, `reacquiring`.
    pub fn name(&self) -> &'static str {
        match self {
            Integrity::Converging => "converging",
            Integrity::Converged => "converged",
            Integrity::Lost => "lost",
            Integrity::Reacquiring => "reacquiring",
        }
    }

    /// Whether a fix with this status may be handed to an autopilot.
    pub fn usable(&self) -> bool {
        matches!(self, Integrity::Converged)
    }
}

/// The rule's parameters (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntegrityOptions {
    /// Largest 1σ radius (m) of a converged fix. Default 50.
    pub converged_sigma_m: f64,
    /// Consecutive estimates the converged test must hold. Default 5.
    pub hold: usize,
    /// Updates looked back over for large innovations. Default 10.
    pub window: usize,
    /// Large innovations within `window` that mean lost. Default 3.
    pub lost_large_innovations: usize,
}

impl Default for IntegrityOptions {
    fn default() -> Self {
        IntegrityOptions {
            converged_sigma_m: 50.0,
            hold: 5,
            window: 10,
            lost_large_innovations: 3,
        }
    }
}

/// Feeds on estimates, one status each (module docs).
#[derive(Debug, Clone)]
pub struct IntegrityMonitor {
    opts: IntegrityOptions,
    /// Large-innovation flags of the last `window` updates, newest last.
    recent: std::collections::VecDeque<bool>,
    /// Consecutive estimates the converged test has held.
    good: usize,
    status: Integrity,
}

impl IntegrityMonitor {
    pub fn new(opts: IntegrityOptions) -> IntegrityMonitor {
        IntegrityMonitor {
            opts,
            recent: Default::default(),
            good: 0,
            status: Integrity::Converging,
        }
    }

    /// The last status returned (`Converging` before the first estimate).
    pub fn status(&self) -> Integrity {
        self.status
    }

    /// Back to the start of a flight (after a reset to a new fix).
    pub fn reset(&mut self) {
        *self = IntegrityMonitor::new(self.opts);
    }

    /// The status of `est`, the next estimate of the flight (module docs).
    pub fn observe(&mut self, est: &Estimate) -> Integrity {
        let updated = est.log_evidence.is_some();
        if updated {
            self.recent
                .push_back(est.flags.contains(Flags::LARGE_INNOVATION));
            while self.recent.len() > self.opts.window.max(1) {
                self.recent.pop_front();
            }
        }
        let large = self.recent.iter().filter(|b| **b).count();
        let lost = est.flags.contains(Flags::REACQUIRED)
            || large >= self.opts.lost_large_innovations.max(1);
        if lost {
            self.good = 0;
            self.status = Integrity::Lost;
            return self.status;
        }
        let recent_clean = self.recent.iter().rev().take(self.opts.hold).all(|b| !*b);
        if sigma_radius(&est.moments.cov) <= self.opts.converged_sigma_m && recent_clean {
            self.good += 1;
        } else {
            self.good = 0;
        }
        let held = self.good >= self.opts.hold.max(1);
        self.status = match (self.status, held) {
            (_, true) => Integrity::Converged,
            (Integrity::Lost | Integrity::Reacquiring, false) => Integrity::Reacquiring,
            (Integrity::Converged, false) if updated => Integrity::Converging,
            (Integrity::Converged, false) => Integrity::Converged,
            (_, false) => Integrity::Converging,
        };
        self.status
    }
}

/// `sqrt(λ_max(P))` of a 2×2 covariance (m); infinite when it is not finite.
pub fn sigma_radius(p: &[[f64; 2]; 2]) -> f64 {
    let (a, b, d) = (p[0][0], p[0][1], p[1][1]);
    let half_tr = 0.5 * (a + d);
    let disc = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    let l = half_tr + disc;
    if l.is_finite() {
        l.max(0.0).sqrt()
    } else {
        f64::INFINITY
    }
}
