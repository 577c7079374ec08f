//! The filter step as the Monte Carlo runs it (`vtrn bench --scenario`): one simulated
//! flight of a scenario (its run 0 at the given seed, as `vtrn montecarlo` simulates
//! it), filtered by its own configuration (the adaptive grid with its re-grids, the
//! VO's correlated process noise) on the CPU backend, each stage timed over the whole
//! flight, then per step beside its memory bound ([`super::bound`]).
//!
//! The grid changes size from step to step, so the bound is taken at the mean cell
//! count; the predict is counted as the correlated-kernel stencil (the VO's noise is
//! correlated in grid axes), a re-grid as [`super::bound::REGRID`] times the share of
//! steps that re-grid.

use super::bandwidth::Bandwidth;
use super::bound::{self, StageBound};
use crate::error::{Error, Result};
use crate::pmf::backend::{select, BackendKind};
use crate::pmf::filter::{Flags, StageTimes};
use crate::sim::{flight, scenario::Scenario};
use serde::Serialize;

/// One filtered flight: its steps, grid sizes, re-grids and stage times.
#[derive(Debug, Clone, Copy)]
pub struct McRun {
    /// Filter steps of the flight.
    pub steps: usize,
    /// Mean grid cells per step.
    pub mean_cells: f64,
    /// Steps that re-gridded.
    pub regrids: usize,
    /// Each stage's time summed over the flight.
    pub times: StageTimes,
}

/// The Monte Carlo step of a scenario, per step, beside its bounds.
#[derive(Debug, Clone, Serialize)]
pub struct McStep {
    pub steps: usize,
    pub mean_cells: f64,
    pub regrids: usize,
    pub predict: StageBound,
    pub update: StageBound,
    pub estimate: StageBound,
    pub regrid: StageBound,
    /// The four stages together.
    pub step: StageBound,
}

/// Simulates run 0 of `scn` at `seed` and filters it on the CPU backend, timing each
/// stage.
pub fn run(scn: &Scenario, seed: u64) -> Result<McRun> {
    let terrain = scn.terrain()?;
    let fl = flight::simulate(scn, &terrain, flight::run_seed(seed, 0))?;
    let backend = select(BackendKind::Cpu, None)?.backend;
    let (est, times) = flight::filter_timed(scn, &terrain, &fl, backend)?;
    let steps = est.len();
    if steps == 0 {
        return Err(Error::invalid("scenario", "the flight has no filter steps"));
    }
    Ok(McRun {
        steps,
        mean_cells: est.iter().map(|e| e.cells as f64).sum::<f64>() / steps as f64,
        regrids: est
            .iter()
            .filter(|e| e.flags.0 & Flags::REGRIDDED.0 != 0)
            .count(),
        times,
    })
}

impl McRun {
    /// Each stage's time per step beside its bound at bandwidth `bw` (module docs).
    pub fn bounds(&self, bw: &Bandwidth) -> McStep {
        let (n, cells, t) = (self.steps as f64, self.mean_cells, &self.times);
        let per_step = |s: f64| s * 1e3 / n;
        let predict = StageBound::of(&bound::PREDICT_STENCIL, cells, per_step(t.predict_s), bw);
        let update = StageBound::of(&bound::UPDATE, cells, per_step(t.update_s), bw);
        let estimate = StageBound::of(&bound::ESTIMATE, cells, per_step(t.estimate_s), bw);
        let regridded = cells * self.regrids as f64 / n;
        let regrid = StageBound::of(&bound::REGRID, regridded, per_step(t.regrid_s), bw);
        McStep {
            steps: self.steps,
            mean_cells: cells,
            regrids: self.regrids,
            step: StageBound::total(&[predict, update, estimate, regrid]),
            predict,
            update,
            estimate,
            regrid,
        }
    }
}
