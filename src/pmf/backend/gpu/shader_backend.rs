//! [`ShaderBackend`]: the filter's [`Backend`] contract run as the shader pipeline on an
//! [`Engine`] (f64 host logic that turns each stage into [`Op`] lists for the f32
//! shaders and their read-backs into f64 results), and its two instances:
//! [`GpuBackend`] on wgpu and [`PortBackend`] on the shaders' CPU twins.
//!
//! The numerics (what is f32 on the device and f64 on the host), the diffusion methods
//! and the round trips per stage are described in the [folder docs](super).

use super::context::GpuContext;
use super::engine::{self, Engine, Op, Readback, Slot};
use super::error::GpuError;
use super::params::*;
use super::port::PortEngine;
use super::wgpu_engine::WgpuEngine;
use crate::error::{Error, Result};
use crate::pmf::altimetry::LikelihoodTerms;
use crate::pmf::backend::{
    Backend, DeviceClass, DiffusionMethod, Measurement, Moments, Prediction, StepOutcome,
    UpdateOutcome, BORDER_CELLS,
};
use crate::pmf::grid::{dem_affine, Grid};
use crate::pmf::kernel;
use crate::terrain::Dem;
use std::sync::Arc;

/// The GPU backend: the shader pipeline on a wgpu device.
pub type GpuBackend = ShaderBackend<WgpuEngine>;
/// The same host logic over the shaders' CPU twins ([`PortEngine`]: line-by-line f32
/// CPU versions of the WGSL shaders, used by tests; no adapter needed).
pub type PortBackend = ShaderBackend<PortEngine>;

/// The backend that runs the filter as the shader pipeline on an engine `E`: the same
/// host logic and the same [`Op`] lists whether `E` is wgpu ([`GpuBackend`]) or the
/// shaders' CPU twins ([`PortBackend`]), so the two can be compared op by op. Every
/// density value is f32 on the engine; positions, moments and the log-evidence are
/// formed on the host in f64 (see the [folder docs](super)).
pub struct ShaderBackend<E: Engine> {
    engine: E,
    grid: Grid,
    /// The slot holding the density (the other one is scratch).
    density_slot: Slot,
    dem: Option<Arc<Dem>>,
    dem_ref_m: f64,
    /// The reduced moments of the current density on the current grid, when the last
    /// submission computed them (after an update or a re-grid, which append the
    /// moment passes to their own submission): [`Backend::estimate`] then costs no
    /// round trip, and the next prediction takes its mass before the convolution from
    /// `s0` instead of a sum pass. `None` once the density changes otherwise.
    moments: Option<MomentPartial>,
    /// The updates' offset plane and outlier component (default: none).
    terms: LikelihoodTerms,
}

/// A prediction whose ops are queued: what its lost mass needs from the read-back.
#[derive(Debug, Clone, Copy)]
struct PendingPredict {
    /// Σ p before the convolution when known (the last moments' `s0`); else the ops
    /// include a sum pass into `scalars[SUM_BEFORE]`.
    before: Option<f32>,
}

impl GpuBackend {
    /// A backend on the process-wide shared device of the adapter whose name contains
    /// `adapter` (case-insensitive), or of the best adapter when `None` (see
    /// [`GpuContext::shared`]). Errors when no adapter exists or none matches.
    pub fn shared(adapter: Option<&str>) -> Result<Self> {
        Self::new(GpuContext::shared(adapter)?)
    }

    /// A backend on `ctx`'s device (buffers are per backend, pipelines per device).
    pub fn new(ctx: Arc<GpuContext>) -> Result<Self> {
        ShaderBackend::with_engine(WgpuEngine::new(ctx)?)
    }
}

impl PortBackend {
    /// The backend over the shaders' CPU twins, with the WebGPU default limits.
    pub fn new() -> Self {
        ShaderBackend::with_engine(PortEngine::default())
            .expect("a 3×3 grid fits the default limits")
    }
}

impl Default for PortBackend {
    fn default() -> Self {
        Self::new()
    }
}

