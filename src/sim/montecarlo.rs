//! Monte Carlo over simulated flights.
//!
//! Runs are independent: run i uses [`run_seed`]`(seed, i)`, so the summary is the same
//! for a seed whatever the number of threads (rayon's `collect` keeps run order and
//! every statistic is computed from the ordered results).

use crate::error::{Error, Result};
use crate::pmf::backend::{self, BackendKind, DeviceClass};
use crate::report::metrics::nees;
use crate::report::montecarlo::{summarize, Curves, RunProfile, RunResult, Summary};
use crate::sim::flight::{self, run_seed};
use crate::sim::scenario::{Scenario, Terrain};
use rayon::prelude::*;

/// One run: simulate, filter, score.
pub fn run_one(
    scn: &Scenario,
    terrain: &Terrain,
    seed: u64,
    index: u64,
    kind: BackendKind,
    adapter: Option<&str>,
) -> Result<(RunResult, flight::Flight, Vec<crate::pmf::Estimate>)> {
    let clock = std::time::Instant::now();
    let f = flight::simulate(scn, terrain, run_seed(seed, index))?;
    let simulate_s = clock.elapsed().as_secs_f64();
    let be = backend::select(kind, adapter)?;
    let (est, stages) = flight::filter_timed(scn, terrain, &f, be)?;
    let err = |a: &[[f64; 2]]| -> Vec<[f64; 2]> {
        a.iter()
            .zip(&f.truth)
            .map(|(p, t)| [p[0] - t[0], p[1] - t[1]])
            .collect()
    };
    let trn: Vec<[f64; 2]> = est.iter().map(|e| e.moments.mean).collect();
    let last = est
        .last()
        .ok_or_else(|| Error::invalid("flight", "no steps"))?;
    let t = *f.truth.last().expect("non-empty track");
    let e = [last.moments.mean[0] - t[0], last.moments.mean[1] - t[1]];
    let clock = std::time::Instant::now();
    let (pcrb, pcrb_sensor) = (
        flight::bound(scn, terrain, &f),
        flight::sensor_bound(scn, terrain, &f),
    );
    let bounds_s = clock.elapsed().as_secs_f64();
    let r = RunResult {
        trn: err(&trn),
        vision_only: err(&f.vo),
        ins: err(&f.ins),
        final_nees: nees(e, last.moments.cov),
        pcrb,
        pcrb_sensor,
        vo_failures: f.vo_failures,
        flagged_steps: est.iter().filter(|e| e.flags.0 != 0).count(),
        profile: RunProfile {
            simulate_s,
            stages,
            bounds_s,
        },
    };
    Ok((r, f, est))
}

/// Runs `runs` flights of `scn` on `jobs` threads (0 = all cores) on the backend
/// `kind` (`adapter`: a GPU adapter name substring); `progress` is called
/// after each finished run with the number done.
pub fn run_many(
    scn: &Scenario,
    runs: usize,
    seed: u64,
    jobs: usize,
    kind: BackendKind,
    adapter: Option<&str>,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(Summary, Curves, Vec<RunResult>)> {
    let terrain = scn.terrain()?;
    let (times, _) = flight::truth_track(scn, &terrain)?;
    let kind = resolve(kind, adapter)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads(jobs, runs))
        .build()
        .map_err(|e| Error::invalid("--jobs", e.to_string()))?;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<RunResult> = pool.install(|| {
        (0..runs as u64)
            .into_par_iter()
            .map(|i| {
                let r = run_one(scn, &terrain, seed, i, kind, adapter).map(|x| x.0);
                progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                r
            })
            .collect::<Result<Vec<_>>>()
    })?;
    let (summary, curves) = summarize(
        &scn.name,
        seed,
        &format!("{kind:?}").to_lowercase(),
        &times,
        &results,
    );
    Ok((summary, curves, results))
}

/// The worker threads of a Monte Carlo: `jobs` (0 = all cores), at most the core count
/// and the number of runs. Threads beyond the cores only take turns on them (each with
/// its own grids and scratch, so they cost memory and cache), and a thread without a run
/// does nothing.
pub fn threads(jobs: usize, runs: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let want = if jobs == 0 { cores } else { jobs };
    want.min(cores).min(runs.max(1))
}

/// Resolves `auto` once (printing its one warning line when it falls back to the CPU),
/// so that the runs do not each print it.
pub fn resolve(kind: BackendKind, adapter: Option<&str>) -> Result<BackendKind> {
    if kind != BackendKind::Auto {
        return Ok(kind);
    }
    Ok(match backend::select(BackendKind::Auto, adapter)?.kind() {
        DeviceClass::Cpu => BackendKind::Cpu,
        _ => BackendKind::Gpu,
    })
}
