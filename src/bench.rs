//! The benchmark step shared by `vtrn bench` and the criterion benches.
//!
//! One filter step on an N×N grid (5 m spacing; an even N is timed as N + 1, see
//! [`cells_per_side`]) over synthetic rough terrain: the
//! update (bilinear DEM lookup, log-likelihood, max-shift normalisation), the
//! prediction (separable cell-integrated Gaussian diffusion with σ = 2 cells, no
//! shift) and the estimate (mean, covariance, MAP, border mass). Inputs are seeded;
//! setup (terrain, prior, backend) is outside the timed region. Timings of a GPU
//! backend include the submission and the read-back of the stage's scalars.

use crate::error::Result;
use crate::pmf::backend::{Backend, DiffusionMethod, Measurement, Prediction};
use crate::pmf::filter::gaussian_density;
use crate::pmf::grid::Grid;
use crate::report::metrics::median;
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

/// Grid points per side of the benchmark grid asked for with `n`: `n`, or `n + 1` when
/// `n` is even, since the filter's grids have odd counts (a cell on the centre, which
/// the moments and the re-grid are taken about).
pub fn cells_per_side(n: usize) -> usize {
    if n.is_multiple_of(2) {
        n + 1
    } else {
        n
    }
}

/// The benchmark's prediction: no shift, a diffusion of [`SIGMA_CELLS`] cells along
/// both axes, in separable passes.
pub fn prediction() -> Prediction {
    let q = (SIGMA_CELLS * SPACING_M).powi(2);
    Prediction {
        shift: [0.0, 0.0],
        q: [[q, 0.0], [0.0, q]],
        method: DiffusionMethod::Separable,
    }
}

/// A prepared benchmark: terrain set, a broad Gaussian prior on a grid of
/// [`cells_per_side`]`(n)` points per side.
pub fn prepare<B: Backend>(backend: &mut B, dem: &Arc<Dem>, n: usize) -> Result<Measurement> {
    let (xa, xb, ya, yb) = dem.map_extent();
    let c = [(xa + xb) / 2.0, (ya + yb) / 2.0];
    let n = cells_per_side(n);
    let g = Grid::new(n, n, SPACING_M, SPACING_M, c, 0.0)?;
    let s = n as f64 * SPACING_M / 6.0;
    backend.set_terrain(dem.clone())?;
    backend.set_density(g, &gaussian_density(&g, c, s, s))?;
    Ok(Measurement {
        terrain_height_m: dem.height_at(c[0] + 40.0, c[1] - 25.0),
        sigma_m: 30.0,
    })
}

/// Times of one step, milliseconds ([`step`]).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct StepTimes {
    pub update: f64,
    pub predict: f64,
    pub estimate: f64,
    /// The three stages called one by one (update, predict, estimate).
    pub step: f64,
    /// The same three stages as one [`Backend::run_step`] (predict, update, estimate:
    /// one submission and one read-back on the GPU).
    pub fused: f64,
}

/// One filter step as its three stage calls: update, predict ([`prediction`]),
/// estimate.
pub fn stages<B: Backend>(backend: &mut B, m: &Measurement) -> Result<()> {
    let p = prediction();
    backend.update(m)?;
    backend.predict(p.shift, p.q, p.method)?;
    backend.estimate()?;
    Ok(())
}

/// Times two filter steps: one as its three stage calls, timed one by one (what
/// [`stages`] runs), then one as a single [`Backend::run_step`] (the fused time).
pub fn step<B: Backend>(backend: &mut B, m: &Measurement) -> Result<StepTimes> {
    let p = prediction();
    let t0 = Instant::now();
    backend.update(m)?;
    let t1 = Instant::now();
    backend.predict(p.shift, p.q, p.method)?;
    let t2 = Instant::now();
    backend.estimate()?;
    let t3 = Instant::now();
    backend.run_step(Some(&p), Some(m))?;
    let t4 = Instant::now();
    let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
    Ok(StepTimes {
        update: ms(t0, t1),
        predict: ms(t1, t2),
        estimate: ms(t2, t3),
        step: ms(t0, t3),
        fused: ms(t3, t4),
    })
}