/// Whether a prediction with `method` runs the separable passes (else `conv2d`), for a
/// covariance that is `diagonal` in grid axes with standard deviations `(sx, sy)` and
/// kernel radii `(rx, ry)` cells. `Separable` is refused for a correlated covariance
/// or beyond [`GPU_SEPARABLE_TILE_RADIUS`].
fn uses_separable(
    method: DiffusionMethod,
    diagonal: bool,
    (sx, sy): (f64, f64),
    (rx, ry): (usize, usize),
) -> Result<bool> {
    Ok(match method {
        DiffusionMethod::Auto => {
            diagonal && rx <= GPU_SEPARABLE_TILE_RADIUS && ry <= GPU_SEPARABLE_TILE_RADIUS
        }
        DiffusionMethod::Separable => {
            if !diagonal {
                return Err(Error::invalid(
                    "diffusion method `separable`",
                    "the process noise is correlated in grid axes; use `fft` or `auto`",
                ));
            }
            if rx.max(ry) > GPU_SEPARABLE_TILE_RADIUS {
                return Err(Error::TooLarge {
                    what: format!(
                        "a separable GPU diffusion kernel (σ = {sx:.2} × {sy:.2} cells, radius {rx} × {ry})"
                    ),
                    needed: (2 * rx.max(ry) + 1) as u64,
                    limit: (2 * GPU_SEPARABLE_TILE_RADIUS + 1) as u64,
                    hint: format!("the separable shaders take at most {GPU_SEPARABLE_TILE_RADIUS} taps per side; increase grid.spacing or use --backend cpu"),
                });
            }
            true
        }
        DiffusionMethod::Fft | DiffusionMethod::Direct => false,
    })
}

/// The parameters of a convolution pass over an `nx × ny` grid with radii `rx`, `ry`
/// and its taps from `tap_offset`.
fn conv_params(nx: u32, ny: u32, rx: usize, ry: usize, tap_offset: usize) -> ConvParams {
    ConvParams {
        nx,
        ny,
        rx: rx as u32,
        ry: ry as u32,
        tap_offset: tap_offset as u32,
        _pad0: 0,
        _pad1: 0,
        _pad2: 0,
    }
}

/// Splits `x` into an integer base (clamped to ±2³⁰) and the f32 remainder.
fn split(x: f64) -> (i32, f32) {
    let lim = (1u64 << 30) as f64;
    let b = x.floor().clamp(-lim, lim);
    (b as i32, (x - b) as f32)
}

impl<E: Engine> ShaderBackend<E> {
    /// A backend over `engine`, holding a uniform 3×3 density until
    /// [`Backend::set_density`].
    pub fn with_engine(engine: E) -> Result<Self> {
        let grid = Grid::new(3, 3, 1.0, 1.0, [0.0, 0.0], 0.0)?;
        let mut b = ShaderBackend {
            engine,
            grid,
            density_slot: Slot::A,
            dem: None,
            dem_ref_m: 0.0,
            moments: None,
            terms: LikelihoodTerms::default(),
        };
        b.set_density(grid, &[1.0; 9])?;
        Ok(b)
    }

    /// The engine (tests run single ops on it).
    pub fn engine_mut(&mut self) -> &mut E {
        &mut self.engine
    }

    /// The slot currently holding the density.
    pub fn density_slot(&self) -> Slot {
        self.density_slot
    }

    /// The reference height subtracted from the DEM and the measurements (m).
    pub fn dem_reference_m(&self) -> f64 {
        self.dem_ref_m
    }

    /// Workgroups for `items` work items of WG each: one per WG items up to the
    /// engine's [`EngineLimits::target_groups`] (grid-stride loops do the rest).
    fn groups(&self, items: u64) -> u32 {
        let l = self.engine.limits();
        let max = l.target_groups.clamp(1, l.max_groups.max(1)) as u64;
        items.div_ceil(WG as u64).clamp(1, max) as u32
    }

    /// Workgroups for an element-wise pass over `n` cells, which takes them a quad
    /// (4 cells, one vec4 load) per invocation and iteration: [`Self::groups`] of
    /// ⌈n / 4⌉ items.
    fn quad_groups(&self, n: usize) -> u32 {
        self.groups(n.div_ceil(4) as u64)
    }

    /// Refuses, before allocating, a grid beyond the storage-binding limit: its density
    /// and its scratch share one binding ([`EngineLimits::max_grid_cells`]).
    fn check_grid(&self, g: &Grid) -> Result<()> {
        let l = self.engine.limits();
        let needed = g.len() as u64;
        if needed > l.max_grid_cells() {
            return Err(Error::TooLarge {
                what: format!(
                    "a {}×{} grid on the GPU ({}; its density and scratch, f32, in one storage binding of at most {} bytes, the adapter's max_storage_buffer_binding_size)",
                    g.nx,
                    g.ny,
                    self.engine.name(),
                    l.max_storage_binding_bytes
                ),
                needed,
                limit: l.max_grid_cells(),
                hint: "reduce grid.max_cells or grid.span_sigma, increase grid.spacing, or use --backend cpu".into(),
            });
        }
        Ok(())
    }

