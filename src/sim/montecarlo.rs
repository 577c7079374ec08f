//! Monte Carlo over simulated flights.
//!
//! Runs are independent: run i uses [`run_seed`]`(seed, i)`, so the summary is the same
//! for a seed whatever the number of threads (rayon's `collect` keeps run order and
//! every statistic is computed from the ordered results).

use crate::error::{Error, Result};
use crate::pmf::backend::gpu::{GpuBatch, GpuContext};
use crate::pmf::backend::{self, Backend, BackendKind, DeviceClass};
use crate::pmf::Estimate;
use crate::report::metrics::nees;
use crate::report::montecarlo::{summarize, Curves, RunProfile, RunResult, Summary};
use crate::sim::flight::{self, run_seed};
use crate::sim::nav_flight;
use crate::sim::plan::FlightPlan;
use crate::sim::scenario::{Scenario, Terrain};
use rayon::prelude::*;

/// One run's score, the flight it simulated and the filter's estimates along it.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The run's errors, bounds and profile.
    pub result: RunResult,
    /// The simulated flight (truth, sensors, baselines).
    pub flight: flight::Flight,
    /// The TRN filter's estimate at every step.
    pub estimates: Vec<Estimate>,
}

/// One run: simulate, filter, score.
pub fn run_one(
    scn: &Scenario,
    terrain: &Terrain,
    seed: u64,
    index: u64,
    kind: BackendKind,
    adapter: Option<&str>,
) -> Result<RunOutput> {
    run_planned(&FlightPlan::new(scn, terrain)?, seed, index, || {
        backend::select(kind, adapter).map(|chosen| chosen.backend)
    })
}

/// Run `index` of a Monte Carlo with seed `seed` over a resolved scenario, on the
/// backend `make` returns. A point-model flight is simulated first, then filtered on
/// the backend, made after the flight and dropped before the bounds are computed (so
/// that a batched GPU backend is held only while it is stepped); a rendered flight is
/// flown by the navigator ([`nav_flight::fly`]), which steps the filter frame by frame
/// and so holds the backend for the whole flight. `simulate_s` is the flight's time
/// outside the filter stages.
pub fn run_planned<B: Backend>(
    plan: &FlightPlan,
    seed: u64,
    index: u64,
    make: impl FnOnce() -> Result<B>,
) -> Result<RunOutput> {
    let (scn, terrain) = (plan.scn, plan.terrain);
    let clock = std::time::Instant::now();
    let (flight, estimates, stages, simulate_s) = match plan.render {
        None => {
            let flight = flight::simulate_points(plan, run_seed(seed, index))?;
            let simulate_s = clock.elapsed().as_secs_f64();
            let (estimates, stages) = flight::filter_timed(scn, terrain, &flight, make()?)?;
            (flight, estimates, stages, simulate_s)
        }
        Some(_) => {
            let n = nav_flight::fly(plan, run_seed(seed, index), make()?)?;
            let s = &n.stages;
            let filter_s = s.predict_s + s.update_s + s.estimate_s + s.regrid_s + s.fused_s;
            let simulate_s = (clock.elapsed().as_secs_f64() - filter_s).max(0.0);
            (n.flight, n.estimates, n.stages, simulate_s)
        }
    };
    score(plan, flight, estimates, stages, simulate_s)
}

/// Scores a flown run: the errors of the three solutions, the bounds, the profile.
fn score(
    plan: &FlightPlan,
    flight: flight::Flight,
    estimates: Vec<Estimate>,
    stages: crate::pmf::filter::StageTimes,
    simulate_s: f64,
) -> Result<RunOutput> {
    let (scn, terrain) = (plan.scn, plan.terrain);
    let errors = |track: &[[f64; 2]]| -> Vec<[f64; 2]> {
        track
            .iter()
            .zip(&flight.truth)
            .map(|(p, t)| [p[0] - t[0], p[1] - t[1]])
            .collect()
    };
    let trn: Vec<[f64; 2]> = estimates.iter().map(|e| e.moments.mean).collect();
    let last = estimates
        .last()
        .ok_or_else(|| Error::invalid("flight", "no steps"))?;
    let final_truth = *flight.truth.last().expect("non-empty track");
    let final_error = [
        last.moments.mean[0] - final_truth[0],
        last.moments.mean[1] - final_truth[1],
    ];
    let clock = std::time::Instant::now();
    let (pcrb, pcrb_sensor) = (
        flight::bound(scn, terrain, &flight),
        flight::sensor_bound(scn, terrain, &flight),
    );
    let bounds_s = clock.elapsed().as_secs_f64();
    let result = RunResult {
        trn: errors(&trn),
        vision_only: errors(&flight.vo),
        ins: errors(&flight.ins),
        final_nees: nees(final_error, last.moments.cov),
        pcrb,
        pcrb_sensor,
        vo_failures: flight.vo_failures,
        flagged_steps: estimates.iter().filter(|e| e.flags.0 != 0).count(),
        profile: RunProfile {
            simulate_s,
            stages,
            bounds_s,
        },
    };
    Ok(RunOutput {
        result,
        flight,
        estimates,
    })
}

