//! The filter driver: the Bayesian recursion of the paper's eqs. 7–13 over a stream of
//! [`Step`]s, independent of the backend.
//!
//! Per step: the first step applies the prior (a Gaussian grid) and the update; every
//! later step predicts (translate by the odometry `u_t`, diffuse by `Q_t`) and then
//! updates with the measured terrain height when there is one. After the update the
//! driver estimates the moments and decides whether to **re-grid** (from the moments,
//! not every step: each resampling diffuses): when the border mass exceeds
//! `grid.regrid_border_mass`, or the grid's half-span along an axis is more than
//! [`SHRINK_WHEN_OVER`] (2.5) or less than [`GROW_WHEN_UNDER`] (½) times the
//! `span_sigma` standard deviations it should cover (the posterior σ inflated by one
//! step of process noise). The new grid
//! is centred on the mean and spans ±`span_sigma` σ (at least `min_cells` points per
//! axis), but shrinks by at most half per re-grid, never shrinks on border mass, and
//! never cuts off more than [`SHRINK_MAX_CUT`] (1e-6) of the mass, so that a weak mode
//! survives while the posterior is multimodal (the moments hardly see a mode of weight
//! 1e-4, yet a few tens of readings can make it the winner); a refused shrink is
//! retried every [`SHRINK_HOLD_STEPS`] steps.
//!
//! **Spacing** (`grid.adaptive`, on by default): at each re-grid the spacing along each
//! grid axis is that axis's predictive σ over `grid.sigma_cells`, clamped to
//! [`grid.min_spacing`, `grid.spacing`], and a grid whose spacing is off from that by
//! more than [`RESPACE_RATIO`] is re-spaced even when its span is right. Refinement
//! never takes more cells than the prior grid (a grid held wide by a weak mode refines
//! only that far); beyond that the grid grows at `grid.spacing`, or
//! coarser when `max_cells` forces it (flag `coarsened`). A cell of width s adds s²/12
//! per axis to the variance of the cell-integrated diffusion kernel and a process noise
//! much narrower than s hardly diffuses at all, so a fixed coarse grid misstates the
//! prediction once the posterior is a few cells wide; following the posterior it
//! diffuses by the noise it is given. With `adaptive = false` the grid keeps
//! `grid.spacing` unless `max_cells` forces it coarser.
//!
//! **Re-acquisition** (`grid.reacquire`, on by default): when no cell with mass
//! explains a reading within 5σ, the posterior has most likely locked onto a wrong
//! mode of a multimodal likelihood; the density is then reset to a Gaussian with twice
//! the prior's sigmas around the current estimate and the update applied again (flag
//! `reacquired`). With a consistent map and altimeter this happens with probability
//! ~6e-7 per step when the filter is right.
//!
//! Nothing here produces NaN silently: a collapsed update is skipped and flagged, and a
//! non-finite moment is an error.

use crate::error::{Error, Result};
use crate::pmf::altimeter_state::{AltimeterState, OffsetEstimate};
use crate::pmf::backend::{Backend, Measurement, Moments, Prediction, UpdateOutcome};
use crate::pmf::config::{FilterConfig, GridConfig, Prior};
use crate::pmf::grid::Grid;
use crate::pmf::kernel::normal_cdf;
use crate::terrain::Dem;
use std::fmt;
use std::sync::Arc;

/// Health flags of one step (a bit set).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Flags(pub u32);

impl Flags {
    /// The row had no altimeter reading: prediction only.
    pub const NO_MEASUREMENT: Flags = Flags(1);
    /// The update's evidence collapsed (no cell with mass has a terrain height): skipped.
    pub const UPDATE_SKIPPED: Flags = Flags(2);
    /// No cell explains the measurement within 5σ (possible outlier or divergence).
    pub const LARGE_INNOVATION: Flags = Flags(4);
    /// More than `regrid_border_mass` sat in the border rings.
    pub const BORDER_MASS: Flags = Flags(8);
    /// The prediction lost more than [`MASS_LOST_FLAG`] of the mass over the border.
    pub const MASS_LOST: Flags = Flags(16);
    /// The grid was re-gridded after this step.
    pub const REGRIDDED: Flags = Flags(32);
    /// Re-gridding had to coarsen the spacing to respect `max_cells`.
    pub const COARSENED: Flags = Flags(64);
    /// A large innovation made the filter re-acquire: the density was reset to twice
    /// the prior's spread around the current estimate and the update applied again.
    pub const REACQUIRED: Flags = Flags(128);

