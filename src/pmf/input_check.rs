//! Whether a sensor log, a DEM and a filter file belong together: the checks behind
//! `vtrn replay`'s warnings. Nothing here refuses input (a log that fits badly is
//! still a valid log); each check returns what it found, and [`warnings`] words it.
//!
//! - [`UpdateTally`]: how many of the log's altimeter readings the filter used, skipped
//!   (no terrain under the density: [`Flags::UPDATE_SKIPPED`]) or could not explain
//!   within 5σ anywhere on its grid ([`Flags::LARGE_INNOVATION`]).
//! - [`readings_fit`]: where on the DEM the log's first readings fit. The dead-reckoned
//!   track of the first [`FIT_READINGS`] readings, `p_k = Σ_{j≤k} (dx_j, dy_j)` (the
//!   first row's shift is not applied, as in the filter), is laid on the map at an
//!   offset `o` and scored by the RMS of `y_k − h(o + p_k)` (y the measured terrain
//!   height, h the DEM's bilinear height, m). Searched within ±3σ of the prior on a
//!   grid of at most 61 × 61 offsets, and over the whole map on at most 300 × 300.
//! - [`step_checks`]: the log's time steps against the filter's per-row model
//!   (`[noise] odometry_sigma` is per row, so unequal steps get unequal noise in time),
//!   and a model with no process noise at all.

use crate::pmf::config::{NoiseConfig, Prior};
use crate::pmf::filter::{Estimate, Flags};
use crate::sensor_log::LogRow;
use crate::terrain::Dem;

/// Readings of the log's start that [`readings_fit`] lays on the map.
pub const FIT_READINGS: usize = 20;

/// How the filter used the log's altimeter readings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UpdateTally {
    /// Rows with an altimeter reading.
    pub readings: usize,
    /// Readings whose update was skipped: no cell with mass had a terrain height.
    pub skipped: usize,
    /// Readings no cell explained within 5σ (flagged `large_innovation`) whose update
    /// was not skipped.
    pub unexplained: usize,
    /// Of those, the ones that made the filter re-acquire.
    pub reacquired: usize,
}

impl UpdateTally {
    /// Counts the flags of `est` (one estimate per log row).
    pub fn of(est: &[Estimate]) -> UpdateTally {
        let mut t = UpdateTally::default();
        for e in est {
            if e.flags.contains(Flags::NO_MEASUREMENT) {
                continue;
            }
            t.readings += 1;
            let skipped = e.flags.contains(Flags::UPDATE_SKIPPED);
            t.skipped += usize::from(skipped);
            t.unexplained += usize::from(!skipped && e.flags.contains(Flags::LARGE_INNOVATION));
            t.reacquired += usize::from(e.flags.contains(Flags::REACQUIRED));
        }
        t
    }

    /// Readings that did not inform the estimate as a matching map would: skipped or
    /// unexplained (each counted once).
    pub fn not_used(&self) -> usize {
        self.skipped + self.unexplained
    }

    /// One line for the summary: `updates: 121 readings, 0 skipped (…), 3 beyond 5σ …`.
    pub fn summary(&self) -> String {
        format!(
            "updates: {} altimeter readings, {} skipped (no terrain height under the density), {} others beyond 5σ of every cell ({} re-acquisitions)",
            self.readings, self.skipped, self.unexplained, self.reacquired
        )
    }
}

/// Where the log's first readings fit the DEM (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReadingsFit {
    /// Readings used.
    pub readings: usize,
    /// The best start position within ±3σ of the prior mean (m, map frame), and its RMS
    /// residual (m).
    pub near_prior: [f64; 2],
    pub rms_near_prior_m: f64,
    /// The best start position found over the whole map, and its RMS residual (m).
    pub best: [f64; 2],
    pub rms_best_m: f64,
}

impl ReadingsFit {
    /// Distance from the prior mean to [`ReadingsFit::best`] (m).
    pub fn distance_m(&self, prior: &Prior) -> f64 {
        (self.best[0] - prior.mean[0]).hypot(self.best[1] - prior.mean[1])
    }
}