    fn moment_params(g: &Grid) -> MomentParams {
        let (hx, hy) = g.half();
        MomentParams {
            nx: g.nx as u32,
            ny: g.ny as u32,
            hx: hx as u32,
            hy: hy as u32,
            border: BORDER_CELLS as u32,
            _pad0: 0,
            _pad1: 0,
            _pad2: 0,
        }
    }

    /// The `loglik` parameters of measurement `m` on the current grid.
    pub fn loglik_params(&self, dem: &Dem, m: &Measurement) -> LoglikParams {
        let g = &self.grid;
        let aff = dem_affine(g, dem);
        let (hx, hy) = g.half();
        let cc = aff[0] + hx as f64 * aff[1] + hy as f64 * aff[2];
        let rc = aff[3] + hx as f64 * aff[4] + hy as f64 * aff[5];
        let (base_col, frac_col) = split(cc);
        let (base_row, frac_row) = split(rc);
        let (ci, cj) = (split_step(aff[1]), split_step(aff[2]));
        let (ri, rj) = (split_step(aff[4]), split_step(aff[5]));
        let (plane_c, plane_i, plane_j) = self.plane_params();
        LoglikParams {
            nx: g.nx as u32,
            ny: g.ny as u32,
            hx: hx as u32,
            hy: hy as u32,
            dem_cols: dem.cols() as u32,
            dem_rows: dem.rows() as u32,
            base_col,
            base_row,
            frac_col,
            frac_row,
            ci_hi: ci.0,
            ci_lo: ci.1,
            cj_hi: cj.0,
            cj_lo: cj.1,
            ri_hi: ri.0,
            ri_lo: ri.1,
            rj_hi: rj.0,
            rj_lo: rj.1,
            y: (m.terrain_height_m - self.dem_ref_m - plane_c) as f32,
            inv_2s2: (0.5 / (m.sigma_m * m.sigma_m)) as f32,
            plane_i: plane_i as f32,
            plane_j: plane_j as f32,
            log_c: self.terms.outlier.map_or(0.0, |o| o.log_c as f32),
            out_range: self.terms.outlier.map_or(0.0, |o| o.signed_range() as f32),
        }
    }

    /// The offset plane at the centre cell and its steps per cell along i and j (m);
    /// zeros without an offset.
    fn plane_params(&self) -> (f64, f64, f64) {
        if self.terms.plane == Default::default() {
            return (0.0, 0.0, 0.0);
        }
        let (b00, bi, bj) = self.terms.plane.on_grid(&self.grid);
        let (hx, hy) = self.grid.half();
        (b00 + hx as f64 * bi + hy as f64 * bj, bi, bj)
    }

    /// The `regrid` parameters from the current grid onto `new`.
    pub fn regrid_params(&self, new: &Grid) -> RegridParams {
        let old = &self.grid;
        let (fic, fjc) = old.map_to_cell(new.center[0], new.center[1]);
        let (ex, ey) = old.axes();
        let (nex, ney) = new.axes();
        let dot = |a: [f64; 2], b: [f64; 2]| a[0] * b[0] + a[1] * b[1];
        let (base_i, frac_i) = split(fic);
        let (base_j, frac_j) = split(fjc);
        let (hx, hy) = new.half();
        let ai = split_step(dot(ex, nex) * new.dx / old.dx);
        let aj = split_step(dot(ex, ney) * new.dy / old.dx);
        let bi = split_step(dot(ey, nex) * new.dx / old.dy);
        let bj = split_step(dot(ey, ney) * new.dy / old.dy);
        RegridParams {
            nx: new.nx as u32,
            ny: new.ny as u32,
            hx: hx as u32,
            hy: hy as u32,
            old_nx: old.nx as u32,
            old_ny: old.ny as u32,
            base_i,
            base_j,
            frac_i,
            frac_j,
            ai_hi: ai.0,
            ai_lo: ai.1,
            aj_hi: aj.0,
            aj_lo: aj.1,
            bi_hi: bi.0,
            bi_lo: bi.1,
            bj_hi: bj.0,
            bj_lo: bj.1,
            _pad0: 0,
            _pad1: 0,
        }
    }

