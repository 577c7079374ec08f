//! Running the filter over a sensor log.

use crate::error::Result;
use crate::pmf::backend::Backend;
use crate::pmf::config::{FilterConfig, Prior};
use crate::pmf::filter::{Estimate, Filter, StageTimes, Step};
use crate::sensor_log::LogRow;
use crate::terrain::Dem;
use std::sync::Arc;

/// Runs the filter over every row of a log: the first row is prior + update, every
/// later row predict (by its dx, dy) + update.
pub fn run<B: Backend>(
    backend: B,
    dem: Arc<Dem>,
    cfg: FilterConfig,
    prior: Prior,
    rows: &[LogRow],
) -> Result<Vec<Estimate>> {
    run_timed(backend, dem, cfg, prior, rows).map(|(e, _)| e)
}

/// [`run`], also returning the time spent in each filter stage.
pub fn run_timed<B: Backend>(
    backend: B,
    dem: Arc<Dem>,
    cfg: FilterConfig,
    prior: Prior,
    rows: &[LogRow],
) -> Result<(Vec<Estimate>, StageTimes)> {
    let bias = cfg.noise.altimeter_bias;
    let mut f = Filter::new(backend, dem, cfg, prior)?;
    let est = rows
        .iter()
        .map(|r| {
            f.step(&Step {
                t: r.t,
                shift: [r.dx, r.dy],
                q: r.q,
                terrain_height_m: r.terrain_height(bias),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((est, f.stage_times()))
}