/// The dead-reckoned offsets and measured terrain heights of the first
/// [`FIT_READINGS`] readings.
fn first_readings(rows: &[LogRow], bias: f64) -> Vec<([f64; 2], f64)> {
    let mut p = [0.0, 0.0];
    let mut out = Vec::new();
    for (k, r) in rows.iter().enumerate() {
        if k > 0 {
            p = [p[0] + r.dx, p[1] + r.dy];
        }
        if let Some(h) = r.terrain_height(bias) {
            out.push((p, h));
            if out.len() == FIT_READINGS {
                break;
            }
        }
    }
    out
}

/// RMS of the residuals of `track` started at `o`; infinite when a point is off the
/// map or on a void.
fn rms_at(dem: &Dem, track: &[([f64; 2], f64)], o: [f64; 2]) -> f64 {
    let mut s = 0.0;
    for (p, h) in track {
        let d = h - dem.height_at(o[0] + p[0], o[1] + p[1]);
        if !d.is_finite() {
            return f64::INFINITY;
        }
        s += d * d;
    }
    (s / track.len() as f64).sqrt()
}

/// The best offset over `n × n` offsets spaced `step` around `c`.
fn search(
    dem: &Dem,
    track: &[([f64; 2], f64)],
    c: [f64; 2],
    step: [f64; 2],
    n: usize,
) -> ([f64; 2], f64) {
    let half = (n / 2) as f64;
    let mut best = (c, f64::INFINITY);
    for i in 0..n {
        for j in 0..n {
            let o = [
                c[0] + (i as f64 - half) * step[0],
                c[1] + (j as f64 - half) * step[1],
            ];
            let r = rms_at(dem, track, o);
            if r < best.1 {
                best = (o, r);
            }
        }
    }
    best
}

/// Where the first [`FIT_READINGS`] readings of `rows` fit `dem` (altimeter bias
/// `bias`, m), near the prior and over the whole map; `None` when the log has fewer
/// than 3 readings.
pub fn readings_fit(dem: &Dem, rows: &[LogRow], bias: f64, prior: &Prior) -> Option<ReadingsFit> {
    let track = first_readings(rows, bias);
    if track.len() < 3 {
        return None;
    }
    let local = prior.sigma.map(|s| 6.0 * s / 60.0);
    let (near, rms_near) = search(dem, &track, prior.mean, local, 61);
    let (xa, xb, ya, yb) = dem.map_extent();
    let global = [(xb - xa) / 299.0, (yb - ya) / 299.0];
    let (best, rms_best) = search(dem, &track, [0.5 * (xa + xb), 0.5 * (ya + yb)], global, 300);
    let (best, rms_best) = if rms_near <= rms_best {
        (near, rms_near)
    } else {
        (best, rms_best)
    };
    Some(ReadingsFit {
        readings: track.len(),
        near_prior: near,
        rms_near_prior_m: rms_near,
        best,
        rms_best_m: rms_best,
    })
}

/// The log's steps against the filter's per-row model: a warning when the time step
/// varies by more than a factor of 2 about its median, and when there is no process
/// noise at all (`odometry_sigma` 0 and no `q` in the log).
pub fn step_checks(rows: &[LogRow], noise: &NoiseConfig) -> Vec<String> {
    let mut out = Vec::new();
    let mut dts: Vec<f64> = rows.windows(2).map(|w| w[1].t - w[0].t).collect();
    if !dts.is_empty() {
        dts.sort_by(f64::total_cmp);
        let (lo, hi, med) = (dts[0], dts[dts.len() - 1], dts[dts.len() / 2]);
        if hi > 2.0 * med || lo < 0.5 * med {
            out.push(format!(
                "the log's time step varies from {lo:.3} s to {hi:.3} s (median {med:.3} s), but [noise] odometry_sigma and the log's q are per row: the filter treats every row as one equal step"
            ));
        }
    }
    let no_q = rows
        .iter()
        .all(|r| r.q.is_none_or(|q| q[0][0] == 0.0 && q[1][1] == 0.0));
    if noise.odometry_sigma == 0.0 && no_q && rows.len() > 1 {
        out.push(
            "no process noise: [noise] odometry_sigma is 0 and the log has no q_xx,q_xy,q_yy, so the density cannot spread to follow the odometry's errors".into(),
        );
    }
    out
}

