//! The GPU backend: the filter's stages as WGSL compute shaders on wgpu, in f32.
//!
//! # Layout
//!
//! - `shaders/*.wgsl` (crate root): one entry point per file plus `common.wgsl`;
//!   [`shaders`] is their table, one row per shader (source, bindings, uniform size,
//!   CPU port); [`params`] holds the Rust copies of their uniform structs.
//! - [`engine`]: the [`engine::Op`] list the host logic emits and the
//!   [`Engine`] trait that runs it, implemented by wgpu ([`device::WgpuEngine`]) and by
//!   the line-by-line f32 CPU ports of the shaders ([`port::PortEngine`]).
//! - [`F32Backend`] (this module): the [`Backend`] contract in f32 over any engine.
//!   [`GpuBackend`] is `F32Backend<WgpuEngine>`; [`PortBackend`] the same host
//!   logic over the CPU ports (used by tests without an adapter).
//! - [`device`]: adapter listing and selection, the process-wide shared device, and
//!   the pipelines (built once per device, labelled `vtrn.<shader>`).
//!
//! # Numerics (f32 on the device, f64 on the host)
//!
//! - Positions never reach a shader as map coordinates. The per-cell affine maps into
//!   DEM (col, row) and into old-grid cells are computed on the host in f64 and passed
//!   relative to the grid's **centre cell**: an integer base plus an f32 fraction and
//!   f32 steps per cell, so a shader adds numbers of the size of the grid's half-width.
//! - DEM heights are uploaded as f32 offsets from their mean (voids as a sentinel,
//!   [`dem_posts`]), the measurement likewise, so residuals keep ~1e-5 m resolution.
//!   The upload happens once per `Arc<Dem>` and device: the shared [`GpuContext`]
//!   keeps a small cache of uploaded DEMs, so every backend given the same `Arc` (one
//!   per Monte Carlo run, say) binds the same buffer.
//! - The update works in the log domain with a max shift: `w = p·exp(ℓ − m)`. If the
//!   f32 sum underflows (< 1e-20: the likely cells carry almost no mass) it is redone
//!   with `m' = max(ℓ + ln p)`, `w = exp(ℓ + ln p − m')`, exactly like the CPU backend.
//!   The log-evidence `m + ln S − ½ ln(2πσ²)` is formed on the host in f64 from the two
//!   read-back floats.
//! - Moments are accumulated in cell units relative to the centre cell (exact
//!   integers in f32) and scaled to metres and rotated to the map frame on the host in
//!   f64 (`mean = centre + R·(δ·mean offset)`). Reductions are two-pass trees
//!   (per-workgroup, then one workgroup), deterministic for a given grid.
//! - Relative f32 rounding of ~6e-8 per operation accumulates to the parity tolerances
//!   measured in `tests/it/gpu.rs`; with 1000 m innovations (ℓ ~ −7e4) the shifted
//!   `ℓ − m` keeps only ~1e-2 absolute accuracy, so extreme updates match the f64 CPU
//!   only to about 1 % per cell (they stay finite and normalised).
//!
//! # Diffusion methods on the GPU
//!
//! - `Auto`: separable passes (`conv_x`, `conv_y`) when the covariance is diagonal in
//!   grid axes and both kernels have at most [`GPU_SEPARABLE_TILE_RADIUS`] taps per
//!   side; else the direct 2-D kernel (`conv2d`).
//! - `Separable`: the separable passes; an error for a correlated covariance (as on the
//!   CPU) or beyond [`GPU_SEPARABLE_TILE_RADIUS`].
//! - `Fft` and `Direct`: both run the direct 2-D kernel convolution `conv2d` (the same
//!   zero-padded linear convolution the CPU's FFT and O(N²) paths compute; the GPU
//!   does not refuse `Direct` above `MAX_DIRECT_CELLS`).
//! - The 2-D kernel must fit one workgroup tile: `(16 + 2rx)·(16 + 2ry) ≤`
//!   [`CONV2D_SHARED`] (radius 22 cells for a round kernel, i.e. σ ≤ 3.6 cells); larger
//!   kernels are refused with [`Error::TooLarge`] naming the limit (use a coarser grid
//!   spacing or the CPU backend).
//! - A zero covariance is the identity: the grid is translated and nothing runs.
//!
//! # Limits
//!
//! The density and the DEM are single storage bindings: grids or DEMs beyond the
//! adapter's `max_storage_buffer_binding_size / 4` values are refused before any
//! allocation with [`Error::TooLarge`] naming that limit (128 MiB = 33 554 432 cells on
//! lavapipe and the WebGPU defaults). Dispatches use at most [`TARGET_GROUPS`]
//! workgroups (fewer if the adapter allows fewer) with grid-stride loops.

