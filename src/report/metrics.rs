//! Navigation error metrics.
//!
//! All errors are horizontal, map frame, metres. For a set of runs with radial error
//! `r_{k,t} = ‖x̂_{k,t} − x_{k,t}‖`:
//! - `rms_m = √(mean over runs k and steps t ≥ t_skip of r²)`;
//! - `cep_m` = median terminal radial error (circular error probable, 50 %);
//! - `r95_m` = 95th percentile of the terminal radial error;
//! - `terminal_mean_m` = mean terminal error vector [east, north] (its size against
//!   the CEP tells a biased filter from an unbiased one);
//! - `divergence_rate` = share of runs whose terminal error exceeds a threshold
//!   (5 × the TRN CEP in the Monte Carlo summary).
//!
//! Percentiles interpolate linearly between order statistics (the "type 7" rule).
//! For a circular Gaussian RMS/CEP ≈ 1.2; much larger ratios mean heavy tails.

use serde::Serialize;

/// Summary statistics of one method over a Monte Carlo.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodMetrics {
    pub rms_m: f64,
    pub cep_m: f64,
    pub r95_m: f64,
    pub terminal_mean_m: [f64; 2],
    pub divergence_rate: f64,
    /// Runs that entered the statistics.
    pub runs: usize,
}

/// The `q`-quantile (`q` clamped to [0, 1]) of `v` by linear interpolation between
/// order statistics (the "type 7" rule); NaN for empty input.
///
/// NaN policy: NaNs are kept. The values are sorted by [`f64::total_cmp`] (a positive
/// NaN after +∞, a negative one before −∞), so a NaN poisons every quantile whose
/// interpolation touches it instead of being silently dropped. [`finite_quantile`]
/// leaves NaNs and infinities out instead.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let h = (s.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = h.ceil() as usize;
    s[lo] + (h - lo as f64) * (s[hi] - s[lo])
}

/// [`quantile`] of the finite values of `v`: NaNs and infinities are left out; NaN
/// when none is left.
pub fn finite_quantile(v: &[f64], q: f64) -> f64 {
    let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    quantile(&finite, q)
}

/// The median of `v`: [`quantile`] at 0.5, with its NaN policy (NaN when empty).
pub fn median(v: &[f64]) -> f64 {
    quantile(v, 0.5)
}

/// Metrics of one method. `errors[k][t]` is run k's error vector at step t, `times`
/// the step times (s), steps with `t < skip_s` excluded from the RMS, and runs whose
/// terminal radial error exceeds `divergence_threshold_m` counted as diverged.
pub fn method_metrics(
    errors: &[Vec<[f64; 2]>],
    times: &[f64],
    skip_s: f64,
    divergence_threshold_m: f64,
) -> MethodMetrics {
    let (mut ss, mut n) = (0.0, 0usize);
    let mut terminal = Vec::with_capacity(errors.len());
    let mut mean = [0.0; 2];
    for run in errors {
        for (e, &t) in run.iter().zip(times) {
            if t >= skip_s {
                ss += e[0] * e[0] + e[1] * e[1];
                n += 1;
            }
        }
        if let Some(e) = run.last() {
            terminal.push(e[0].hypot(e[1]));
            mean[0] += e[0];
            mean[1] += e[1];
        }
    }
    let k = terminal.len().max(1) as f64;
    MethodMetrics {
        rms_m: if n > 0 {
            (ss / n as f64).sqrt()
        } else {
            f64::NAN
        },
        cep_m: quantile(&terminal, 0.5),
        r95_m: quantile(&terminal, 0.95),
        terminal_mean_m: [mean[0] / k, mean[1] / k],
        divergence_rate: terminal
            .iter()
            .filter(|&&r| r > divergence_threshold_m)
            .count() as f64
            / k,
        runs: terminal.len(),
    }
}

/// Per-step radial RMS over runs: `√(mean_k r_{k,t}²)` for each t.
pub fn rms_curve(errors: &[Vec<[f64; 2]>]) -> Vec<f64> {
    let steps = errors.iter().map(|r| r.len()).min().unwrap_or(0);
    (0..steps)
        .map(|t| {
            let s: f64 = errors
                .iter()
                .map(|r| r[t][0].powi(2) + r[t][1].powi(2))
                .sum();
            (s / errors.len() as f64).sqrt()
        })
        .collect()
}

/// Normalised estimation error squared `eᵀ P⁻¹ e` for a 2-D error and covariance;
/// NaN when P is not positive definite.
pub fn nees(e: [f64; 2], p: [[f64; 2]; 2]) -> f64 {
    let det = p[0][0] * p[1][1] - p[0][1] * p[1][0];
    if !(det > 0.0 && p[0][0] > 0.0) {
        return f64::NAN;
    }
    (p[1][1] * e[0] * e[0] - 2.0 * p[0][1] * e[0] * e[1] + p[0][0] * e[1] * e[1]) / det
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_and_metrics() {
        assert_eq!(quantile(&[3.0, 1.0, 2.0], 0.5), 2.0);
        assert_eq!(quantile(&[1.0, 2.0], 0.5), 1.5);
        assert!(
            (quantile(&(0..=100).map(f64::from).collect::<Vec<_>>(), 0.95) - 95.0).abs() < 1e-12
        );
        assert!(quantile(&[1.0, f64::NAN], 1.0).is_nan());
        assert_eq!(
            finite_quantile(&[1.0, f64::NAN, 3.0, f64::INFINITY], 0.5),
            2.0
        );
        assert!(finite_quantile(&[f64::NAN], 0.5).is_nan());
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        let errs = vec![vec![[0.0, 0.0], [3.0, 4.0]], vec![[0.0, 0.0], [0.0, -1.0]]];
        let m = method_metrics(&errs, &[0.0, 20.0], 10.0, 4.0);
        assert!((m.rms_m - (26.0f64 / 2.0).sqrt()).abs() < 1e-12);
        assert_eq!(m.cep_m, 3.0);
        assert_eq!(m.terminal_mean_m, [1.5, 1.5]);
        assert_eq!(m.divergence_rate, 0.5);
        assert_eq!(rms_curve(&errs)[1], (26.0f64 / 2.0).sqrt());
        assert!((nees([1.0, 0.0], [[4.0, 0.0], [0.0, 1.0]]) - 0.25).abs() < 1e-12);
    }
}
