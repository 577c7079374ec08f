//! The benchmark step shared by `vtrn bench` and the criterion benches.
//!
//! One filter step on an N×N grid (5 m spacing; an even N is timed as N + 1, see
//! [`cells_per_side`]) over synthetic rough terrain: the
//! update (bilinear DEM lookup, log-likelihood, max-shift normalisation), the
//! prediction (separable cell-integrated Gaussian diffusion with σ = 2 cells, no
//! shift) and the estimate (mean, covariance, MAP, border mass). Inputs are seeded;
//! setup (terrain, prior, backend) is outside the timed region. Timings of a GPU
//! backend include the submission and the read-back of the stage's scalars.
//!
//! Beside the times: [`bandwidth`], a STREAM-like probe of this machine's memory
//! bandwidth; [`bound`], the bytes each stage of the CPU backend moves and the memory
//! bound and ratio of each stage; [`mc`], the step as a scenario's Monte Carlo runs it.

pub mod bandwidth;
pub mod bound;
pub mod mc;

use crate::error::{Error, Result};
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

/// Most timed steps (`vtrn bench --steps`): a million, hours of the largest grid.
pub const MAX_STEPS: usize = 1_000_000;
/// Host bytes per grid cell at the peak of a benchmark: three f64 buffers (the prior
/// being copied in, the density and the backend's scratch).
pub const BYTES_PER_CELL: u64 = 24;
/// Host bytes per grid cell and filter of a GPU batch (`--batch` ≥ 2): the f64 prior
/// of each filter while it is uploaded (the density lives on the GPU).
pub const BYTES_PER_CELL_BATCH: u64 = 8;
/// Host bytes per post of the benchmark terrain while it is generated (heights and
/// the spectral synthesis's complex buffers).
pub const BYTES_PER_POST: u64 = 48;

/// The host memory (bytes) a benchmark of `batch` filters on
/// [`cells_per_side`]`(n)`² grids needs at its peak: [`BYTES_PER_CELL`] per cell (one
/// filter) or [`BYTES_PER_CELL_BATCH`] per cell of every filter (a GPU batch), plus
/// [`BYTES_PER_POST`] per post of the terrain.
pub fn memory_needed(n: usize, batch: usize) -> u64 {
    let side = cells_per_side(n) as u64;
    let posts = ((terrain_side_m(n) / 30.0).ceil() as u64 + 1).pow(2);
    let per_cell = if batch > 1 {
        BYTES_PER_CELL_BATCH * batch as u64
    } else {
        BYTES_PER_CELL
    };
    per_cell * side * side + BYTES_PER_POST * posts
}

/// The memory this process may still take (bytes): the smaller of the system's
/// available memory (`MemAvailable`) and what the address-space limit (`ulimit -v`)
/// leaves above the current size; `None` when neither is known (not Linux).
pub fn memory_available() -> Option<u64> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok().and_then(|s| {
        let l = s.lines().find(|l| l.starts_with("MemAvailable:"))?;
        l.split_whitespace()
            .nth(1)?
            .parse::<u64>()
            .ok()
            .map(|kb| kb * 1024)
    });
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes the struct it is given and has no other effect.
    let ok = unsafe { libc::getrlimit(libc::RLIMIT_AS, &mut lim) } == 0;
    let vm = proc_status_mib("VmSize:").map(|m| (m * 1048576.0) as u64);
    let rlimit = (ok && lim.rlim_cur != libc::RLIM_INFINITY)
        .then(|| lim.rlim_cur.saturating_sub(vm.unwrap_or(0)));
    match (meminfo, rlimit) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// Checks `vtrn bench`'s sizes before anything is allocated: the grid in [3, 16385],
/// steps in [1, [`MAX_STEPS`]], and [`memory_needed`] within [`memory_available`]
/// (the error states both).
pub fn check_limits(n: usize, steps: usize, batch: usize) -> Result<()> {
    if !(3..=16385).contains(&n) {
        return Err(Error::invalid("--grid", format!("{n}: expected 3..=16385")));
    }
    if !(1..=MAX_STEPS).contains(&steps) {
        return Err(Error::invalid(
            "--steps",
            format!("{steps}: expected 1..={MAX_STEPS} timed steps"),
        ));
    }
    let need = memory_needed(n, batch);
    match memory_available() {
        Some(have) if need > have => Err(Error::invalid(
            "--grid",
            format!(
                "{n}: {batch} filter(s) on {0}×{0} grids need about {1:.2} GiB of memory (the grids and the terrain, see vtrn::bench::memory_needed), and only {2:.2} GiB is available",
                cells_per_side(n),
                need as f64 / GIB,
                have as f64 / GIB
            ),
        )),
        _ => Ok(()),
    }
}

const GIB: f64 = 1024.0 * 1024.0 * 1024.0;

/// Side (m) of the terrain of an N×N benchmark grid.
fn terrain_side_m(n: usize) -> f64 {
    (n as f64 * SPACING_M).max(1000.0) + 600.0
}