pub mod device;
pub mod engine;
mod error;
pub mod params;
pub mod port;
pub mod shaders;

use super::{
    Backend, DeviceClass, DiffusionMethod, Measurement, Moments, UpdateOutcome, BORDER_CELLS,
};
use crate::error::{Error, Result};
use crate::pmf::grid::{dem_affine, Grid};
use crate::pmf::kernel;
use crate::terrain::Dem;
use engine::{Engine, Op, Slot};
use params::*;
use std::sync::Arc;

pub use device::{adapters, AdapterReport, GpuContext, Transfers, WgpuEngine};
pub use engine::EngineLimits;
pub use error::{AdapterId, GpuError};
pub use params::{CONV2D_SHARED, GPU_SEPARABLE_TILE_RADIUS};
pub use port::PortEngine;

/// Workgroups per dispatch (at most): a few hundred keeps lavapipe's per-workgroup cost
/// (~7 µs) small while filling a real GPU's cores with 64 Ki invocations.
pub const TARGET_GROUPS: u32 = 256;

/// Below this f32 sum the update is redone with the `ln p` shift (see module docs).
pub const MIN_UPDATE_SUM: f32 = 1e-20;

/// The wgpu backend.
pub type GpuBackend = F32Backend<WgpuEngine>;
/// The same host logic over the shaders' CPU ports (no adapter needed).
pub type PortBackend = F32Backend<PortEngine>;

/// The [`Backend`] contract in f32 over an [`Engine`] (see the module docs).
pub struct F32Backend<E: Engine> {
    engine: E,
    grid: Grid,
    cur: Slot,
    dem: Option<Arc<Dem>>,
    dem_ref_m: f64,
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
        F32Backend::with_engine(WgpuEngine::new(ctx)?)
    }
}

impl PortBackend {
    /// The shader-port backend with the WebGPU default limits.
    pub fn new() -> Self {
        F32Backend::with_engine(PortEngine::default()).expect("a 3×3 grid fits the default limits")
    }
}

impl Default for PortBackend {
    fn default() -> Self {
        Self::new()
    }
}

/// The DEM as the shaders read it, and its reference height: f32 heights minus the
/// reference (the mean of the valid posts, rounded to the metre; 0 without any), voids
/// as [`VOID_POST`].
pub fn dem_posts(dem: &Dem) -> (Vec<f32>, f64) {
    let (mut s, mut n) = (0.0f64, 0usize);
    for &h in dem.heights() {
        if !h.is_nan() {
            s += h as f64;
            n += 1;
        }
    }
    let href = if n > 0 { (s / n as f64).round() } else { 0.0 };
    let posts: Vec<f32> = dem
        .heights()
        .iter()
        .map(|&h| {
            if h.is_nan() {
                VOID_POST
            } else {
                (h as f64 - href) as f32
            }
        })
        .collect();
    (posts, href)
}

/// Splits `x` into an integer base (clamped to ±2³⁰) and the f32 remainder.
fn split(x: f64) -> (i32, f32) {
    let lim = (1u64 << 30) as f64;
    let b = x.floor().clamp(-lim, lim);
    (b as i32, (x - b) as f32)
}

