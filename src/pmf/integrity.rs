//! Integrity: whether a fix may be used, from the filter's own statistics.
//!
//! [`IntegrityMonitor::observe`] is fed every [`Estimate`] in order and returns one
//! [`Integrity`] per estimate. The statistic is each update's **smallest normalised
//! residual** `d_t = min(−2 ℓ_max, D_CLIP)` ([`Estimate::innovation`]: `r²/S` of the
//! best cell with mass, clipped at 9, a 3σ residual). When the truth's cell carries
//! mass, `d_t ≤ r_true²/S ~ χ²₁`, whatever the posterior's spread: a test on it cannot
//! fire more often than the same test on χ²₁ draws. The rule (first that applies):
//!
//! - **Lost**: the step re-acquired ([`Flags::REACQUIRED`]); or at least
//!   `lost_large_innovations` of the last `window` updates had a large innovation
//!   ([`Flags::LARGE_INNOVATION`], 5σ); or the mean of `d_t` over the last
//!   `nis_window` updates exceeds `nis_limit` (a track that fits every reading a
//!   little badly: the wrong-track lock). With the defaults (20 updates, limit 2.2) the
//!   last test's false-alarm rate is at most 1e-3 per step on a consistent filter (the
//!   99.9 % point of the mean of 20 clipped χ²₁ draws is 2.18; see the tests).
//! - **Re-acquiring**: after a lost status, until the converged test below has held
//!   for `hold` consecutive estimates.
//! - **Converged**: the horizontal 1σ radius `sqrt(λ_max(P))` is at most
//!   `converged_sigma_m`; no large innovation in the last `hold` updates; the MAP cell
//!   within `mode_sigmas` (Mahalanobis, with P) of the mean (a MAP far from the mean
//!   means the mass is split between separated modes: the moments describe neither);
//!   all for `hold` consecutive estimates.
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
    /// Updates the mean normalised residual is taken over. Default 20.
    pub nis_window: usize,
    /// Mean normalised residual above which the fix is lost. Default 2.2.
    pub nis_limit: f64,
    /// Largest Mahalanobis distance of the MAP cell from the mean of a converged fix.
    /// Default 2.
    pub mode_sigmas: f64,
}

impl Default for IntegrityOptions {
    fn default() -> Self {
        IntegrityOptions {
            converged_sigma_m: 50.0,
            hold: 5,
            window: 10,
            lost_large_innovations: 3,
            nis_window: 20,
            nis_limit: 2.2,
            mode_sigmas: 2.0,
        }
    }
}

/// Each update's normalised residual is clipped here (a 3σ residual) before it is
/// averaged: one outlier then moves the mean of 20 by 0.45 at most.
pub const D_CLIP: f64 = 9.0;

/// Feeds on estimates, one status each (module docs).
#[derive(Debug, Clone)]
pub struct IntegrityMonitor {
    opts: IntegrityOptions,
    /// Large-innovation flags of the last `window` updates, newest last.
    recent: std::collections::VecDeque<bool>,
    /// Clipped normalised residuals of the last `nis_window` updates, newest last.
    residuals: std::collections::VecDeque<f64>,
    /// Consecutive estimates the converged test has held.
    good: usize,
    status: Integrity,
}