/// How a Monte Carlo is run: threads, backend, and (GPU) how many filters are stepped
/// together.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plan<'a> {
    /// Worker threads for per-run backends (0 = all cores); see [`threads`].
    pub jobs: usize,
    /// The backend.
    pub kind: BackendKind,
    /// A GPU adapter (name substring or index), or `None` for the best one.
    pub adapter: Option<&'a str>,
    /// GPU only: filters stepped together in one [`GpuBatch`] (0 = [`auto_batch`]; 1 =
    /// a backend of its own per run, on `jobs` threads, as on the CPU).
    pub batch: usize,
}

impl Plan<'_> {
    /// A plan on the CPU backend with `jobs` threads.
    pub fn cpu(jobs: usize) -> Plan<'static> {
        Plan {
            jobs,
            kind: BackendKind::Cpu,
            adapter: None,
            batch: 0,
        }
    }
}

/// Filters a GPU batch aims at by default on a software adapter: enough that a
/// dispatch has [`SOFTWARE_TARGET_GROUPS`](crate::pmf::backend::gpu::SOFTWARE_TARGET_GROUPS)
/// workgroups at [`SOFTWARE_BATCH_GROUPS`](crate::pmf::backend::gpu::batch::SOFTWARE_BATCH_GROUPS)
/// per filter; more filters only add threads waiting on the same two cores.
pub const SOFTWARE_BATCH: usize = 64;
/// Filters a GPU batch aims at by default on a hardware GPU: a 1000-run study in one
/// batch (two dispatches of up to 512 filters per stage, tens of thousands of
/// workgroups each).
pub const HARDWARE_BATCH: usize = 1024;

/// The default batch for `runs` runs of `scn` on `ctx`: [`SOFTWARE_BATCH`] or
/// [`HARDWARE_BATCH`], at most `runs`, and at most what the cells binding holds with
/// each filter's density and scratch at 4 times its prior grid (room for re-grids and
/// re-acquisition; the arena refuses with a typed error if the filters outgrow it).
pub fn auto_batch(scn: &Scenario, runs: usize, ctx: &GpuContext) -> usize {
    let want = match ctx.device_class() {
        DeviceClass::HardwareGpu => HARDWARE_BATCH,
        _ => SOFTWARE_BATCH,
    };
    let g = &scn.filter.grid;
    let (sx, sy) = (scn.filter.prior.sigma_x, scn.filter.prior.sigma_y);
    let axis = |s: f64| 2.0 * (g.span_sigma * s / g.spacing).ceil() + 1.0;
    let prior_cells = (axis(sx) * axis(sy)).max(9.0);
    let fits = (ctx.engine_limits().max_values() as f64 / (2.0 * 4.0 * prior_cells)).floor();
    want.min(runs.max(1)).min(fits.max(1.0) as usize)
}