impl<E: Engine> F32Backend<E> {
    /// A backend over `engine`, holding a uniform 3×3 density until
    /// [`Backend::set_density`].
    pub fn with_engine(engine: E) -> Result<Self> {
        let grid = Grid::new(3, 3, 1.0, 1.0, [0.0, 0.0], 0.0)?;
        let mut b = F32Backend {
            engine,
            grid,
            cur: Slot::A,
            dem: None,
            dem_ref_m: 0.0,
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
        self.cur
    }

    /// The reference height subtracted from the DEM and the measurements (m).
    pub fn dem_reference_m(&self) -> f64 {
        self.dem_ref_m
    }

    /// Workgroups for `items` work items of WG each.
    fn groups(&self, items: u64) -> u32 {
        let max = self.engine.limits().max_groups.clamp(1, TARGET_GROUPS) as u64;
        items.div_ceil(WG as u64).clamp(1, max) as u32
    }

    /// Refuses, before allocating, a grid beyond the storage-binding limit.
    fn check_grid(&self, g: &Grid) -> Result<()> {
        let l = self.engine.limits();
        let needed = g.len() as u64;
        if needed > l.max_values() {
            return Err(Error::TooLarge {
                what: format!(
                    "a {}×{} grid on the GPU ({}; f32 cells in one storage binding of at most {} bytes, the adapter's max_storage_buffer_binding_size)",
                    g.nx,
                    g.ny,
                    self.engine.name(),
                    l.max_storage_binding_bytes
                ),
                needed,
                limit: l.max_values(),
                hint: "reduce grid.max_cells or grid.span_sigma, increase grid.spacing, or use --backend cpu".into(),
            });
        }
        Ok(())
    }

    fn moment_params(&self) -> MomentParams {
        let (hx, hy) = self.grid.half();
        MomentParams {
            nx: self.grid.nx as u32,
            ny: self.grid.ny as u32,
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
            y: (m.terrain_height_m - self.dem_ref_m) as f32,
            inv_2s2: (0.5 / (m.sigma_m * m.sigma_m)) as f32,
            _pad0: 0,
            _pad1: 0,
        }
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
        let groups = self.groups(n as u64);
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
            Op::reduce_sum(ReduceParams {
                n_partials: groups,
                out_index: out,
                _pad0: 0,
                _pad1: 0,
            }),
        ]
    }

    fn normalize_op(&self, data: Slot, n: usize, sum_index: u32, guard: u32, min_sum: f32) -> Op {
        Op::normalize(
            NormParams {
                n: n as u32,
                sum_index,
                guard_index: guard,
                min_sum,
            },
            data,
            self.groups(n as u64),
        )
    }

    /// The update's ops: ℓ (recomputed), weights with the given shift, Σw, guarded
    /// normalisation. `with_max` adds the max reduction after `loglik`.
    fn update_ops(&self, lp: LoglikParams, mode: u32, with_max: bool) -> Vec<Op> {
        let n = self.grid.len();
        let groups = self.groups(n as u64);
        let (shift, min_sum) = if mode == 0 {
            (slot::MAX_LL, MIN_UPDATE_SUM)
        } else {
            (slot::MAX_LL_PLUS_LN_P, 0.0)
        };
        let other = self.cur.other();
        let mut ops = vec![Op::loglik(lp, self.cur, other, groups)];
        if with_max {
            ops.push(Op::reduce_max(ReduceParams {
                n_partials: groups,
                out_index: slot::MAX_LL,
                _pad0: 0,
                _pad1: 0,
            }));
        }
        ops.push(Op::weight(
            WeightParams {
                n: n as u32,
                mode,
                shift_index: shift,
                _pad: 0,
            },
            self.cur,
            other,
            groups,
        ));
        ops.push(Op::reduce_sum(ReduceParams {
            n_partials: groups,
            out_index: slot::UPDATE_SUM,
            _pad0: 0,
            _pad1: 0,
        }));
        ops.push(self.normalize_op(other, n, slot::UPDATE_SUM, shift, min_sum));
        ops
    }
}