    /// Σ p of `src` into `scalars[out]`.
    fn sum_ops(&self, src: Slot, n: usize, out: u32) -> [Op; 2] {
        let groups = self.quad_groups(n);
        [
            Op::sum(
                SumParams {
                    n: n as u32,
                    _pad0: 0,
                    _pad1: 0,
                    _pad2: 0,
                },
                src,
                groups,
            ),
            Op::reduce_sum(reduce_params(groups, out)),
        ]
    }

    fn normalize_op(&self, data: Slot, n: usize, sum_index: u32) -> Op {
        Op::normalize(
            NormParams {
                n: n as u32,
                sum_index,
                guard_index: NONE,
                min_sum: 0.0,
            },
            data,
            self.quad_groups(n),
        )
    }

    /// The moment passes of the density in `src` on grid `g` into [`Resource::Moments`](engine::Resource::Moments).
    fn moment_ops(&self, g: &Grid, src: Slot) -> [Op; 2] {
        let groups = self.quad_groups(g.len());
        [
            Op::moments(Self::moment_params(g), src, groups),
            Op::reduce_moments(reduce_params(groups, 0)),
        ]
    }

    /// The update's ops on the current grid: ℓ into the scratch slot with the two
    /// maxima, the two candidate sums, the posterior (chosen on the GPU by
    /// `update_mode`: max-ℓ shift, ln p shift, or the density carried over), then its
    /// moments. Five dispatches plus two, whatever the outcome.
    fn update_ops(&self, lp: LoglikParams) -> Vec<Op> {
        let n = self.grid.len();
        let groups = self.groups(n as u64);
        let quads = self.quad_groups(n);
        let (cur, other) = (self.density_slot, self.density_slot.other());
        let mut ops = vec![
            Op::loglik(lp, cur, other, groups),
            Op::reduce_max(reduce_params(groups, slot::MAX_LL)),
            Op::weight(
                WeightParams {
                    n: n as u32,
                    shift_index: slot::MAX_LL,
                    _pad0: 0,
                    _pad1: 0,
                },
                cur,
                other,
                quads,
            ),
            Op::reduce_sum2(reduce_params(quads, slot::UPDATE_SUM)),
            Op::posterior(
                PosteriorParams {
                    n: n as u32,
                    shift_index: slot::MAX_LL,
                    sum_index: slot::UPDATE_SUM,
                    _pad0: 0,
                },
                cur,
                other,
                quads,
            ),
        ];
        ops.extend(self.moment_ops(&self.grid, other));
        ops
    }

    /// Queues an update: returns its ops and commits the state they produce (the
    /// posterior, or the carried-over density, is in the other slot afterwards).
    fn begin_update(&mut self, m: &Measurement) -> Result<Vec<Op>> {
        let dem = self
            .dem
            .clone()
            .ok_or_else(|| Error::invalid("update", "no terrain set"))?;
        crate::pmf::backend::validate_measurement(m)?;
        let ops = self.update_ops(self.loglik_params(&dem, m));
        self.density_slot = self.density_slot.other();
        self.moments = None;
        Ok(ops)
    }

    /// The outcome of an update from its read-back (the GPU's choice, replayed with the
    /// port of `update_mode`); the log-evidence `shift + ln S − ½ ln(2πσ²)` in f64.
    fn end_update(&mut self, m: &Measurement, rb: &Readback) -> UpdateOutcome {
        self.moments = Some(rb.moments);
        let sc = &rb.scalars;
        let (m0, m1) = (
            sc[slot::MAX_LL as usize],
            sc[slot::MAX_LL_PLUS_LN_P as usize],
        );
        let (s0, s1) = (
            sc[slot::UPDATE_SUM as usize],
            sc[slot::UPDATE_SUM_LN_P as usize],
        );
        let norm_term = 0.5 * (2.0 * std::f64::consts::PI * m.sigma_m * m.sigma_m).ln();
        let max_log_likelihood = if m0 > NO_LL {
            m0 as f64
        } else {
            f64::NEG_INFINITY
        };
        let (shift, sum) = match update_mode(m0, m1, s0, s1) {
            0 => (m0, s0),
            1 => (m1, s1),
            _ => {
                return UpdateOutcome {
                    applied: false,
                    log_evidence: f64::NEG_INFINITY,
                    max_log_likelihood,
                }
            }
        };
        UpdateOutcome {
            applied: true,
            log_evidence: shift as f64 + (sum as f64).ln() - norm_term,
            max_log_likelihood,
        }
    }