    const NAMES: [(Flags, &'static str); 8] = [
        (Flags::NO_MEASUREMENT, "no_measurement"),
        (Flags::UPDATE_SKIPPED, "update_skipped"),
        (Flags::LARGE_INNOVATION, "large_innovation"),
        (Flags::BORDER_MASS, "border_mass"),
        (Flags::MASS_LOST, "mass_lost"),
        (Flags::REGRIDDED, "regridded"),
        (Flags::COARSENED, "coarsened"),
        (Flags::REACQUIRED, "reacquired"),
    ];

    /// Whether every bit of `other` is set.
    pub fn contains(self, other: Flags) -> bool {
        self.0 & other.0 == other.0
    }
    /// Sets the bits of `other`.
    pub fn insert(&mut self, other: Flags) {
        self.0 |= other.0;
    }
}

impl fmt::Display for Flags {
    /// `|`-separated names, empty when no flag is set.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for (flag, name) in Flags::NAMES {
            if self.contains(flag) {
                if !first {
                    f.write_str("|")?;
                }
                f.write_str(name)?;
                first = false;
            }
        }
        Ok(())
    }
}

/// Below this largest log-likelihood (−½·5², a 5σ innovation for every cell with
/// mass) a reading is flagged as a large innovation.
pub const LARGE_INNOVATION_LOG_LIKELIHOOD: f64 = -12.5;

/// Re-acquisition spreads the density over this many prior sigmas (a filter that has
/// lost lock knows less than it did at the start).
pub const REACQUIRE_SPREAD: f64 = 2.0;

/// One filter step's input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Time (s).
    pub t: f64,
    /// Odometry displacement since the previous step, map frame (m); ignored on the
    /// first step.
    pub shift: [f64; 2],
    /// Odometry covariance of this step (m²), e.g. the VO's; the process noise is this
    /// plus `noise.odometry_sigma²·I` (the model error floor). `None` counts as zero.
    pub q: Option<[[f64; 2]; 2]>,
    /// Measured terrain height `alt − (agl − bias)` (m), or `None`.
    pub terrain_height_m: Option<f64>,
}

/// One filter step's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub t: f64,
    /// Moments of the posterior after this step's update (before any re-grid).
    pub moments: Moments,
    /// `ln p(y_t | Y_{t−1})`, `None` when no update was applied. After a
    /// re-acquisition it is taken against the re-acquisition density, not the predicted
    /// one.
    pub log_evidence: Option<f64>,
    /// Cells of the grid the update ran on.
    pub cells: usize,
    pub flags: Flags,
    /// The update's smallest normalised residual `−2 ℓ_max` (`r²/S` of the best cell
    /// with mass; bounded near 9 by an outlier component), `None` without an update: the
    /// integrity monitor's statistic ([`crate::pmf::integrity`]).
    pub innovation: Option<f64>,
    /// The altitude − DEM-datum offset's estimate, when `[altimeter]` estimates it
    /// (`altimeter.offset_sigma > 0`).
    pub offset: Option<OffsetEstimate>,
}

/// Wall-clock time a filter spent in each stage (s), summed over its steps: for
/// `--profile`; measured around the backend calls, so it includes their read-backs.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct StageTimes {
    /// Translation and diffusion.
    pub predict_s: f64,
    /// Measurement updates (re-acquisitions included).
    pub update_s: f64,
    /// Moments.
    pub estimate_s: f64,
    /// Re-grids, and the density read-backs of refused shrinks.
    pub regrid_s: f64,
    /// Predict, update and estimate run as one call ([`Backend::run_step`]) on a
    /// backend that fuses them (the GPU: one submission); zero on the CPU, whose stages
    /// are timed one by one above.
    pub fused_s: f64,
}

impl std::ops::AddAssign for StageTimes {
    fn add_assign(&mut self, o: StageTimes) {
        self.predict_s += o.predict_s;
        self.update_s += o.update_s;
        self.estimate_s += o.estimate_s;
        self.regrid_s += o.regrid_s;
        self.fused_s += o.fused_s;
    }
}

/// Runs `f`, adding its wall-clock time to `acc` (s).
fn timed<T>(acc: &mut f64, f: impl FnOnce() -> T) -> T {
    let t = std::time::Instant::now();
    let out = f();
    *acc += t.elapsed().as_secs_f64();
    out
}