/// A `/proc/self/status` field in MiB (Linux; None elsewhere).
fn proc_status_mib(field: &str) -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with(field))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Host memory of a benchmark (MiB; Linux only).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Memory {
    /// One f64 density buffer, N²·8 bytes.
    pub density_mib: f64,
    /// Resident memory before the backend was set up (terrain included).
    pub before_mib: f64,
    /// Peak resident memory during the timed steps (the peak is reset after setup).
    pub peak_mib: f64,
    /// `(peak − before) / density`: the backend's buffers plus what a step allocates,
    /// in density buffers (2 for the CPU backend's density + scratch).
    pub peak_over_density: f64,
}

/// Medians over `steps` timed steps after one warm-up step, and the memory used.
pub fn run_with_memory<B: Backend>(
    backend: &mut B,
    n: usize,
    steps: usize,
) -> Result<(StepTimes, Option<Memory>)> {
    let dem = terrain(n)?;
    let before = proc_status_mib("VmRSS:");
    let m = prepare(backend, &dem, n)?;
    // Reset the peak to the current resident size (Linux ≥ 4.0), so that the peak
    // below is that of the steps, not of the set-up's temporary prior.
    let reset = std::fs::write("/proc/self/clear_refs", "5").is_ok();
    let t = timed(backend, &m, steps)?;
    let density_mib = (n * n) as f64 * 8.0 / (1024.0 * 1024.0);
    let mem = match (before, proc_status_mib("VmHWM:"), reset) {
        (Some(b), Some(p), true) => Some(Memory {
            density_mib,
            before_mib: b,
            peak_mib: p,
            peak_over_density: (p - b) / density_mib,
        }),
        _ => None,
    };
    Ok((t, mem))
}

/// Medians over `steps` timed steps after one warm-up step.
pub fn run<B: Backend>(backend: &mut B, n: usize, steps: usize) -> Result<StepTimes> {
    let dem = terrain(n)?;
    let m = prepare(backend, &dem, n)?;
    timed(backend, &m, steps)
}

fn timed<B: Backend>(backend: &mut B, m: &Measurement, steps: usize) -> Result<StepTimes> {
    step(backend, m)?;
    // The cost of every stage is independent of the density's values, so the same
    // measurement is applied at every step.
    let mut all = Vec::with_capacity(steps);
    for _ in 0..steps.max(1) {
        all.push(step(backend, m)?);
    }
    let col = |f: fn(&StepTimes) -> f64| median(&all.iter().map(f).collect::<Vec<_>>());
    Ok(StepTimes {
        update: col(|s| s.update),
        predict: col(|s| s.predict),
        estimate: col(|s| s.estimate),
        step: col(|s| s.step),
        fused: col(|s| s.fused),
    })
}

/// Times of a batched benchmark ([`run_batch`]), milliseconds.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct BatchTimes {
    /// Filters stepped together.
    pub batch: usize,
    /// Median time of one step of the whole batch (one round: one fused
    /// [`Backend::run_step`] per filter, one submission and one read-back for all).
    pub ms_per_batch_step: f64,
    /// `ms_per_batch_step / batch`.
    pub ms_per_filter_step: f64,
    /// Rounds that ran before every filter had posted (0 in a clean measurement).
    pub partial_rounds: u64,
}