    /// Queues a prediction: checks the inputs, writes the taps, returns the ops
    /// (none for a zero covariance: a translation only) and commits the grid and slot
    /// they produce.
    fn begin_predict(
        &mut self,
        shift: [f64; 2],
        q: [[f64; 2]; 2],
        method: DiffusionMethod,
    ) -> Result<(Vec<Op>, Option<PendingPredict>)> {
        let c = crate::pmf::backend::noise_in_cells(&self.grid, shift, q)?;
        let diagonal = kernel::is_diagonal(c);
        let (sx, sy) = (c[0][0].sqrt(), c[1][1].sqrt());
        let (rx, ry) = (kernel::radius(sx), kernel::radius(sy));
        let separable = uses_separable(method, diagonal, (sx, sy), (rx, ry))?;
        let new_grid = self.grid.translated(shift);
        if diagonal && rx == 0 && ry == 0 {
            // Zero diffusion: the kernel is the identity; translation is exact and free.
            // The moments (in cells from the centre cell) stay those of the density.
            self.grid = new_grid;
            return Ok((Vec::new(), None));
        }
        let n = self.grid.len();
        // The mass before is the last moments' s0 when they are of this density (the
        // usual case: the filter estimates after every update); else a sum pass.
        let before = self.moments.map(|m| m.s0);
        let mut ops: Vec<Op> = Vec::new();
        if before.is_none() {
            ops.extend(self.sum_ops(self.density_slot, n, slot::SUM_BEFORE));
        }
        let s = if separable {
            self.separable_ops((sx, sy), (rx, ry), &mut ops)?
        } else {
            self.conv2d_ops(c, (sx, sy), &mut ops)?
        };
        ops.extend(self.sum_ops(s, n, slot::SUM_AFTER));
        ops.push(self.normalize_op(s, n, slot::SUM_AFTER));
        self.grid = new_grid;
        self.density_slot = s;
        self.moments = None;
        Ok((ops, Some(PendingPredict { before })))
    }

    /// Writes the 1-D kernels of standard deviations `(sx, sy)` cells (radii `(rx,
    /// ry)`) as the taps and appends the separable passes along x and y (each only for
    /// a non-zero radius) to `ops`, from the density's slot; returns the slot that holds
    /// the result.
    fn separable_ops(
        &mut self,
        (sx, sy): (f64, f64),
        (rx, ry): (usize, usize),
        ops: &mut Vec<Op>,
    ) -> Result<Slot> {
        let (nx, ny) = (self.grid.nx as u32, self.grid.ny as u32);
        let mut s = self.density_slot;
        let kx = kernel::gaussian_1d(sx);
        let ky = kernel::gaussian_1d(sy);
        let taps: Vec<f32> = kx.iter().chain(&ky).map(|&v| v as f32).collect();
        self.engine.write_taps(&taps)?;
        if rx > 0 {
            let tiles = (nx.div_ceil(WG) * ny) as u64;
            ops.push(Op::conv_x(
                conv_params(nx, ny, rx, 0, 0),
                s,
                s.other(),
                self.groups(tiles * WG as u64),
            ));
            s = s.other();
        }
        if ry > 0 {
            let tiles = (nx.div_ceil(CONV_Y_COLS) * ny.div_ceil(CONV_Y_ROWS)) as u64;
            ops.push(Op::conv_y(
                conv_params(nx, ny, ry, 0, kx.len()),
                s,
                s.other(),
                self.groups(tiles * WG as u64),
            ));
            s = s.other();
        }
        Ok(s)
    }