/// The point-mass filter over a backend.
pub struct Filter<B: Backend> {
    times: StageTimes,
    backend: B,
    cfg: FilterConfig,
    /// The flight's prior (its sigmas also size a re-acquisition).
    prior: Prior,
    started: bool,
    /// Steps to wait before the next shrink is considered, after one was refused.
    shrink_hold: usize,
    /// Most cells an adaptive re-grid refines to (see [`within_budget`]): the prior
    /// grid's, or the grid that `sigma_cells` and `span_sigma` need if that is larger.
    cell_budget: u64,
    /// The terrain (for the offset's fit to the posterior).
    dem: Arc<Dem>,
    /// `[altimeter]`'s state; `None` at its default (today's filter).
    alt: Option<AltimeterState>,
}

/// Mass (share of the total) a shrinking re-grid may cut off: a weaker mode holding
/// more is kept, since later readings may show it to be the right one.
pub const SHRINK_MAX_CUT: f64 = 1e-6;
/// Steps between shrink attempts after one was refused (each attempt reads the density).
pub const SHRINK_HOLD_STEPS: usize = 10;
/// Mass a prediction may push over the border before the step is flagged
/// [`Flags::MASS_LOST`]: a thousandth is below what the re-grid policy lets pile up in
/// the border rings (`grid.regrid_border_mass`, default 1e-3) before it re-centres.
pub const MASS_LOST_FLAG: f64 = 1e-3;
/// A grid is shrunk when its half-span exceeds this many times what the posterior needs
/// (hysteresis: a shrink every few steps would re-sample, and so diffuse, every few
/// steps).
pub const SHRINK_WHEN_OVER: f64 = 2.5;
/// A shrinking re-grid keeps at least this share of the half-span (at most halves it),
/// so that a weak mode is not cut off while the posterior is still multimodal.
pub const SHRINK_MAX_STEP: f64 = 0.5;
/// A grid grows as soon as its half-span is below this share of what it needs (mass
/// would soon reach the border).
pub const GROW_WHEN_UNDER: f64 = 0.5;
/// A rotating grid (`grid.rotate`) turns to new principal axes only when they differ by
/// more than this (rad, ≈ 3°): smaller turns cost a re-sampling for no gain.
pub const ROTATE_MIN_RAD: f64 = 0.05;
/// A posterior is anisotropic (has principal axes worth following) when its larger
/// eigenvalue exceeds the smaller by this factor.
pub const ANISOTROPY_RATIO: f64 = 1.2;
/// An adaptive grid is re-spaced when the spacing it wants differs from the one it has
/// by more than this factor along an axis (hysteresis: each re-grid re-samples).
pub const RESPACE_RATIO: f64 = 1.5;
/// Each coarsening round of [`sized_grid`] widens the spacing by a further 1 % beyond the
/// cell ratio, so that rounding to odd counts cannot stall the loop.
const COARSEN_MARGIN: f64 = 1.01;
/// Coarsening rounds before giving up (each multiplies the spacing by at least
/// [`COARSEN_MARGIN`]; 64 rounds are a factor of ≥ 1.9 even when the ratio is 1).
const COARSEN_MAX_ROUNDS: usize = 64;

/// Cell masses of an axis-aligned Gaussian `N(mean, diag(sx², sy²))` on `grid`,
/// integrated over each cell (exact product of 1-D cell integrals).
pub fn gaussian_density(grid: &Grid, mean: [f64; 2], sx: f64, sy: f64) -> Vec<f64> {
    let (ex, ey) = grid.axes();
    let (mx, my) = (mean[0] - grid.center[0], mean[1] - grid.center[1]);
    let (mu, mv) = (mx * ex[0] + my * ex[1], mx * ey[0] + my * ey[1]);
    let cell = |n: usize, d: f64, m: f64, s: f64| -> Vec<f64> {
        let h = ((n - 1) / 2) as f64;
        (0..n)
            .map(|i| {
                let c = (i as f64 - h) * d - m;
                normal_cdf((c + 0.5 * d) / s) - normal_cdf((c - 0.5 * d) / s)
            })
            .collect()
    };
    let px = cell(grid.nx, grid.dx, mu, sx);
    let py = cell(grid.ny, grid.dy, mv, sy);
    let mut out = Vec::with_capacity(grid.len());
    for &b in &py {
        for &a in &px {
            out.push(a * b);
        }
    }
    out
}

/// Bytes the CPU backend holds per grid cell, at most: the f64 density and two complex
/// f64 FFT buffers with their kernel padding (about 16 + 2·16·1.5 bytes), rounded up.
pub const BYTES_PER_CELL: u64 = 64;

