//! Altimetry faults and integrity over a scenario's Monte Carlo (CPU backend): one CSV
//! row per call with the run's accuracy and the integrity monitor's figures.
//!
//! `cargo run --release --example faults_study -- SCENARIO [--runs N] [--seed S]
//!  [--label L] [--nominal] [--no-faults] [--header]`
//!
//! - `--nominal`: the filter's `[filter.altimeter]` reset to its default (today's
//!   filter: no offset state, Gaussian likelihood) on the same (faulty) flights.
//! - `--no-faults`: the scenario's `[faults]` removed (the fault-free flights).
//!
//! Columns: `rms_m` (radial RMS over runs and steps after 10 s), `cep_m` and `r95_m`
//! (median and 95 % of the final radial error), `nees_mean`, `nees_median` (final
//! NEES), `diverged` (runs ending more than 60 m off), then the integrity monitor
//! ([`vtrn::pmf::integrity`], default options) per step: `availability` (share of
//! steps flagged converged), `integrity_risk` (share of the converged steps whose truth
//! lies outside the 99 % ellipse, NEES > 9.21), `lost_share_far` (share of the steps
//! more than 60 m off that are flagged lost), `unconverged_share_far` (… not flagged
//! converged), `far_steps`, and the offset's final error and σ when it is estimated.

use rayon::prelude::*;
use std::path::Path;
use vtrn::pmf::backend::BackendKind;
use vtrn::pmf::integrity::{Integrity, IntegrityMonitor, IntegrityOptions};
use vtrn::sim::faults::FaultsConfig;
use vtrn::sim::montecarlo::run_one;
use vtrn::sim::scenario::Scenario;

/// Radial error above which a step (or a run's end) counts as diverged (m).
const FAR_M: f64 = 60.0;
/// χ²₂ 99 % point: a truth outside the 99 % ellipse.
const CHI2_99: f64 = 9.21;

#[derive(Default, Clone, Copy)]
struct Tally {
    sq: f64,
    n_sq: usize,
    steps: usize,
    converged: usize,
    risk: usize,
    far: usize,
    far_lost: usize,
    far_unconverged: usize,
    diverged: usize,
    off_err: f64,
    off_sigma: f64,
    off_n: usize,
}

fn nees(e: [f64; 2], p: [[f64; 2]; 2]) -> f64 {
    let det = p[0][0] * p[1][1] - p[0][1] * p[1][0];
    if det <= 0.0 {
        return f64::INFINITY;
    }
    (p[1][1] * e[0] * e[0] - 2.0 * p[0][1] * e[0] * e[1] + p[0][0] * e[1] * e[1]) / det
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() -> vtrn::error::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let get = |k: &str| {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1))
    };
    let has = |k: &str| args.iter().any(|a| a == k);
    let path = args
        .first()
        .map(String::as_str)
        .unwrap_or("scenarios/paper-rough-faults.toml");
    let runs: u64 = get("--runs").and_then(|v| v.parse().ok()).unwrap_or(100);
    let seed: u64 = get("--seed").and_then(|v| v.parse().ok()).unwrap_or(1);
    let label = get("--label").cloned().unwrap_or_else(|| "run".into());
    let mut scn = Scenario::load(Path::new(path))?;
    if has("--nominal") {
        scn.filter.altimeter = Default::default();
    }
    if has("--no-faults") {
        scn.faults = FaultsConfig::default();
    }
    let truth_offset = |t: f64| scn.faults.offset_m + scn.faults.offset_drift_mps * t;
    let terrain = scn.terrain()?;
    let clock = std::time::Instant::now();
    let per_run: Vec<(Tally, f64, f64)> = (0..runs)
        .into_par_iter()
        .map(|i| -> vtrn::error::Result<(Tally, f64, f64)> {
            let out = run_one(&scn, &terrain, seed, i, BackendKind::Cpu, None)?;
            let mut t = Tally::default();
            let mut mon = IntegrityMonitor::new(IntegrityOptions::default());
            for (e, tr) in out.estimates.iter().zip(&out.flight.truth) {
                let err = [e.moments.mean[0] - tr[0], e.moments.mean[1] - tr[1]];
                let r = err[0].hypot(err[1]);
                if e.t >= 10.0 {
                    t.sq += r * r;
                    t.n_sq += 1;
                }
                let s = mon.observe(e);
                t.steps += 1;
                if s == Integrity::Converged {
                    t.converged += 1;
                    t.risk += (nees(err, e.moments.cov) > CHI2_99) as usize;
                }
                if r > FAR_M {
                    t.far += 1;
                    t.far_lost += (s == Integrity::Lost) as usize;
                    t.far_unconverged += (s != Integrity::Converged) as usize;
                }
            }
            let last = out.estimates.last().expect("steps");
            let tr = out.flight.truth.last().expect("truth");
            let err = [last.moments.mean[0] - tr[0], last.moments.mean[1] - tr[1]];
            let r = err[0].hypot(err[1]);
            t.diverged = (r > FAR_M) as usize;
            if let Some(o) = last.offset {
                t.off_err = (o.mean_m - truth_offset(last.t)).abs();
                t.off_sigma = o.sigma_m;
                t.off_n = 1;
            }
            Ok((t, r, nees(err, last.moments.cov)))
        })
        .collect::<vtrn::error::Result<_>>()?;
    let mut sum = Tally::default();
    for (t, _, _) in &per_run {
        sum.sq += t.sq;
        sum.n_sq += t.n_sq;
        sum.steps += t.steps;
        sum.converged += t.converged;
        sum.risk += t.risk;
        sum.far += t.far;
        sum.far_lost += t.far_lost;
        sum.far_unconverged += t.far_unconverged;
        sum.diverged += t.diverged;
        sum.off_err += t.off_err;
        sum.off_sigma += t.off_sigma;
        sum.off_n += t.off_n;
    }
    let mut fin: Vec<f64> = per_run.iter().map(|p| p.1).collect();
    let mut ne: Vec<f64> = per_run
        .iter()
        .map(|p| p.2)
        .filter(|v| v.is_finite())
        .collect();
    let nees_mean = ne.iter().sum::<f64>() / ne.len().max(1) as f64;
    let share = |a: usize, b: usize| {
        if b == 0 {
            f64::NAN
        } else {
            a as f64 / b as f64
        }
    };
    let off = |v: f64| {
        if sum.off_n == 0 {
            String::new()
        } else {
            format!("{:.3}", v / sum.off_n as f64)
        }
    };
    if has("--header") {
        println!("scenario,variant,runs,seed,rms_m,cep_m,r95_m,nees_mean,nees_median,diverged,availability,integrity_risk,lost_share_far,unconverged_share_far,far_steps,offset_abs_err_m,offset_sigma_m,wall_s");
    }
    println!(
        "{},{label},{runs},{seed},{:.3},{:.3},{:.3},{:.3},{:.3},{},{:.4},{:.4},{:.4},{:.4},{},{},{},{:.1}",
        scn.name,
        (sum.sq / sum.n_sq.max(1) as f64).sqrt(),
        quantile(&mut fin, 0.5),
        quantile(&mut fin, 0.95),
        nees_mean,
        quantile(&mut ne, 0.5),
        sum.diverged,
        share(sum.converged, sum.steps),
        share(sum.risk, sum.converged),
        share(sum.far_lost, sum.far),
        share(sum.far_unconverged, sum.far),
        sum.far,
        off(sum.off_err),
        off(sum.off_sigma),
        clock.elapsed().as_secs_f64()
    );
    Ok(())
}