/// Whether the `normalize` shader's guard passes for sum `s` (mirrors the WGSL).
fn sum_ok(s: f32, min_sum: f32) -> bool {
    s > min_sum && s < 3.0e38
}

// `!(x > y)` is deliberate throughout: it is also true for NaN.
#[allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool)]
impl<E: Engine> Backend for F32Backend<E> {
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
        self.engine.ensure_slot(self.cur, v.len())?;
        self.engine.ensure_slot(self.cur.other(), v.len())?;
        self.engine.write_slot(self.cur, &v)?;
        self.grid = grid;
        Ok(())
    }

    fn grid(&self) -> &Grid {
        &self.grid
    }

    fn update(&mut self, m: &Measurement) -> Result<UpdateOutcome> {
        let dem = self
            .dem
            .clone()
            .ok_or_else(|| Error::invalid("update", "no terrain set"))?;
        crate::pmf::backend::validate_measurement(m)?;
        let lp = self.loglik_params(&dem, m);
        let rb = self.engine.run(&self.update_ops(lp, 0, true))?;
        let mx = rb.scalars[slot::MAX_LL as usize];
        let norm_term = 0.5 * (2.0 * std::f64::consts::PI * m.sigma_m * m.sigma_m).ln();
        if !(mx > NO_LL) {
            return Ok(UpdateOutcome {
                applied: false,
                log_evidence: f64::NEG_INFINITY,
                max_log_likelihood: f64::NEG_INFINITY,
            });
        }
        let not_applied = UpdateOutcome {
            applied: false,
            log_evidence: f64::NEG_INFINITY,
            max_log_likelihood: mx as f64,
        };
        let s = rb.scalars[slot::UPDATE_SUM as usize];
        if sum_ok(s, MIN_UPDATE_SUM) {
            self.cur = self.cur.other();
            return Ok(UpdateOutcome {
                applied: true,
                log_evidence: mx as f64 + (s as f64).ln() - norm_term,
                max_log_likelihood: mx as f64,
            });
        }
        // The likely cells carry almost no mass: shift by max(ℓ + ln p) instead.
        let m2 = rb.scalars[slot::MAX_LL_PLUS_LN_P as usize];
        if !(m2 > NO_LL) {
            return Ok(not_applied);
        }
        let rb = self.engine.run(&self.update_ops(lp, 1, false))?;
        let s = rb.scalars[slot::UPDATE_SUM as usize];
        if !sum_ok(s, 0.0) {
            return Ok(not_applied);
        }
        self.cur = self.cur.other();
        Ok(UpdateOutcome {
            applied: true,
            log_evidence: m2 as f64 + (s as f64).ln() - norm_term,
            max_log_likelihood: mx as f64,
        })
    }

    fn predict(
        &mut self,
        shift: [f64; 2],
        q: [[f64; 2]; 2],
        method: DiffusionMethod,
    ) -> Result<f64> {
        let c = crate::pmf::backend::noise_in_cells(&self.grid, shift, q)?;
        let diagonal = kernel::is_diagonal(c);
        let (sx, sy) = (c[0][0].sqrt(), c[1][1].sqrt());
        let (rx, ry) = (kernel::radius(sx), kernel::radius(sy));
        let separable = match method {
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
        };
        let new_grid = self.grid.translated(shift);
        if diagonal && rx == 0 && ry == 0 {
            // Zero diffusion: the kernel is the identity; translation is exact and free.
            self.grid = new_grid;
            return Ok(0.0);
        }
        let n = self.grid.len();
        let (nx, ny) = (self.grid.nx as u32, self.grid.ny as u32);
        let mut ops: Vec<Op> = self.sum_ops(self.cur, n, slot::SUM_BEFORE).to_vec();
        let mut s = self.cur;
        let conv = |rx: usize, ry: usize, tap_offset: usize| ConvParams {
            nx,
            ny,
            rx: rx as u32,
            ry: ry as u32,
            tap_offset: tap_offset as u32,
            _pad0: 0,
            _pad1: 0,
            _pad2: 0,
        };
        if separable {
            let kx = kernel::gaussian_1d(sx);
            let ky = kernel::gaussian_1d(sy);
            let taps: Vec<f32> = kx.iter().chain(&ky).map(|&v| v as f32).collect();
            self.engine.write_taps(&taps)?;
            if rx > 0 {
                let tiles = (nx.div_ceil(WG) * ny) as u64;
                ops.push(Op::conv_x(
                    conv(rx, 0, 0),
                    s,
                    s.other(),
                    self.groups(tiles * WG as u64),
                ));
                s = s.other();
            }
            if ry > 0 {
                let tiles = (nx.div_ceil(CONV_Y_COLS) * ny.div_ceil(CONV_Y_ROWS)) as u64;
                ops.push(Op::conv_y(
                    conv(ry, 0, kx.len()),
                    s,
                    s.other(),
                    self.groups(tiles * WG as u64),
                ));
                s = s.other();
            }
        } else {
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
                conv(k.rx, k.ry, 0),
                s,
                s.other(),
                self.groups(tiles * WG as u64),
            ));
            s = s.other();
        }
        ops.extend(self.sum_ops(s, n, slot::SUM_AFTER));
        ops.push(self.normalize_op(s, n, slot::SUM_AFTER, NONE, 0.0));
        let rb = self.engine.run(&ops)?;
        self.grid = new_grid;
        self.cur = s;
        let before = rb.scalars[slot::SUM_BEFORE as usize] as f64;
        let after = rb.scalars[slot::SUM_AFTER as usize];
        if !sum_ok(after, 0.0) {
            return Err(Error::Numerical {
                stage: "predict".into(),
                why: "all probability mass left the grid".into(),
            });
        }
        Ok(((before - after as f64) / before).max(0.0))
    }

    fn estimate(&mut self) -> Result<Moments> {
        let g = self.grid;
        let n = g.len();
        let groups = self.groups(n as u64);
        let rb = self.engine.run(&[
            Op::moments(self.moment_params(), self.cur, groups),
            Op::reduce_moments(ReduceParams {
                n_partials: groups,
                out_index: 0,
                _pad0: 0,
                _pad1: 0,
            }),
        ])?;
        let r = rb.moments;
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

    fn regrid(&mut self, grid: Grid) -> Result<()> {
        self.check_grid(&grid)?;
        let n = grid.len();
        let dst = self.cur.other();
        self.engine.ensure_slot(dst, n)?;
        let mut ops = vec![Op::regrid(
            self.regrid_params(&grid),
            self.cur,
            dst,
            self.groups(n as u64),
        )];
        ops.extend(self.sum_ops(dst, n, slot::SUM_AFTER));
        ops.push(self.normalize_op(dst, n, slot::SUM_AFTER, NONE, 0.0));
        let rb = self.engine.run(&ops)?;
        if !sum_ok(rb.scalars[slot::SUM_AFTER as usize], 0.0) {
            return Err(Error::Numerical {
                stage: "regrid".into(),
                why: "the new grid does not overlap the density's support".into(),
            });
        }
        // The old density's buffer becomes scratch; it must hold the new grid too.
        self.engine.ensure_slot(self.cur, n)?;
        self.cur = dst;
        self.grid = grid;
        Ok(())
    }

    /// The f32 masses, widened to f64 and scaled in f64 to sum to 1 (the device's f32
    /// sum is 1 within ~1e-7; [`Moments::mass`] reports it unscaled).
    fn read_density(&mut self) -> Result<Vec<f64>> {
        let w = self
            .engine
            .read_words(engine::Res::Slot(self.cur), self.grid.len())?;
        let mut v: Vec<f64> = w.into_iter().map(|b| f32::from_bits(b) as f64).collect();
        let s: f64 = v.iter().sum();
        if s > 0.0 && s.is_finite() {
            v.iter_mut().for_each(|x| *x /= s);
        }
        Ok(v)
    }
}