/// Refuses, with an error naming `grid.max_cells` and the memory it needs, a cap whose
/// worst-case grid cannot be allocated here (probed with a fallible reservation that is
/// released at once), so that a run never aborts on allocation half-way.
fn probe_memory(max_cells: u64) -> Result<()> {
    let bytes = max_cells.saturating_mul(BYTES_PER_CELL);
    let mut probe: Vec<u8> = Vec::new();
    probe
        .try_reserve_exact(usize::try_from(bytes).unwrap_or(usize::MAX))
        .map_err(|_| {
            Error::invalid(
                "grid.max_cells",
                format!(
                    "{max_cells} cells need up to {:.2} GiB ({BYTES_PER_CELL} bytes per cell), which this process cannot allocate: lower grid.max_cells",
                    bytes as f64 / (1u64 << 30) as f64
                ),
            )
        })
}

impl<B: Backend> Filter<B> {
    /// A filter over `dem` tuned by `cfg` with the Gaussian `prior` (map frame, m).
    /// Refuses, before allocating, a prior grid larger than `grid.max_cells`.
    pub fn new(mut backend: B, dem: Arc<Dem>, cfg: FilterConfig, prior: Prior) -> Result<Self> {
        let [sx, sy] = prior.sigma;
        probe_memory(cfg.grid.max_cells)?;
        let g = Grid::covering(
            prior.mean,
            cfg.grid.span_sigma * sx,
            cfg.grid.span_sigma * sy,
            cfg.grid.spacing,
            cfg.grid.max_cells,
        )?;
        let d = gaussian_density(&g, prior.mean, sx, sy);
        let per_axis = 2 * (cfg.grid.span_sigma * cfg.grid.sigma_cells).ceil() as u64 + 1;
        let cell_budget = (g.len() as u64)
            .max(per_axis * per_axis)
            .min(cfg.grid.max_cells);
        backend.set_terrain(dem.clone())?;
        backend.set_density(g, &d)?;
        let alt = AltimeterState::new(&cfg.altimeter, cfg.noise.measurement_sigma());
        Ok(Filter {
            dem,
            alt,
            times: StageTimes::default(),
            backend,
            cfg,
            prior,
            started: false,
            shrink_hold: 0,
            cell_budget,
        })
    }

    /// The backend (for tests and plots).
    pub fn backend_mut(&mut self) -> &mut B {
        &mut self.backend
    }

    /// The configuration in use.
    pub fn config(&self) -> &FilterConfig {
        &self.cfg
    }

    /// The flight's prior.
    pub fn prior(&self) -> &Prior {
        &self.prior
    }

    /// Time spent per stage so far.
    pub fn stage_times(&self) -> StageTimes {
        self.times
    }

    /// Runs one step of the recursion.
    pub fn step(&mut self, s: &Step) -> Result<Estimate> {
        let q = self.process_noise(s)?;
        let pred = self.started.then_some(Prediction {
            shift: s.shift,
            q,
            method: self.cfg.grid.diffusion,
        });
        let meas = match &mut self.alt {
            Some(a) => {
                a.predict(s.t, s.shift, q);
                let be = &mut self.backend;
                s.terrain_height_m
                    .map(|y| a.measurement(y, be))
                    .transpose()?
            }
            None => s.terrain_height_m.map(|y| Measurement {
                terrain_height_m: y,
                sigma_m: self.cfg.noise.measurement_sigma(),
            }),
        };
        let mut staged = self.run_stages(pred.as_ref(), meas.as_ref())?;
        if let Some(a) = &self.alt {
            staged.update = staged.update.map(|o| a.correct(o));
        }
        let mut st = StepState {
            flags: Flags::default(),
            cells: 0,
            moments: staged.moments,
            innovation: None,
        };
        if staged.lost.is_some_and(|l| l > MASS_LOST_FLAG) {
            st.flags.insert(Flags::MASS_LOST);
        }
        self.started = true;
        st.cells = self.backend.grid().len();
        let log_evidence = match (&meas, staged.update) {
            (Some(meas), Some(out)) => self.after_update(meas, out, &mut st)?,
            _ => {
                st.flags.insert(Flags::NO_MEASUREMENT);
                None
            }
        };
        let m = self.final_moments(st.moments, s.t)?;
        let offset = match &mut self.alt {
            Some(a) => {
                let y = log_evidence.and(meas.map(|m| m.terrain_height_m));
                a.after_step(s.t, &m, y, &self.dem, &mut self.backend)?
            }
            None => None,
        };
        let mut flags = st.flags;
        if m.border_mass > self.cfg.grid.regrid_border_mass {
            flags.insert(Flags::BORDER_MASS);
        }
        let t = std::time::Instant::now();
        let regridded = self.maybe_regrid(&m, q, &mut flags);
        self.times.regrid_s += t.elapsed().as_secs_f64();
        regridded?;
        Ok(Estimate {
            t: s.t,
            moments: m,
            log_evidence,
            cells: st.cells,
            flags,
            innovation: st.innovation,
            offset,
        })
    }