/// `batch` filters on grids of [`cells_per_side`]`(n)` points per side (the benchmark's
/// terrain, prior and step, each filter its own backend of one
/// [`GpuBatch`](crate::pmf::backend::gpu::GpuBatch) on `ctx`, driven by its own
/// thread): one warm-up step, then the median over `steps` timed
/// batch steps of the interval between two successive step completions of the first
/// filter (the batch steps in lockstep, so that is one round).
pub fn run_batch(
    ctx: Arc<crate::pmf::backend::gpu::GpuContext>,
    n: usize,
    batch: usize,
    steps: usize,
) -> Result<BatchTimes> {
    use crate::pmf::backend::gpu::GpuBatch;
    let dem = terrain(n)?;
    let groups = GpuBatch::groups_per_filter(&ctx);
    let gb = GpuBatch::new(ctx, batch, groups)?;
    // Lockstep even when the host schedules the threads slowly.
    gb.set_round_wait(std::time::Duration::from_secs(600))?;
    let p = prediction();
    // Every filter is set up (no round) before any steps.
    let ready = std::sync::Barrier::new(batch);
    let times: Result<Vec<f64>> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..batch)
            .map(|k| {
                let (gb, dem, ready, p) = (gb.clone(), dem.clone(), &ready, &p);
                s.spawn(move || -> Result<Vec<f64>> {
                    let mut b = gb.backend()?;
                    let m = prepare(&mut b, &dem, n);
                    ready.wait();
                    let m = m?;
                    b.run_step(Some(p), Some(&m))?;
                    let mut t = Vec::with_capacity(steps);
                    let mut last = Instant::now();
                    for _ in 0..steps.max(1) {
                        b.run_step(Some(p), Some(&m))?;
                        let now = Instant::now();
                        if k == 0 {
                            t.push((now - last).as_secs_f64() * 1e3);
                        }
                        last = now;
                    }
                    Ok(t)
                })
            })
            .collect();
        let mut first = Vec::new();
        for (k, h) in hs.into_iter().enumerate() {
            let r = h
                .join()
                .map_err(|_| crate::Error::invalid("bench", "a batch thread panicked"))??;
            if k == 0 {
                first = r;
            }
        }
        Ok(first)
    });
    let t = times?;
    let ms = median(&t);
    Ok(BatchTimes {
        batch,
        ms_per_batch_step: ms,
        ms_per_filter_step: ms / batch as f64,
        partial_rounds: gb.partial_rounds()?,
    })
}

/// `vtrn bench --outliers` / `--offset`: [`run`] with the `[altimeter]` additions in
/// every update — the outlier mixture (ε = 0.05, one-sided, W = 60 m) and/or a tilted
/// offset plane — and, with `offset`, the median time (ms) of the offset's fit to the
/// posterior after each update (the density read back, one host pass:
/// [`crate::pmf::altimetry::offset_moments`] and [`OffsetState::update`]).
///
/// [`OffsetState::update`]: crate::pmf::altimetry::OffsetState::update
pub fn run_altimetry<B: Backend>(
    backend: &mut B,
    n: usize,
    steps: usize,
    outliers: bool,
    offset: bool,
) -> Result<(StepTimes, Option<f64>)> {
    use crate::pmf::altimetry::{offset_moments, LikelihoodTerms, OffsetState, Outlier, Plane};
    let dem = terrain(n)?;
    let m = prepare(backend, &dem, n)?;
    let s = m.sigma_m * m.sigma_m;
    let mut state = OffsetState::new(20.0);
    let c = backend.grid().center;
    state.plane = Plane {
        value: 3.0,
        anchor: c,
        gradient: [0.01, -0.02],
    };
    let outlier = outliers.then(|| Outlier::new(0.05, 60.0, true, s));
    backend.set_likelihood(&LikelihoodTerms {
        plane: if offset {
            state.plane
        } else {
            Plane::default()
        },
        outlier,
    })?;
    let t = timed(backend, &m, steps)?;
    if !offset {
        return Ok((t, None));
    }
    let mut fit = Vec::with_capacity(steps.max(1));
    for _ in 0..steps.max(1) {
        let t0 = Instant::now();
        let g = *backend.grid();
        let d = backend.read_density()?;
        let om = offset_moments(
            &g,
            &d,
            &dem,
            m.terrain_height_m,
            s,
            &state,
            outlier.as_ref(),
        );
        let mut st = state;
        st.update(&om, g.center);
        fit.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    Ok((t, Some(median(&fit))))
}