    /// Writes the 2-D kernel of covariance `c` (cells², standard deviations `(sx, sy)`)
    /// as the taps and appends the `conv2d` pass to `ops`, from the density's slot;
    /// returns the slot that holds the result. Refuses a kernel whose tile does not fit
    /// [`CONV2D_SHARED`].
    fn conv2d_ops(
        &mut self,
        c: [[f64; 2]; 2],
        (sx, sy): (f64, f64),
        ops: &mut Vec<Op>,
    ) -> Result<Slot> {
        let (nx, ny) = (self.grid.nx as u32, self.grid.ny as u32);
        let s = self.density_slot;
        let k = kernel::gaussian_2d(c);
        let need = (CONV2D_TILE as usize + 2 * k.rx) * (CONV2D_TILE as usize + 2 * k.ry);
        if need > CONV2D_SHARED {
            return Err(Error::TooLarge {
                what: format!(
                    "a 2-D GPU diffusion kernel of radius {} × {} cells (σ = {sx:.2} × {sy:.2} cells) and its 16×16 tile",
                    k.rx, k.ry
                ),
                needed: need as u64,
                limit: CONV2D_SHARED as u64,
                hint: "the conv2d shader stages (16 + 2rx)·(16 + 2ry) values in workgroup memory (radius 22 for a round kernel); increase grid.spacing or use --backend cpu".into(),
            });
        }
        let taps: Vec<f32> = k.taps.iter().map(|&v| v as f32).collect();
        self.engine.write_taps(&taps)?;
        let tiles = (nx.div_ceil(CONV2D_TILE) * ny.div_ceil(CONV2D_TILE)) as u64;
        ops.push(Op::conv2d(
            conv_params(nx, ny, k.rx, k.ry, 0),
            s,
            s.other(),
            self.groups(tiles * WG as u64),
        ));
        Ok(s.other())
    }

    /// The lost mass `(before − after) / before` of a queued prediction, from the
    /// read-back (`None`: a translation only, nothing lost).
    fn end_predict(p: Option<PendingPredict>, rb: Option<&Readback>) -> Result<f64> {
        let (Some(p), Some(rb)) = (p, rb) else {
            return Ok(0.0);
        };
        let before = p.before.unwrap_or(rb.scalars[slot::SUM_BEFORE as usize]) as f64;
        let after = rb.scalars[slot::SUM_AFTER as usize];
        if !sum_ok(after, 0.0) {
            return Err(Error::Numerical {
                stage: "predict".into(),
                why: "all probability mass left the grid".into(),
            });
        }
        Ok(((before - after as f64) / before).max(0.0))
    }

    /// [`Moments`] in the map frame (f64) from the reduced sums in cell units.
    fn moments_from(&self, r: MomentPartial) -> Result<Moments> {
        let g = self.grid;
        let n = g.len();
        let m = r.s0 as f64;
        if !(m > 0.0 && m.is_finite()) || r.imax as usize >= n {
            return Err(Error::Numerical {
                stage: "estimate".into(),
                why: format!("density mass is {m}"),
            });
        }
        // Cell units → metres along the grid axes, in f64.
        let (dx, dy) = (g.dx, g.dy);
        let (mu, mv) = (r.su as f64 / m, r.sv as f64 / m);
        let c = [
            [
                (r.suu as f64 / m - mu * mu) * dx * dx,
                (r.suv as f64 / m - mu * mv) * dx * dy,
            ],
            [
                (r.suv as f64 / m - mu * mv) * dx * dy,
                (r.svv as f64 / m - mv * mv) * dy * dy,
            ],
        ];
        let k = r.imax as usize;
        Ok(Moments {
            mean: g.offset_to_map(mu * dx, mv * dy),
            cov: g.cov_to_map(c),
            mode: g.cell_to_map(k % g.nx, k / g.nx),
            border_mass: r.border as f64 / m,
            mass: m,
        })
    }

    /// The `mass_outside` parameters of the current grid against `keep` (f64 on the
    /// host, f32 offsets of the grid's size on the device).
    pub fn mass_outside_params(&self, keep: &Grid, half_x: f64, half_y: f64) -> MassOutsideParams {
        let g = &self.grid;
        let (hx, hy) = g.half();
        let c = g.cell_to_map(hx, hy);
        let (u0, v0) = keep.map_to_offset(c[0], c[1]);
        let (ex, ey) = g.axes();
        let (kx, ky) = keep.axes();
        let dot = |a: [f64; 2], b: [f64; 2]| a[0] * b[0] + a[1] * b[1];
        MassOutsideParams {
            nx: g.nx as u32,
            ny: g.ny as u32,
            hx: hx as u32,
            hy: hy as u32,
            u0: u0 as f32,
            ui: (dot(ex, kx) * g.dx) as f32,
            uj: (dot(ey, kx) * g.dy) as f32,
            sx: (half_x + 0.5 * g.dx) as f32,
            v0: v0 as f32,
            vi: (dot(ex, ky) * g.dx) as f32,
            vj: (dot(ey, ky) * g.dy) as f32,
            sy: (half_y + 0.5 * g.dy) as f32,
        }
    }
}