    /// The step's process noise: its odometry covariance (zero when it has none) plus
    /// `noise.odometry_sigma²` on the diagonal; an error for a non-finite odometry.
    fn process_noise(&self, s: &Step) -> Result<[[f64; 2]; 2]> {
        let sig = self.cfg.noise.odometry_sigma;
        let q0 = s.q.unwrap_or([[0.0; 2]; 2]);
        if !(q0.iter().flatten().all(|v| v.is_finite()) && s.shift.iter().all(|v| v.is_finite())) {
            return Err(Error::invalid(
                "filter step",
                format!(
                    "t = {} s: odometry {:?} m, covariance {:?} m² must be finite",
                    s.t, s.shift, q0
                ),
            ));
        }
        Ok([
            [q0[0][0] + sig * sig, q0[0][1]],
            [q0[1][0], q0[1][1] + sig * sig],
        ])
    }

    /// Predict, update and estimate: as one call where the backend runs them as one
    /// submission (the GPU), else predict and update stage by stage (timed per stage
    /// for `--profile`), leaving the estimate to [`Filter::final_moments`].
    fn run_stages(
        &mut self,
        pred: Option<&Prediction>,
        meas: Option<&Measurement>,
    ) -> Result<StageResults> {
        let be = &mut self.backend;
        if be.prefers_fused_step() {
            let o = timed(&mut self.times.fused_s, || be.run_step(pred, meas))?;
            return Ok(StageResults {
                lost: o.lost,
                update: o.update,
                moments: Some(o.moments),
            });
        }
        let lost = match pred {
            Some(p) => Some(timed(&mut self.times.predict_s, || {
                be.predict(p.shift, p.q, p.method)
            })?),
            None => None,
        };
        let update = match meas {
            Some(m) => Some(timed(&mut self.times.update_s, || be.update(m))?),
            None => None,
        };
        Ok(StageResults {
            lost,
            update,
            moments: None,
        })
    }

    /// Flags what the update `out` of `meas` says (a large innovation, a skipped
    /// update) and re-acquires on a large innovation when `grid.reacquire` is on;
    /// returns the log-evidence of the update that was applied, if one was.
    fn after_update(
        &mut self,
        meas: &Measurement,
        mut out: UpdateOutcome,
        st: &mut StepState,
    ) -> Result<Option<f64>> {
        if out.max_log_likelihood < LARGE_INNOVATION_LOG_LIKELIHOOD {
            st.flags.insert(Flags::LARGE_INNOVATION);
            if self.cfg.grid.reacquire && out.applied {
                out = self.reacquire(meas, st)?;
            }
        }
        if out.applied {
            st.innovation = Some(-2.0 * out.max_log_likelihood);
            Ok(Some(out.log_evidence))
        } else {
            st.flags.insert(Flags::UPDATE_SKIPPED);
            Ok(None)
        }
    }

    /// No cell with mass explains the reading within 5σ: the posterior has most likely
    /// locked onto a wrong mode. Re-acquires around the current estimate with
    /// [`REACQUIRE_SPREAD`] times the prior's spread and applies `meas` again.
    fn reacquire(&mut self, meas: &Measurement, st: &mut StepState) -> Result<UpdateOutcome> {
        let mean = match st.moments {
            Some(m) => m.mean,
            None => self.backend.estimate()?.mean,
        };
        let [px, py] = self.prior.sigma;
        let (sx, sy) = (REACQUIRE_SPREAD * px, REACQUIRE_SPREAD * py);
        let span = self.cfg.grid.span_sigma;
        let spacing = self.cfg.grid.spacing;
        let g = sized_grid(
            &self.cfg.grid,
            mean,
            span * sx,
            span * sy,
            [spacing, spacing],
            0.0,
            &mut st.flags,
        )?;
        let meas = match &mut self.alt {
            Some(a) => {
                if let Some(m) = st.moments {
                    a.reacquired(m.mean, m.cov);
                }
                a.measurement(meas.terrain_height_m, &mut self.backend)?
            }
            None => *meas,
        };
        self.backend
            .set_density(g, &gaussian_density(&g, mean, sx, sy))?;
        st.cells = g.len();
        let be = &mut self.backend;
        let out = timed(&mut self.times.update_s, || be.update(&meas))?;
        let out = match &self.alt {
            Some(a) => a.correct(out),
            None => out,
        };
        st.moments = None;
        st.flags.insert(Flags::REACQUIRED);
        Ok(out)
    }