/// Runs `runs` flights of `scn` as `plan` says; `progress` is called after each
/// finished run with the number done.
///
/// On the GPU with a batch above 1, `batch` threads each take runs in turn, and the
/// filters of the runs in flight step together in one [`GpuBatch`] (each stage one
/// dispatch for all of them; see [`crate::pmf::backend::gpu::batch`]). Each run's
/// results are the same whatever the batch (≥ 2) and the thread timing (every
/// filter's arithmetic is its own), so the summary depends on the seed only; a batch
/// of 1 differs from them by f32 rounding only (other workgroup counts).
pub fn run_many(
    scn: &Scenario,
    runs: usize,
    seed: u64,
    plan: &Plan,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(Summary, Curves, Vec<RunResult>)> {
    let terrain = scn.terrain()?;
    let (times, _) = flight::truth_track(scn, &terrain)?;
    let (kind, results) = run_range(scn, &terrain, 0..runs, seed, plan, progress)?;
    let (summary, curves) = summarize(
        &scn.name,
        seed,
        &format!("{kind:?}").to_lowercase(),
        &times,
        &results,
    );
    Ok((summary, curves, results))
}

/// The results of the runs with indices `range` (run i from [`run_seed`]`(seed, i)`, so
/// a run's result does not depend on which range it is run in), in index order, and
/// the backend `plan.kind` resolved to; `progress` is called as in [`run_many`]. A
/// shard of a Monte Carlo ([`crate::sim::shard`]) is one such range.
pub fn run_range(
    scn: &Scenario,
    terrain: &Terrain,
    range: std::ops::Range<usize>,
    seed: u64,
    plan: &Plan,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(BackendKind, Vec<RunResult>)> {
    let runs = range.len();
    let resolved = FlightPlan::new(scn, terrain)?;
    let kind = resolve(plan.kind, plan.adapter)?.kind;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let batch = match kind {
        BackendKind::Gpu => batch_size(scn, runs, plan)?,
        _ => 1,
    };
    let results: Vec<RunResult> = if batch > 1 {
        run_batched(&resolved, range, seed, plan.adapter, batch, &|| {
            progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1)
        })?
    } else {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads(plan.jobs, runs))
            .build()
            .map_err(|e| Error::invalid("--jobs", e.to_string()))?;
        pool.install(|| {
            (range.start as u64..range.end as u64)
                .into_par_iter()
                .map(|i| {
                    let make = || backend::select(kind, plan.adapter).map(|c| c.backend);
                    let r = run_planned(&resolved, seed, i, make).map(|run| run.result);
                    progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                    r
                })
                .collect::<Result<Vec<_>>>()
        })?
    };
    Ok((kind, results))
}

/// The batch `plan` asks for on the GPU (0: [`auto_batch`]), at most the runs.
pub fn batch_size(scn: &Scenario, runs: usize, plan: &Plan) -> Result<usize> {
    Ok(match plan.batch {
        0 => auto_batch(scn, runs, &*GpuContext::shared(plan.adapter)?),
        b => b.min(runs.max(1)),
    })
}

/// The runs `range` on `batch` threads sharing one [`GpuBatch`]: each thread takes the
/// next run index, simulates it, filters it on a batched backend (made just before filtering,
/// dropped just after) and scores it. Stops taking runs after the first error, which
/// it returns (the lowest failing run index).
fn run_batched(
    resolved: &FlightPlan,
    range: std::ops::Range<usize>,
    seed: u64,
    adapter: Option<&str>,
    batch: usize,
    finished: &(dyn Fn() + Sync),
) -> Result<Vec<RunResult>> {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let ctx = GpuContext::shared(adapter)?;
    let groups = GpuBatch::groups_per_filter(&ctx);
    let gb = GpuBatch::new(ctx, batch, groups)?;
    let (first, runs) = (range.start, range.len());
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let slots: Vec<std::sync::Mutex<Option<Result<RunResult>>>> =
        (0..runs).map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..batch {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= runs || failed.load(Ordering::Relaxed) {
                    break;
                }
                let r = run_planned(resolved, seed, (first + i) as u64, || gb.backend())
                    .map(|run| run.result);
                if r.is_err() {
                    failed.store(true, Ordering::Relaxed);
                }
                if let Ok(mut slot) = slots[i].lock() {
                    *slot = Some(r);
                }
                finished();
            });
        }
    });
    let mut out = Vec::with_capacity(runs);
    for (i, slot) in slots.into_iter().enumerate() {
        match slot.into_inner().ok().flatten() {
            Some(r) => out.push(r?),
            None => {
                return Err(Error::invalid(
                    "monte carlo",
                    format!("run {} was not run: an earlier run failed", first + i),
                ))
            }
        }
    }
    Ok(out)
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

/// Resolves `auto` once, so that the runs neither probe the adapters nor warn once
/// each (the warning is the caller's to show).
pub use crate::pmf::backend::resolve;