fn reduce_params(n_partials: u32, out_index: u32) -> ReduceParams {
    ReduceParams {
        n_partials,
        out_index,
        _pad0: 0,
        _pad1: 0,
    }
}

/// Whether the `normalize` shader's guard passes for sum `s` (mirrors the WGSL).
fn sum_ok(s: f32, min_sum: f32) -> bool {
    s > min_sum && s < 3.0e38
}

// `!(x > y)` is deliberate throughout: it is also true for NaN.
#[allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool)]
impl<E: Engine> Backend for ShaderBackend<E> {
    fn name(&self) -> String {
        self.engine.name()
    }

    fn kind(&self) -> DeviceClass {
        self.engine.kind()
    }

    fn set_terrain(&mut self, dem: Arc<Dem>) -> Result<()> {
        if let Some(d) = &self.dem {
            if Arc::ptr_eq(d, &dem) {
                return Ok(());
            }
        }
        let l = self.engine.limits();
        let needed = dem.heights().len() as u64;
        if needed > l.max_values() {
            return Err(Error::TooLarge {
                what: format!(
                    "a {}×{} DEM on the GPU ({}; f32 posts in one storage binding of at most {} bytes, the adapter's max_storage_buffer_binding_size)",
                    dem.rows(),
                    dem.cols(),
                    self.engine.name(),
                    l.max_storage_binding_bytes
                ),
                needed,
                limit: l.max_values(),
                hint: "crop the DEM to the flight area (`Dem::crop`) or use --backend cpu".into(),
            });
        }
        self.dem_ref_m = self.engine.set_dem(&dem)?;
        self.dem = Some(dem);
        Ok(())
    }

    fn set_density(&mut self, grid: Grid, density: &[f64]) -> Result<()> {
        crate::pmf::backend::validate_density(&grid, density)?;
        let s: f64 = density.iter().sum();
        if !(s > 0.0 && s.is_finite()) {
            return Err(Error::invalid("density", "total mass must be > 0"));
        }
        self.check_grid(&grid)?;
        let inv = 1.0 / s;
        let v: Vec<f32> = density.iter().map(|&d| (d * inv) as f32).collect();
        self.engine.ensure_slot(self.density_slot, v.len())?;
        self.engine
            .ensure_slot(self.density_slot.other(), v.len())?;
        self.engine.write_slot(self.density_slot, &v)?;
        self.grid = grid;
        self.moments = None;
        Ok(())
    }

    fn grid(&self) -> &Grid {
        &self.grid
    }

    /// One submission (the update and the posterior's moments) and one read-back; the
    /// rare underflow fallback is chosen on the GPU (see `update_mode`).
    fn set_likelihood(&mut self, terms: &LikelihoodTerms) -> Result<()> {
        self.terms = *terms;
        Ok(())
    }

    fn update(&mut self, m: &Measurement) -> Result<UpdateOutcome> {
        let ops = self.begin_update(m)?;
        let rb = self.engine.run(&ops)?;
        Ok(self.end_update(m, &rb))
    }

    fn predict(
        &mut self,
        shift: [f64; 2],
        q: [[f64; 2]; 2],
        method: DiffusionMethod,
    ) -> Result<f64> {
        let (ops, pending) = self.begin_predict(shift, q, method)?;
        if ops.is_empty() {
            return Ok(0.0);
        }
        let rb = self.engine.run(&ops)?;
        Self::end_predict(pending, Some(&rb))
    }

    /// No round trip when the last update or re-grid computed the moments already.
    fn estimate(&mut self) -> Result<Moments> {
        let r = match self.moments {
            Some(r) => r,
            None => {
                let ops = self.moment_ops(&self.grid, self.density_slot);
                let r = self.engine.run(&ops)?.moments;
                self.moments = Some(r);
                r
            }
        };
        self.moments_from(r)
    }

    /// One submission and one read-back for predict + update + estimate, against two
    /// round trips stage by stage.
    fn prefers_fused_step(&self) -> bool {
        true
    }