    /// The step's moments: those the stages returned, else estimated now (timed); an
    /// error when they are not finite.
    fn final_moments(&mut self, moments: Option<Moments>, t: f64) -> Result<Moments> {
        let be = &mut self.backend;
        let m = match moments {
            Some(m) => m,
            None => timed(&mut self.times.estimate_s, || be.estimate())?,
        };
        if !(m
            .mean
            .iter()
            .chain(m.cov.iter().flatten())
            .all(|v| v.is_finite()))
        {
            return Err(Error::Numerical {
                stage: "estimate".into(),
                why: format!("non-finite moments at t = {t} s"),
            });
        }
        Ok(m)
    }

    /// Re-grids from the moments when the policy in the module docs says so.
    fn maybe_regrid(&mut self, m: &Moments, q: [[f64; 2]; 2], flags: &mut Flags) -> Result<()> {
        let g = *self.backend.grid();
        let border = flags.contains(Flags::BORDER_MASS);
        let Some(mut plan) = RegridPlan::new(&self.cfg.grid, &g, m, q, border) else {
            return Ok(());
        };
        // A shrink that would cut off a weak mode holding more than SHRINK_MAX_CUT of the
        // mass is refused (the axes keep their span).
        if plan.want_x < plan.have_x || plan.want_y < plan.have_y {
            let keep = Grid {
                center: m.mean,
                ..plan.probe
            };
            if self.shrink_allowed(&keep, plan.want_x, plan.want_y)? {
                plan.regrow = true;
            } else {
                plan.want_x = plan.want_x.max(plan.have_x);
                plan.want_y = plan.want_y.max(plan.have_y);
            }
        }
        let gc = &self.cfg.grid;
        let [sx, sy] = plan.spacing;
        let (sx, sy) = if gc.adaptive {
            within_budget(
                sx,
                sy,
                plan.want_x,
                plan.want_y,
                self.cell_budget,
                gc.spacing,
            )
        } else {
            (sx, sy)
        };
        let new = sized_grid(
            gc,
            m.mean,
            plan.want_x,
            plan.want_y,
            [sx, sy],
            plan.rotation,
            flags,
        )?;
        // Respace only for a change of more than RESPACE_RATIO either way (each re-grid
        // re-samples the density, which blurs it a little).
        let ratio = |a: f64, b: f64| (a / b).max(b / a);
        let respace = gc.adaptive
            && (ratio(new.dx, g.dx) > RESPACE_RATIO || ratio(new.dy, g.dy) > RESPACE_RATIO);
        if !(plan.regrow || respace) {
            return Ok(());
        }
        self.backend.regrid(new)?;
        flags.insert(Flags::REGRIDDED);
        Ok(())
    }

    /// Whether a shrink to ±`want_x` × ±`want_y` around `keep`'s centre (in its axes)
    /// may go ahead: it cuts off at most [`SHRINK_MAX_CUT`] of the mass. Checked at
    /// most every [`SHRINK_HOLD_STEPS`] steps, as it reads the whole density; a step in
    /// between, and a refusal, hold the grid.
    fn shrink_allowed(&mut self, keep: &Grid, want_x: f64, want_y: f64) -> Result<bool> {
        if self.shrink_hold > 0 {
            self.shrink_hold -= 1;
            return Ok(false);
        }
        let cut = self.backend.mass_outside(keep, want_x, want_y)?;
        if cut > SHRINK_MAX_CUT {
            self.shrink_hold = SHRINK_HOLD_STEPS;
            return Ok(false);
        }
        Ok(true)
    }
}

/// What the stages of a step returned ([`Filter::run_stages`]).
struct StageResults {
    /// The prediction's lost mass, when one ran.
    lost: Option<f64>,
    /// The update's outcome, when there was a measurement.
    update: Option<UpdateOutcome>,
    /// The moments, when the stages ran fused (they are then already known).
    moments: Option<Moments>,
}

/// What a step has found so far, updated as it goes.
struct StepState {
    flags: Flags,
    /// Cells of the grid the update ran on.
    cells: usize,
    /// The current density's moments, when known without another estimate.
    moments: Option<Moments>,
    /// `−2 ℓ_max` of the update that was applied.
    innovation: Option<f64>,
}