impl IntegrityMonitor {
    pub fn new(opts: IntegrityOptions) -> IntegrityMonitor {
        IntegrityMonitor {
            opts,
            recent: Default::default(),
            residuals: Default::default(),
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
            self.remember(est);
        }
        if self.lost(est) {
            self.good = 0;
            self.status = Integrity::Lost;
            return self.status;
        }
        let recent_clean = self.recent.iter().rev().take(self.opts.hold).all(|b| !*b);
        let unimodal = mode_distance(est) <= self.opts.mode_sigmas;
        if sigma_radius(&est.moments.cov) <= self.opts.converged_sigma_m && recent_clean && unimodal
        {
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

    /// Adds an update's flags and normalised residual to the windows.
    fn remember(&mut self, est: &Estimate) {
        self.recent
            .push_back(est.flags.contains(Flags::LARGE_INNOVATION));
        while self.recent.len() > self.opts.window.max(1) {
            self.recent.pop_front();
        }
        if let Some(d) = est.innovation {
            self.residuals.push_back(d.clamp(0.0, D_CLIP));
            while self.residuals.len() > self.opts.nis_window.max(1) {
                self.residuals.pop_front();
            }
        }
    }

    /// The lost test of the module docs.
    fn lost(&self, est: &Estimate) -> bool {
        let large = self.recent.iter().filter(|b| **b).count();
        let full = self.residuals.len() >= self.opts.nis_window.max(1);
        let mean = self.residuals.iter().sum::<f64>() / self.residuals.len().max(1) as f64;
        est.flags.contains(Flags::REACQUIRED)
            || large >= self.opts.lost_large_innovations.max(1)
            || (full && mean > self.opts.nis_limit)
    }
}

/// Mahalanobis distance of the MAP cell from the mean under the covariance (0 when
/// the covariance is singular).
#[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(det > 0)`: also true for NaN
pub fn mode_distance(est: &Estimate) -> f64 {
    let m = &est.moments;
    let d = [m.mode[0] - m.mean[0], m.mode[1] - m.mean[1]];
    let (a, b, c) = (m.cov[0][0], m.cov[0][1], m.cov[1][1]);
    let det = a * c - b * b;
    if !(det > 0.0) {
        return 0.0;
    }
    ((c * d[0] * d[0] - 2.0 * b * d[0] * d[1] + a * d[1] * d[1]) / det).sqrt()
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pmf::backend::Moments;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    fn est(sigma: f64, d: f64, mode_off: f64) -> Estimate {
        Estimate {
            t: 0.0,
            moments: Moments {
                mean: [0.0, 0.0],
                cov: [[sigma * sigma, 0.0], [0.0, sigma * sigma]],
                mode: [mode_off * sigma, 0.0],
                border_mass: 0.0,
                mass: 1.0,
            },
            log_evidence: Some(-3.0),
            cells: 100,
            flags: Flags::default(),
            innovation: Some(d),
            offset: None,
        }
    }

    #[test]
    fn false_alarm_rate_of_the_residual_test_is_below_1e_3() {
        // A consistent converged filter: d_t ~ χ²₁ (the bound the module docs state).
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut m = IntegrityMonitor::new(IntegrityOptions::default());
        let (mut lost, n) = (0usize, 200_000usize);
        for _ in 0..n {
            let z: f64 = StandardNormal.sample(&mut rng);
            if m.observe(&est(10.0, z * z, 0.0)) == Integrity::Lost {
                lost += 1;
            }
        }
        let rate = lost as f64 / n as f64;
        eprintln!("INTEGRITY false-alarm rate on χ²₁ residuals: {rate:.2e}");
        assert!(rate < 1e-3, "{rate}");
        assert!(m.status() != Integrity::Converging);
    }

    #[test]
    fn a_track_that_fits_every_reading_badly_is_lost() {
        // 2σ residuals every update (none a 5σ large innovation), small covariance: the
        // wrong-track lock. Lost once the window is full.
        let mut m = IntegrityMonitor::new(IntegrityOptions::default());
        let s: Vec<Integrity> = (0..30).map(|_| m.observe(&est(5.0, 4.0, 0.0))).collect();
        assert_eq!(s[4], Integrity::Converged);
        assert_eq!(s[19], Integrity::Lost);
        assert!(s[20..].iter().all(|&x| x == Integrity::Lost));
    }

    #[test]
    fn split_mass_is_not_converged() {
        let mut m = IntegrityMonitor::new(IntegrityOptions::default());
        let s: Vec<Integrity> = (0..10).map(|_| m.observe(&est(5.0, 1.0, 3.0))).collect();
        assert!(s.iter().all(|&x| x == Integrity::Converging));
        let s: Vec<Integrity> = (0..10).map(|_| m.observe(&est(5.0, 1.0, 0.5))).collect();
        assert_eq!(s[9], Integrity::Converged);
    }
}