    /// The whole step as one submission and one read-back of 68 bytes: the
    /// prediction's passes, the update's, and the moments of the result (none at all
    /// when nothing changed since the moments were last read).
    fn run_step(
        &mut self,
        prediction: Option<&Prediction>,
        measurement: Option<&Measurement>,
    ) -> Result<StepOutcome> {
        let mut ops = Vec::new();
        let mut pending = None;
        if let Some(p) = prediction {
            let (o, pp) = self.begin_predict(p.shift, p.q, p.method)?;
            ops.extend(o);
            pending = pp;
        }
        if let Some(m) = measurement {
            ops.extend(self.begin_update(m)?);
        } else if self.moments.is_none() {
            ops.extend(self.moment_ops(&self.grid, self.density_slot));
        }
        let rb = if ops.is_empty() {
            None
        } else {
            Some(self.engine.run(&ops)?)
        };
        let lost = match prediction {
            Some(_) => Some(Self::end_predict(pending, rb.as_ref())?),
            None => None,
        };
        let update = match (measurement, &rb) {
            (Some(m), Some(rb)) => Some(self.end_update(m, rb)),
            _ => None,
        };
        if let (None, Some(rb)) = (measurement, &rb) {
            self.moments = Some(rb.moments);
        }
        let r = self.moments.ok_or_else(|| {
            Error::from(GpuError::Misuse(
                "run_step: no moments after the step".into(),
            ))
        })?;
        Ok(StepOutcome {
            lost,
            update,
            moments: self.moments_from(r)?,
        })
    }

    /// Re-gridding, renormalisation and the new density's moments in one submission.
    fn regrid(&mut self, grid: Grid) -> Result<()> {
        self.check_grid(&grid)?;
        let n = grid.len();
        let dst = self.density_slot.other();
        self.engine.ensure_slot(dst, n)?;
        let mut ops = vec![Op::regrid(
            self.regrid_params(&grid),
            self.density_slot,
            dst,
            self.groups(n as u64),
        )];
        ops.extend(self.sum_ops(dst, n, slot::SUM_AFTER));
        ops.push(self.normalize_op(dst, n, slot::SUM_AFTER));
        ops.extend(self.moment_ops(&grid, dst));
        let rb = self.engine.run(&ops)?;
        if !sum_ok(rb.scalars[slot::SUM_AFTER as usize], 0.0) {
            return Err(Error::Numerical {
                stage: "regrid".into(),
                why: "the new grid does not overlap the density's support".into(),
            });
        }
        // The old density's buffer becomes scratch; it must hold the new grid too.
        self.engine.ensure_slot(self.density_slot, n)?;
        self.density_slot = dst;
        self.grid = grid;
        self.moments = Some(rb.moments);
        Ok(())
    }

    /// The f32 masses, widened to f64 and scaled in f64 to sum to 1 (the device's f32
    /// sum is 1 within ~1e-7; [`Moments::mass`] reports it unscaled).
    fn read_density(&mut self) -> Result<Vec<f64>> {
        let w = self
            .engine
            .read_words(engine::Resource::Slot(self.density_slot), self.grid.len())?;
        let mut v: Vec<f64> = w.into_iter().map(|b| f32::from_bits(b) as f64).collect();
        let s: f64 = v.iter().sum();
        if s > 0.0 && s.is_finite() {
            v.iter_mut().for_each(|x| *x /= s);
        }
        Ok(v)
    }

    /// On the device: one pass and a two-float reduction (`mass_outside.wgsl`), one
    /// round trip of 68 bytes instead of reading the density back. Offsets are f32
    /// relative to the grid's centre cell (error ~1e-7 of the grid's half-width), so
    /// only cells within that distance of the boundary may be classed differently
    /// from the f64 default.
    fn mass_outside(&mut self, keep: &Grid, half_x: f64, half_y: f64) -> Result<f64> {
        let p = self.mass_outside_params(keep, half_x, half_y);
        let groups = self.quad_groups(self.grid.len());
        let rb = self.engine.run(&[
            Op::mass_outside(p, self.density_slot, groups),
            Op::reduce_sum2(reduce_params(groups, slot::MASS_TOTAL)),
        ])?;
        let total = rb.scalars[slot::MASS_TOTAL as usize] as f64;
        let out = rb.scalars[slot::MASS_OUT as usize] as f64;
        Ok(if total > 0.0 && total.is_finite() {
            (out / total).clamp(0.0, 1.0)
        } else {
            0.0
        })
    }
}