/// What a re-grid would be (the policy of the module docs), before the shrink check
/// and the cell budget.
struct RegridPlan {
    /// The axes of the new grid (rad).
    rotation: f64,
    /// The current grid turned to `rotation`.
    probe: Grid,
    /// Spacings (m) along the new grid's x and y axes for the predictive σ.
    spacing: [f64; 2],
    /// Half-spans (m, new grid axes) the new grid should cover.
    want_x: f64,
    want_y: f64,
    /// Half-spans (m) of the current grid.
    have_x: f64,
    have_y: f64,
    /// Whether the grid is re-gridded whatever its spacing (border mass, growth,
    /// rotation, or an accepted shrink).
    regrow: bool,
}

impl RegridPlan {
    /// The plan for grid `g` and the posterior moments `m` with one step of process
    /// noise `q` (`border`: the border mass was over its threshold); `None` when no
    /// re-grid is due and the grid is not adaptive.
    fn new(
        gc: &GridConfig,
        g: &Grid,
        m: &Moments,
        q: [[f64; 2]; 2],
        border: bool,
    ) -> Option<RegridPlan> {
        let rotation = if gc.rotate {
            0.5 * (2.0 * m.cov[0][1]).atan2(m.cov[0][0] - m.cov[1][1])
        } else {
            g.rotation_rad
        };
        // Posterior plus one step of process noise, in the axes of the new grid.
        let probe = Grid {
            rotation_rad: rotation,
            ..*g
        };
        let c = probe.cov_to_grid([
            [m.cov[0][0] + q[0][0], m.cov[0][1] + q[0][1]],
            [m.cov[1][0] + q[1][0], m.cov[1][1] + q[1][1]],
        ]);
        let (sd_x, sd_y) = (c[0][0].max(0.0).sqrt(), c[1][1].max(0.0).sqrt());
        let (sx, sy) = (target_spacing(gc, sd_x), target_spacing(gc, sd_y));
        let min_points = ((gc.min_cells - 1) / 2) as f64;
        let want_x = (gc.span_sigma * sd_x).max(min_points * sx);
        let want_y = (gc.span_sigma * sd_y).max(min_points * sy);
        let (hx, hy) = g.half();
        let (have_x, have_y) = (hx as f64 * g.dx, hy as f64 * g.dy);
        // Shrink only when far too large, and at most by half per re-grid, so that a
        // weak second mode is not cut off while the posterior is still multimodal;
        // grow as soon as the grid is too small; on border mass re-centre without
        // shrinking.
        let shrink = |have: f64, want: f64| have > SHRINK_WHEN_OVER * want;
        let grow = |have: f64, want: f64| have < GROW_WHEN_UNDER * want;
        let rotated = gc.rotate && turns_to(g, m, rotation);
        let grows = grow(have_x, want_x) || grow(have_y, want_y);
        let shrinks = shrink(have_x, want_x) || shrink(have_y, want_y);
        // A re-grid for the spans (or the axes) is due; an adaptive grid may also be
        // due for a new spacing alone, decided once the spans are known.
        let span_due = border || shrinks || grows || rotated;
        if !(span_due || gc.adaptive) {
            return None;
        }
        // A shrink (at most by half) only when the span itself is due and not on border
        // mass; otherwise the span never falls below what the grid has.
        let half = |have: f64, want: f64| {
            if span_due && !border {
                want.max(SHRINK_MAX_STEP * have)
            } else {
                want.max(have)
            }
        };
        Some(RegridPlan {
            rotation,
            probe,
            spacing: [sx, sy],
            want_x: half(have_x, want_x),
            want_y: half(have_y, want_y),
            have_x,
            have_y,
            regrow: border || grows || rotated,
        })
    }
}

/// Whether a grid `g` re-gridded to `rotation` (the principal axes of the moments `m`)
/// turns far enough to be worth a re-sampling: by more than [`ROTATE_MIN_RAD`], with a
/// posterior anisotropic enough ([`ANISOTROPY_RATIO`]) to have axes at all.
fn turns_to(g: &Grid, m: &Moments, rotation: f64) -> bool {
    // Axes are defined modulo π; an almost isotropic posterior has no axes at all.
    let d = (rotation - g.rotation_rad + std::f64::consts::FRAC_PI_2)
        .rem_euclid(std::f64::consts::PI)
        - std::f64::consts::FRAC_PI_2;
    let (tr, det) = (
        m.cov[0][0] + m.cov[1][1],
        m.cov[0][0] * m.cov[1][1] - m.cov[0][1] * m.cov[0][1],
    );
    let disc = (0.25 * tr * tr - det).max(0.0).sqrt();
    let anisotropic = 0.5 * tr + disc > ANISOTROPY_RATIO * (0.5 * tr - disc).max(1e-300);
    anisotropic && d.abs() > ROTATE_MIN_RAD
}

