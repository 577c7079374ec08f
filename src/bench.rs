//! The benchmark step shared by `vtrn bench` and the criterion benches.
//!
//! One filter step on an N×N grid (5 m spacing) over synthetic rough terrain: the
//! update (bilinear DEM lookup, log-likelihood, max-shift normalisation), the
//! prediction (separable cell-integrated Gaussian diffusion with σ = 2 cells, no
//! shift) and the estimate (mean, covariance, MAP, border mass). Inputs are seeded;
//! setup (terrain, prior, backend) is outside the timed region. Timings of a GPU
//! backend include the submission and the read-back of the stage's scalars.

use crate::error::Result;
use crate::pmf::backend::{Backend, DiffusionMethod, Measurement};
use crate::pmf::filter::gaussian_density;
use crate::pmf::grid::Grid;
use crate::terrain::{synth, Dem};
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// Grid spacing of the benchmark (m).
pub const SPACING_M: f64 = 5.0;
/// Diffusion σ of the benchmark, in cells.
pub const SIGMA_CELLS: f64 = 2.0;

/// Terrain covering an N×N benchmark grid (rough preset, 30 m posts, seed 1).
pub fn terrain(n: usize) -> Result<Arc<Dem>> {
    let side = (n as f64 * SPACING_M).max(1000.0) + 600.0;
    Ok(Arc::new(synth::generate(
        synth::Preset::Rough,
        side,
        side,
        30.0,
        1,
    )?))
}

/// A prepared benchmark: terrain set, a broad Gaussian prior on an N×N grid.
pub fn prepare<B: Backend>(backend: &mut B, dem: &Arc<Dem>, n: usize) -> Result<Measurement> {
    let (xa, xb, ya, yb) = dem.map_extent();
    let c = [(xa + xb) / 2.0, (ya + yb) / 2.0];
    let n = if n % 2 == 0 { n + 1 } else { n };
    let g = Grid::new(n, n, SPACING_M, SPACING_M, c, 0.0)?;
    let s = n as f64 * SPACING_M / 6.0;
    backend.set_terrain(dem.clone())?;
    backend.set_density(g, &gaussian_density(&g, c, s, s))?;
    Ok(Measurement {
        terrain_height_m: dem.height_at(c[0] + 40.0, c[1] - 25.0),
        sigma_m: 30.0,
    })
}

/// Times of one step, milliseconds.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct StepTimes {
    pub update: f64,
    pub predict: f64,
    pub estimate: f64,
    pub step: f64,
}

/// Runs one timed step.
pub fn step<B: Backend>(backend: &mut B, m: &Measurement) -> Result<StepTimes> {
    let q = (SIGMA_CELLS * SPACING_M).powi(2);
    let t0 = Instant::now();
    backend.update(m)?;
    let t1 = Instant::now();
    backend.predict([0.0, 0.0], [[q, 0.0], [0.0, q]], DiffusionMethod::Separable)?;
    let t2 = Instant::now();
    backend.estimate()?;
    let t3 = Instant::now();
    let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
    Ok(StepTimes {
        update: ms(t0, t1),
        predict: ms(t1, t2),
        estimate: ms(t2, t3),
        step: ms(t0, t3),
    })
}

/// Median of a sample (NaN when empty).
pub fn median(v: &mut [f64]) -> f64 {
    crate::report::metrics::quantile(v, 0.5)
}

/// Medians over `steps` timed steps after one warm-up step.
pub fn run<B: Backend>(backend: &mut B, n: usize, steps: usize) -> Result<StepTimes> {
    let dem = terrain(n)?;
    let m = prepare(backend, &dem, n)?;
    step(backend, &m)?;
    let mut all = Vec::with_capacity(steps);
    for _ in 0..steps.max(1) {
        // Re-prepare when the density has collapsed far enough to matter? The cost of
        // every stage is independent of the values, so no.
        all.push(step(backend, &m)?);
    }
    let col = |f: fn(&StepTimes) -> f64| median(&mut all.iter().map(f).collect::<Vec<_>>());
    Ok(StepTimes {
        update: col(|s| s.update),
        predict: col(|s| s.predict),
        estimate: col(|s| s.estimate),
        step: col(|s| s.step),
    })
}