/// Terrain covering an N×N benchmark grid (rough preset, 30 m posts, seed 1).
pub fn terrain(n: usize) -> Result<Arc<Dem>> {
    let side = terrain_side_m(n);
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
    // Every filter is set up (no round) before any steps; a thread whose set-up fails
    // still reaches the barrier, so the others do not wait for it forever.
    let ready = std::sync::Barrier::new(batch);
    let per_thread = run_threads(
        batch,
        |_| None,
        |k| -> Result<Vec<f64>> {
            let prepared = gb.backend().and_then(|mut b| {
                let m = prepare(&mut b, &dem, n)?;
                Ok((b, m))
            });
            ready.wait();
            let (mut b, m) = prepared?;
            b.run_step(Some(&p), Some(&m))?;
            let mut t = Vec::with_capacity(steps);
            let mut last = Instant::now();
            for _ in 0..steps.max(1) {
                b.run_step(Some(&p), Some(&m))?;
                let now = Instant::now();
                if k == 0 {
                    t.push((now - last).as_secs_f64() * 1e3);
                }
                last = now;
            }
            Ok(t)
        },
    );
    let times = per_thread.map(|mut v| v.swap_remove(0));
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

/// A start gate: threads wait on it until it opens (`true`: every thread of the group
/// started) or closes (`false`: one could not start, and the others leave at once
/// instead of waiting for it at a barrier).
struct Gate {
    state: std::sync::Mutex<Option<bool>>,
    cv: std::sync::Condvar,
}

impl Gate {
    fn set(&self, open: bool) {
        *self.state.lock().unwrap_or_else(|e| e.into_inner()) = Some(open);
        self.cv.notify_all();
    }

    fn wait(&self) -> bool {
        let mut g = self.state.lock().unwrap_or_else(|e| e.into_inner());
        while g.is_none() {
            g = self.cv.wait(g).unwrap_or_else(|e| e.into_inner());
        }
        g.unwrap_or(false)
    }
}

/// Runs `body(k)` for k in `0..n` on `n` scoped threads (thread k with a stack of
/// `stack_of(k)` bytes, or the default) and returns their results in order. The bodies
/// start only once every thread has started; a thread the system cannot start (too
/// many threads, no memory for a stack) is an error naming it, never a panic, and the
/// threads already started leave without running their body. A panicking body is an
/// error too.
pub fn run_threads<T: Send>(
    n: usize,
    stack_of: impl Fn(usize) -> Option<usize>,
    body: impl Fn(usize) -> Result<T> + Sync,
) -> Result<Vec<T>> {
    let gate = Gate {
        state: std::sync::Mutex::new(None),
        cv: std::sync::Condvar::new(),
    };
    std::thread::scope(|s| {
        let mut hs = Vec::with_capacity(n);
        for k in 0..n {
            let mut b = std::thread::Builder::new().name(format!("vtrn-bench-{k}"));
            if let Some(bytes) = stack_of(k) {
                b = b.stack_size(bytes);
            }
            let (gate, body) = (&gate, &body);
            match b.spawn_scoped(s, move || gate.wait().then(|| body(k))) {
                Ok(h) => hs.push(h),
                Err(e) => {
                    gate.set(false);
                    return Err(Error::invalid(
                        "--batch",
                        format!(
                            "{n} threads: thread {k} could not start ({e}); use a smaller batch"
                        ),
                    ));
                }
            }
        }
        gate.set(true);
        let mut out = Vec::with_capacity(n);
        for h in hs {
            match h.join() {
                Ok(Some(r)) => out.push(r?),
                Ok(None) => return Err(Error::invalid("bench", "a batch thread did not run")),
                Err(_) => return Err(Error::invalid("bench", "a batch thread panicked")),
            }
        }
        Ok(out)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_that_cannot_start_is_an_error_and_the_others_leave() {
        // Thread 2 asks for an impossible stack: the spawn fails, threads 0 and 1 (on
        // the gate) leave without running, and nothing hangs or panics.
        let ran = std::sync::atomic::AtomicUsize::new(0);
        let e = run_threads(
            4,
            |k| (k == 2).then_some(1usize << 60),
            |_| {
                ran.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                Ok(())
            },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("thread 2 could not start"), "{e}");
        assert_eq!(ran.load(std::sync::atomic::Ordering::SeqCst), 0);
        let ok = run_threads(3, |_| None, |k| Ok(k * 10)).unwrap();
        assert_eq!(ok, vec![0, 10, 20]);
    }

    #[test]
    fn limits_are_checked_before_allocation() {
        let e = check_limits(101, MAX_STEPS + 1, 1).unwrap_err().to_string();
        assert!(e.contains("--steps") && e.contains("1000000"), "{e}");
        let e = check_limits(16386, 1, 1).unwrap_err().to_string();
        assert!(e.contains("16385"), "{e}");
        // 16385² cells × 24 bytes: 6 GiB and more.
        assert!(memory_needed(16385, 1) > 6 << 30);
        assert!(memory_needed(101, 1) < 64 << 20);
        check_limits(101, 5, 1).unwrap();
    }
}