/// The spacing an adaptive grid wants along an axis whose predictive σ is `sd` (m):
/// `sd / sigma_cells` within [`min_spacing`, `spacing`]; `spacing` when not adaptive.
/// (A cell of width s adds s²/12 to the variance of the cell-integrated diffusion
/// kernel per step and quantises the estimate by s/√12; at s = σ/4 that is σ²/192.)
fn target_spacing(gc: &GridConfig, sd: f64) -> f64 {
    if gc.adaptive && sd.is_finite() {
        (sd / gc.sigma_cells).clamp(gc.min_spacing, gc.spacing)
    } else {
        gc.spacing
    }
}

/// Spacings (m) no finer than those that cover ±`half_x` × ±`half_y` with about
/// `budget` cells: both scaled by the same factor ≥ 1, and when one axis reaches
/// `coarsest` (beyond which `grid.max_cells` takes over in [`sized_grid`]) the other
/// takes the rest of the budget, so that a grid held wide by a weak mode costs no more
/// per step than the prior's grid. (Odd counts round each axis up by at most 2 points.)
fn within_budget(
    sx: f64,
    sy: f64,
    half_x: f64,
    half_y: f64,
    budget: u64,
    coarsest: f64,
) -> (f64, f64) {
    let n = |h: f64, s: f64| 2.0 * h / s + 1.0;
    let b = budget as f64;
    if n(half_x, sx) * n(half_y, sy) <= b {
        return (sx, sy);
    }
    let (cx, cy) = (coarsest.max(sx), coarsest.max(sy));
    let f = (n(half_x, sx) * n(half_y, sy) / b).sqrt();
    let (mut ax, mut ay) = ((sx * f).min(cx), (sy * f).min(cy));
    // Points per axis the budget leaves for one axis given the other's count.
    let fill = |h: f64, other_n: f64, s_min: f64, cap: f64| -> f64 {
        let pts = (b / other_n - 1.0).max(1e-9);
        (2.0 * h / pts).max(s_min).min(cap)
    };
    if ax >= cx && ay < cy {
        ay = fill(half_y, n(half_x, ax), sy, cy);
    } else if ay >= cy && ax < cx {
        ax = fill(half_x, n(half_y, ay), sx, cx);
    }
    (ax, ay)
}

/// A grid centred on `center` covering ±`want_x` × ±`want_y` (m, grid axes) at the
/// spacings `spacing` (m, along the grid's x and y axes), or at the smallest coarser
/// ones (both scaled alike) that respect `grid.max_cells` (flagging
/// [`Flags::COARSENED`]).
fn sized_grid(
    gc: &GridConfig,
    center: [f64; 2],
    want_x: f64,
    want_y: f64,
    spacing: [f64; 2],
    rotation: f64,
    flags: &mut Flags,
) -> Result<Grid> {
    if !(want_x.is_finite() && want_y.is_finite()) {
        return Err(Error::Numerical {
            stage: "re-grid".into(),
            why: format!("the grid would need a span of ±{want_x} × ±{want_y} m"),
        });
    }
    let [mut sx, mut sy] = spacing;
    let mut nx = Grid::odd_count(want_x, sx);
    let mut ny = Grid::odd_count(want_y, sy);
    let mut tries = 0;
    while nx.saturating_mul(ny) > gc.max_cells {
        let f = (nx.saturating_mul(ny) as f64 / gc.max_cells as f64)
            .sqrt()
            .max(1.0)
            * COARSEN_MARGIN;
        sx *= f;
        sy *= f;
        nx = Grid::odd_count(want_x, sx);
        ny = Grid::odd_count(want_y, sy);
        flags.insert(Flags::COARSENED);
        tries += 1;
        if tries > COARSEN_MAX_ROUNDS {
            return Err(Error::TooLarge {
                what: format!("a grid of ±{want_x:.0} × ±{want_y:.0} m"),
                needed: nx.saturating_mul(ny),
                limit: gc.max_cells,
                hint: "raise grid.max_cells".into(),
            });
        }
    }
    Grid::new(nx as usize, ny as usize, sx, sy, center, rotation)
}

#[cfg(test)]
mod tests {
    use super::probe_memory;

    /// A cap whose grid cannot be allocated is an error naming `grid.max_cells` and the
    /// memory, not an abort.
    #[test]
    fn unallocatable_max_cells_is_an_error() {
        assert!(probe_memory(4096).is_ok());
        let e = probe_memory(1 << 60).unwrap_err().to_string();
        assert!(e.contains("grid.max_cells") && e.contains("GiB"), "{e}");
    }
}