/// The warnings of a replay about its readings: most of them not used, and the prior
/// far from where they fit (or no fit anywhere on the DEM); [`step_checks`] has the
/// steps'. `sigma` is the measurement σ (m); "fit" is an RMS residual of at most 4σ.
pub fn warnings(
    tally: &UpdateTally,
    fit: Option<&ReadingsFit>,
    prior: &Prior,
    sigma: f64,
) -> Vec<String> {
    let mut out = Vec::new();
    if tally.readings > 0 && 2 * tally.not_used() > tally.readings {
        out.push(format!(
            "{} of {} altimeter updates were skipped or beyond 5σ of the map ({} skipped, {} beyond 5σ): do the log, the DEM and the filter file belong together?",
            tally.not_used(),
            tally.readings,
            tally.skipped,
            tally.unexplained
        ));
    }
    let Some(f) = fit else { return out };
    let fits = 4.0 * sigma;
    if f.rms_near_prior_m > fits {
        let where_ = if f.rms_best_m <= fits {
            format!(
                "the best fit of a coarse search of the whole DEM is {:.1} km away, at ({:.0}, {:.0}) m (RMS {:.1} m)",
                f.distance_m(prior) / 1000.0,
                f.best[0],
                f.best[1],
                f.rms_best_m
            )
        } else {
            format!(
                "a coarse search of the whole DEM finds no fit within {fits:.0} m RMS (best {:.1} m, {:.1} km from the prior): is it the log's DEM?",
                f.rms_best_m,
                f.distance_m(prior) / 1000.0
            )
        };
        out.push(format!(
            "the log's first {} altimeter readings differ from the DEM by {:.1} m RMS or more within 3σ of the prior ({:.0}, {:.0}) m; {where_}",
            f.readings, f.rms_near_prior_m, prior.mean[0], prior.mean[1]
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(k: usize, t: f64) -> LogRow {
        LogRow {
            line: k + 2,
            t,
            dx: 0.0,
            dy: 30.0,
            alt: 3000.0,
            agl: Some(1500.0),
            truth: None,
            q: None,
        }
    }

    #[test]
    fn unused_updates_and_a_far_prior_are_warned_about() {
        let prior = Prior {
            mean: [0.0, 0.0],
            sigma: [100.0, 100.0],
        };
        let most = UpdateTally {
            readings: 10,
            skipped: 4,
            unexplained: 2,
            reacquired: 2,
        };
        let w = warnings(&most, None, &prior, 5.0);
        assert_eq!(w.len(), 1);
        assert!(w[0].starts_with("6 of 10 altimeter updates"), "{w:?}");
        let half = UpdateTally {
            unexplained: 1,
            ..most
        };
        assert!(warnings(&half, None, &prior, 5.0).is_empty());
        let far = ReadingsFit {
            readings: 20,
            near_prior: [0.0, 0.0],
            rms_near_prior_m: 80.0,
            best: [3000.0, 4000.0],
            rms_best_m: 6.0,
        };
        let w = warnings(&UpdateTally::default(), Some(&far), &prior, 5.0);
        assert!(w[0].contains("5.0 km away, at (3000, 4000) m"), "{w:?}");
        let near = ReadingsFit {
            rms_near_prior_m: 19.0,
            ..far
        };
        assert!(warnings(&UpdateTally::default(), Some(&near), &prior, 5.0).is_empty());
    }

    #[test]
    fn uneven_steps_and_no_process_noise() {
        let even: Vec<LogRow> = (0..10).map(|k| row(k, k as f64)).collect();
        let mut noise = NoiseConfig::default();
        assert!(step_checks(&even, &noise).is_empty());
        let uneven: Vec<LogRow> = (0..10).map(|k| row(k, (k * k) as f64)).collect();
        let w = step_checks(&uneven, &noise);
        assert!(
            w.len() == 1 && w[0].contains("time step varies from 1.000 s to 17.000 s"),
            "{w:?}"
        );
        noise.odometry_sigma = 0.0;
        let w = step_checks(&even, &noise);
        assert!(
            w.len() == 1 && w[0].starts_with("no process noise"),
            "{w:?}"
        );
    }
}
