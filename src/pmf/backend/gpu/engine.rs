//! The seam between the host logic ([`super::ShaderBackend`]) and what executes the
//! shaders (wgpu, [`super::WgpuEngine`], or their CPU twins, [`super::PortEngine`]):
//! the [`Op`] lists, the [`Engine`] trait that runs them, the bounds check every engine
//! applies before it runs an op ([`check_in_range`]) and the DEM posts every engine
//! binds ([`dem_posts`]).
//!
//! The host builds the same [`Op`] lists for both engines, so the two can be compared
//! op by op and stage by stage. What an engine needs to know about a shader beyond the
//! op is its row of [`super::shaders::SHADERS`].

use super::error::GpuError;
use super::params::*;
use super::shaders::{Shader, MAX_PARAMS_BYTES};
use crate::error::Result;
use crate::pmf::backend::DeviceClass;
use crate::terrain::Dem;
use bytemuck::Pod;
use std::sync::Arc;

/// One of the two density-sized buffers; the host keeps the density in one and uses
/// the other as scratch, swapping roles instead of copying.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Slot {
    A,
    B,
}

impl Slot {
    /// The other slot.
    pub fn other(self) -> Slot {
        match self {
            Slot::A => Slot::B,
            Slot::B => Slot::A,
        }
    }
    /// 0 for A, 1 for B.
    pub fn index(self) -> usize {
        match self {
            Slot::A => 0,
            Slot::B => 1,
        }
    }
}

/// A logical buffer an [`Op`] binds (besides its item table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Resource {
    /// A density-sized f32 buffer.
    Slot(Slot),
    /// The DEM posts (f32, heights minus the reference height, voids = `VOID_POST`).
    Dem,
    /// First-pass reduction partials (one per workgroup; their type depends on the op).
    Partials,
    /// The f32 scalars ([`N_SCALARS`], indices in [`slot`]).
    Scalars,
    /// The reduced [`MomentPartial`].
    Moments,
    /// Convolution taps (f32).
    Taps,
}

/// Most logical buffers an [`Op`] binds besides its item table.
pub const MAX_RESOURCES: usize = 4;

/// One shader dispatch for one filter: the shader, its params' bytes, the logical
/// buffers (two density slots share the `cells` binding) and the workgroup count. Built
/// by one constructor per shader, which names the buffers; engines read the rest from
/// the shader's [`ShaderSpec`](super::shaders::ShaderSpec).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Op {
    shader: Shader,
    params: [u8; MAX_PARAMS_BYTES],
    resources: [Resource; MAX_RESOURCES],
    n_resources: u8,
    groups: u32,
}

impl Op {
    /// An op of `shader` with params `p` on the logical buffers `res` (panics when they
    /// disagree with the shader's row: a bug, not an input error). The density slots
    /// are regions of the engine's one `cells` binding, passed to the shader as the
    /// item's bases `a` and `b` in the order they appear in `res`; every other buffer
    /// is a binding of its own.
    fn new<P: Pod>(shader: Shader, p: &P, res: &[Resource], groups: u32) -> Op {
        use super::shaders::Buffer;
        let spec = shader.spec();
        let bytes = bytemuck::bytes_of(p);
        assert_eq!(bytes.len(), spec.params_bytes, "{}: params", spec.name);
        let physical = |r: &Resource| match r {
            Resource::Slot(_) => Buffer::Cells,
            Resource::Dem => Buffer::Dem,
            Resource::Partials => Buffer::Partials,
            Resource::Scalars => Buffer::Scalars,
            Resource::Moments => Buffer::Moments,
            Resource::Taps => Buffer::Taps,
        };
        let mut bound: Vec<Buffer> = res.iter().map(physical).collect();
        bound.dedup();
        let declared: Vec<Buffer> = spec.bindings[1..].iter().map(|b| b.0).collect();
        assert_eq!(bound, declared, "{}: bindings", spec.name);
        let slots: Vec<&Resource> = res
            .iter()
            .filter(|r| matches!(r, Resource::Slot(_)))
            .collect();
        assert!(
            slots.len() <= 2 && (slots.len() < 2 || slots[0] != slots[1]),
            "{}: one or two distinct density slots",
            spec.name
        );
        let mut params = [0u8; MAX_PARAMS_BYTES];
        params[..bytes.len()].copy_from_slice(bytes);
        let mut resources = [Resource::Scalars; MAX_RESOURCES];
        resources[..res.len()].copy_from_slice(res);
        Op {
            shader,
            params,
            resources,
            n_resources: res.len() as u8,
            groups,
        }
    }

    /// `loglik`: ℓ of every cell into `ll`, per-workgroup maxima into the partials.
    pub fn loglik(p: LoglikParams, density: Slot, ll: Slot, groups: u32) -> Op {
        use Resource::*;
        let res = [Dem, Slot(density), Slot(ll), Partials];
        Op::new(Shader::Loglik, &p, &res, groups)
    }

    /// `reduce_max`: the (max ℓ, max ℓ + ln p) partials into two scalars.
    pub fn reduce_max(p: ReduceParams) -> Op {
        Op::new(
            Shader::ReduceMax,
            &p,
            &[Resource::Partials, Resource::Scalars],
            1,
        )
    }

    /// `weight`: partial sums (S0, S1) of the update's two candidate weightings of
    /// `density` by the log-likelihoods in `ll`.
    pub fn weight(p: WeightParams, density: Slot, ll: Slot, groups: u32) -> Op {
        use Resource::*;
        let res = [Slot(density), Slot(ll), Scalars, Partials];
        Op::new(Shader::Weight, &p, &res, groups)
    }

    /// `reduce_sum2`: the two-component partial sums into two scalars.
    pub fn reduce_sum2(p: ReduceParams) -> Op {
        Op::new(
            Shader::ReduceSum2,
            &p,
            &[Resource::Partials, Resource::Scalars],
            1,
        )
    }

    /// `posterior`: the update's normalised result (or `density` unchanged) over the
    /// log-likelihoods in `out`.
    pub fn posterior(p: PosteriorParams, density: Slot, out: Slot, groups: u32) -> Op {
        use Resource::*;
        let res = [Slot(density), Slot(out), Scalars];
        Op::new(Shader::Posterior, &p, &res, groups)
    }

    /// `mass_outside`: per-workgroup (Σ p, Σ p outside the kept region) of `density`.
    pub fn mass_outside(p: MassOutsideParams, density: Slot, groups: u32) -> Op {
        let res = [Resource::Slot(density), Resource::Partials];
        Op::new(Shader::MassOutside, &p, &res, groups)
    }

    /// `sum`: partial sums of `src`.
    pub fn sum(p: SumParams, src: Slot, groups: u32) -> Op {
        Op::new(
            Shader::Sum,
            &p,
            &[Resource::Slot(src), Resource::Partials],
            groups,
        )
    }

    /// `reduce_sum`: the partial sums into one scalar.
    pub fn reduce_sum(p: ReduceParams) -> Op {
        Op::new(
            Shader::ReduceSum,
            &p,
            &[Resource::Partials, Resource::Scalars],
            1,
        )
    }

    /// `normalize`: `data` divided by a scalar sum, in place (guarded).
    pub fn normalize(p: NormParams, data: Slot, groups: u32) -> Op {
        Op::new(
            Shader::Normalize,
            &p,
            &[Resource::Slot(data), Resource::Scalars],
            groups,
        )
    }

    /// `moments`: per-workgroup moment partials of `density`.
    pub fn moments(p: MomentParams, density: Slot, groups: u32) -> Op {
        let res = [Resource::Slot(density), Resource::Partials];
        Op::new(Shader::Moments, &p, &res, groups)
    }

    /// `reduce_moments`: the moment partials into [`Resource::Moments`].
    pub fn reduce_moments(p: ReduceParams) -> Op {
        Op::new(
            Shader::ReduceMoments,
            &p,
            &[Resource::Partials, Resource::Moments],
            1,
        )
    }

    /// `conv_x`: the separable pass along grid x, `src` → `dst`.
    pub fn conv_x(p: ConvParams, src: Slot, dst: Slot, groups: u32) -> Op {
        Op::conv(Shader::ConvX, p, src, dst, groups)
    }

    /// `conv_y`: the separable pass along grid y, `src` → `dst`.
    pub fn conv_y(p: ConvParams, src: Slot, dst: Slot, groups: u32) -> Op {
        Op::conv(Shader::ConvY, p, src, dst, groups)
    }

    /// `conv2d`: the direct 2-D convolution, `src` → `dst`.
    pub fn conv2d(p: ConvParams, src: Slot, dst: Slot, groups: u32) -> Op {
        Op::conv(Shader::Conv2d, p, src, dst, groups)
    }

    fn conv(shader: Shader, p: ConvParams, src: Slot, dst: Slot, groups: u32) -> Op {
        use Resource::*;
        Op::new(shader, &p, &[Slot(src), Slot(dst), Taps], groups)
    }

    /// `regrid`: `src` resampled onto a new grid in `dst`.
    pub fn regrid(p: RegridParams, src: Slot, dst: Slot, groups: u32) -> Op {
        let res = [Resource::Slot(src), Resource::Slot(dst)];
        Op::new(Shader::Regrid, &p, &res, groups)
    }

    /// The shader this op runs.
    pub fn shader(&self) -> Shader {
        self.shader
    }

    /// The params' bytes (the `p` of the op's item at binding 0).
    pub fn params_bytes(&self) -> &[u8] {
        &self.params[..self.shader.spec().params_bytes]
    }

    /// The params as their Rust struct (panics for a struct of another size).
    pub fn params<P: Pod>(&self) -> P {
        bytemuck::pod_read_unaligned(self.params_bytes())
    }

    /// Workgroups dispatched (1 for the second reduction passes).
    pub fn groups(&self) -> u32 {
        self.groups
    }

    /// The logical buffers the op reads and writes, in the order of its constructor
    /// (two density slots share the `cells` binding, as the item's bases `a` and `b`).
    pub fn resources(&self) -> &[Resource] {
        &self.resources[..self.n_resources as usize]
    }

    /// The density slots the op binds, in order (the item's bases `a` and `b`).
    pub fn slots(&self) -> impl Iterator<Item = Slot> + '_ {
        self.resources().iter().filter_map(|r| match r {
            Resource::Slot(s) => Some(*s),
            _ => None,
        })
    }
}

/// What a [`Engine::run`] reads back: the scalars and the reduced moments (68 bytes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Readback {
    pub scalars: [f32; N_SCALARS],
    pub moments: MomentPartial,
}

/// The resource limits an engine enforces, taken from the adapter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EngineLimits {
    /// Largest storage-buffer binding (bytes): bounds the grid and the DEM.
    pub max_storage_binding_bytes: u64,
    /// Largest number of workgroups one dispatch may use (per dimension).
    pub max_groups: u32,
    /// Workgroups the host aims a grid-stride dispatch at (≤ `max_groups`): enough to
    /// fill the device (thousands on a hardware GPU), few on a software adapter, where
    /// each workgroup costs a fixed ~7 µs (see [`super::workgroups::target_groups`]).
    pub target_groups: u32,
}

impl EngineLimits {
    /// Most f32 values one binding can hold.
    pub fn max_values(&self) -> u64 {
        self.max_storage_binding_bytes / 4
    }

    /// Most cells of one grid: its density and its scratch (two f32 per cell) share
    /// one storage binding.
    pub fn max_grid_cells(&self) -> u64 {
        self.max_values() / 2
    }

    /// Refuses `values` f32 values of `what` (e.g. `100 DEM posts`) beyond one storage
    /// binding.
    pub fn check_binding(&self, what: &str, values: usize) -> Result<()> {
        if values as u64 > self.max_values() {
            return Err(GpuError::LimitExceeded {
                what: format!(
                    "{what} in one storage binding (bytes, the adapter's max_storage_buffer_binding_size)"
                ),
                needed: values as u64 * 4,
                limit: self.max_storage_binding_bytes,
            }
            .into());
        }
        Ok(())
    }

    /// Refuses a dispatch of no workgroups or of more than [`EngineLimits::max_groups`].
    pub fn check_groups(&self, op: &Op) -> Result<()> {
        let label = op.shader().label();
        if op.groups() == 0 {
            return Err(GpuError::Misuse(format!("0 workgroups for {label}")).into());
        }
        if op.groups() > self.max_groups {
            return Err(GpuError::LimitExceeded {
                what: format!("workgroups for {label} (max_compute_workgroups_per_dimension)"),
                needed: op.groups() as u64,
                limit: self.max_groups as u64,
            }
            .into());
        }
        Ok(())
    }
}

/// The DEM as the shaders read it, and its reference height: f32 heights minus the
/// reference (the mean of the valid posts, rounded to the metre; 0 without any), voids
/// as [`VOID_POST`] (every engine binds these posts).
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

/// Executes [`Op`]s on buffers it owns. Buffers keep their contents between calls.
pub trait Engine: Send {
    /// Human-readable name.
    fn name(&self) -> String;
    /// What the engine computes on.
    fn kind(&self) -> DeviceClass;
    /// The limits in force.
    fn limits(&self) -> EngineLimits;
    /// Makes `slot` hold at least `cells` values; its contents become unspecified when
    /// it grows. Fails (before allocating) beyond [`EngineLimits::max_values`].
    fn ensure_slot(&mut self, slot: Slot, cells: usize) -> Result<()>;
    /// Writes `data` at the start of `slot` (which must be large enough).
    fn write_slot(&mut self, slot: Slot, data: &[f32]) -> Result<()>;
    /// Binds `dem` as the DEM (its [`dem_posts`]) and returns the
    /// posts' reference height. The wgpu engine reuses an upload of the same
    /// `Arc<Dem>` on its device (see [`super::GpuContext`]).
    fn set_dem(&mut self, dem: &Arc<Dem>) -> Result<f64>;
    /// Replaces the convolution taps.
    fn write_taps(&mut self, taps: &[f32]) -> Result<()>;
    /// The first `n` 32-bit words of a buffer (tests and `read_density` only).
    fn read_words(&mut self, res: Resource, n: usize) -> Result<Vec<u32>>;
    /// Runs `ops` in order as one submission, then reads back the scalars and moments.
    fn run(&mut self, ops: &[Op]) -> Result<Readback>;
}

/// What an engine's buffers hold, for [`check_in_range`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Capacities {
    /// f32 values each density slot holds (A, B).
    pub slots: [usize; 2],
    /// DEM posts.
    pub dem: usize,
    /// Taps the taps buffer holds.
    pub taps: usize,
    /// Workgroups' partials the partials buffer holds (of the largest partial type).
    pub partial_groups: u32,
}

/// Refuses an op whose indices could leave its buffers, so that the shaders can run
/// without runtime bounds checks (the wgpu engine builds them with
/// `bounds_checks: false`). In the wgpu engine every index below is offset by the
/// filter's base for that buffer ([`Bases`]), and each filter's
/// region of a buffer lies inside it by construction (density slots are allocated
/// within `cells`, the fixed per-filter regions of partials, scalars, moments and taps
/// at `m ·` their size for `m <` the arena's capacity), so an index below a region's
/// capacity stays inside that region; two density slots of one op are distinct
/// (asserted by the op's constructor), so no dispatch reads a region it writes
/// elsewhere. Every storage index in `shaders/*.wgsl` is then one of:
/// - a cell index `k < n` (or `< nx·ny`, or `y·nx + x` with `x < nx`, `y < ny`) into a
///   density slot: safe when `n ≤` the slot's capacity, checked here for every slot the
///   op binds (`regrid` reads the old grid through `at`, which tests `i < old_nx`,
///   `j < old_ny`: safe when `old_nx·old_ny ≤` the source slot);
/// - a quad index `q < ⌈n / 4⌉` of the element-wise passes (`sum`, `normalize`,
///   `weight`, `posterior`, `moments`, `mass_outside`, which bind `cells` as vec4s)
///   into a density slot whose first cell is a multiple of 4: safe when `4·⌈n / 4⌉ ≤`
///   the slot's capacity, checked here (the arena's slots start at and hold multiples
///   of 64 cells, the port's hold multiples of 4);
/// - `partials[wid.x]` with `wid.x < groups`, or `partials[k]` with
///   `k < n_partials`: safe when both are `≤` the partials' capacity;
/// - `scalars[i]` / `scalars[i + 1]` with `i` from the params: safe when `i + 1 <
///   N_SCALARS` (`NONE` is never used as an index); `result[out_index]` of
///   `reduce_moments`: `out_index < 1`;
/// - `taps[tap_offset + d]`, `d ≤ 2r` (1-D) or `< (2rx + 1)(2ry + 1)` (2-D): checked
///   against the taps' capacity;
/// - `dem[k00 + dem_cols + 1]` in `loglik`, where the shader clamps `c0 ≤ cols − 2`
///   and `r0 ≤ rows − 2` first: at most `rows·cols − 1`, safe when the DEM has
///   `rows·cols` posts and at least 2 × 2 (checked);
/// - workgroup arrays: the reduction trees index `lid + s < WG`; `conv_x`'s tile
///   `lid + d ≤ WG − 1 + 2r` and `conv_y`'s `(ry + d)·16 + lx < 16·(64 + 2r)` are in
///   range for `r ≤ GPU_SEPARABLE_TILE_RADIUS` (checked); `conv2d`'s tile indices are
///   `< (16 + 2rx)(16 + 2ry)`, required `≤ CONV2D_SHARED` (checked), and its staged
///   taps `< (2rx + 1)(2ry + 1) ≤ CONV2D_TAPS` by the shader's own test.
///
/// The products are formed in u64, so no u32 overflow can pass the check.
pub fn check_in_range(op: &Op, caps: &Capacities) -> Result<()> {
    use super::shaders::Shader::*;
    let check = RangeCheck {
        op,
        caps,
        label: op.shader().label(),
    };
    match op.shader() {
        Loglik => check.loglik(),
        ReduceMax | ReduceSum2 => check.reduction(true),
        ReduceSum => check.reduction(false),
        ReduceMoments => check.reduce_moments(),
        Weight => check.weight(),
        Posterior => check.posterior(),
        Sum => check.sum(),
        Normalize => check.normalize(),
        Moments => {
            let p: MomentParams = op.params();
            check.grid_quads(p.nx, p.ny)
        }
        MassOutside => {
            let p: MassOutsideParams = op.params();
            check.grid_quads(p.nx, p.ny)
        }
        ConvX | ConvY => check.separable(),
        Conv2d => check.conv2d(),
        Regrid => check.regrid(),
    }
}

/// The checks of [`check_in_range`] for one op against its engine's capacities.
struct RangeCheck<'a> {
    op: &'a Op,
    caps: &'a Capacities,
    /// The op's pipeline label, `vtrn.<shader>`, for the messages.
    label: String,
}

impl RangeCheck<'_> {
    fn fail(&self, what: String) -> Result<()> {
        Err(GpuError::Misuse(format!(
            "{}: {what} (refused: the shaders run without bounds checks)",
            self.label
        ))
        .into())
    }

    /// The capacity of the slot at position `binding` (≥ 1) of the op's buffers (0 when
    /// that buffer is not a slot).
    fn slot_cap(&self, binding: usize) -> u64 {
        match self.op.resources().get(binding - 1) {
            Some(Resource::Slot(s)) => self.caps.slots[s.index()] as u64,
            _ => 0,
        }
    }

    /// Every slot the op binds holds `n` values.
    fn slots_hold(&self, n: u64) -> Result<()> {
        for (b, r) in self.op.resources().iter().enumerate() {
            if let Resource::Slot(_) = r {
                if self.slot_cap(b + 1) < n {
                    return self.fail(format!("{n} cells in a slot of {}", self.slot_cap(b + 1)));
                }
            }
        }
        Ok(())
    }

    /// The element-wise passes touch whole quads: 4·⌈n / 4⌉ cells.
    fn quads_hold(&self, n: u64) -> Result<()> {
        self.slots_hold(n.div_ceil(4) * 4)
    }

    /// Scalar `i` (and `i + 1` for a `pair`) is in the scalars.
    fn scalar(&self, i: u32, pair: bool) -> Result<()> {
        if i as usize + usize::from(pair) >= N_SCALARS {
            return self.fail(format!("scalar index {i}"));
        }
        Ok(())
    }

    /// `g` workgroups' partials fit the partials buffer.
    fn groups_fit(&self, g: u32) -> Result<()> {
        if g > self.caps.partial_groups {
            return self.fail(format!(
                "{g} partials in a buffer of {}",
                self.caps.partial_groups
            ));
        }
        Ok(())
    }

    /// Taps `offset .. offset + n` are in the taps buffer.
    fn taps_fit(&self, offset: u32, n: u64) -> Result<()> {
        if offset as u64 + n > self.caps.taps as u64 {
            return self.fail(format!("taps {offset}..+{n} of {}", self.caps.taps));
        }
        Ok(())
    }

    /// `loglik`: the grid in its slots, its partials, and a DEM of at least 2 × 2 posts
    /// in the DEM buffer.
    fn loglik(&self) -> Result<()> {
        let p: LoglikParams = self.op.params();
        self.slots_hold(cells(p.nx, p.ny))?;
        self.groups_fit(self.op.groups())?;
        if p.dem_cols < 2 || p.dem_rows < 2 || cells(p.dem_cols, p.dem_rows) > self.caps.dem as u64
        {
            return self.fail(format!(
                "a {}×{} DEM in a buffer of {} posts",
                p.dem_rows, p.dem_cols, self.caps.dem
            ));
        }
        Ok(())
    }

    /// The second pass of a reduction into one scalar (two for a `pair`): its partials
    /// and its output index.
    fn reduction(&self, pair: bool) -> Result<()> {
        let p: ReduceParams = self.op.params();
        self.groups_fit(p.n_partials)?;
        self.scalar(p.out_index, pair)
    }

    /// `reduce_moments`: its partials, and the one reduced moment of the filter.
    fn reduce_moments(&self) -> Result<()> {
        let p: ReduceParams = self.op.params();
        self.groups_fit(p.n_partials)?;
        if p.out_index != 0 {
            return self.fail(format!("moments index {}", p.out_index));
        }
        Ok(())
    }

    /// `weight`: whole quads in its slots, its partials and its pair of shifts.
    fn weight(&self) -> Result<()> {
        let p: WeightParams = self.op.params();
        self.quads_hold(p.n as u64)?;
        self.groups_fit(self.op.groups())?;
        self.scalar(p.shift_index, true)
    }

    /// `posterior`: whole quads in its slots, its pairs of shifts and sums.
    fn posterior(&self) -> Result<()> {
        let p: PosteriorParams = self.op.params();
        self.quads_hold(p.n as u64)?;
        self.scalar(p.shift_index, true)?;
        self.scalar(p.sum_index, true)
    }

    /// `sum`: whole quads in its slot and its partials.
    fn sum(&self) -> Result<()> {
        let p: SumParams = self.op.params();
        self.quads_hold(p.n as u64)?;
        self.groups_fit(self.op.groups())
    }

    /// `normalize`: whole quads in its slot, its sum and its guard scalar (if any).
    fn normalize(&self) -> Result<()> {
        let p: NormParams = self.op.params();
        self.quads_hold(p.n as u64)?;
        self.scalar(p.sum_index, false)?;
        if p.guard_index != NONE {
            self.scalar(p.guard_index, false)?;
        }
        Ok(())
    }

    /// `moments` and `mass_outside`: whole quads of the `nx × ny` grid in the slot and
    /// the partials.
    fn grid_quads(&self, nx: u32, ny: u32) -> Result<()> {
        self.quads_hold(cells(nx, ny))?;
        self.groups_fit(self.op.groups())
    }

    /// `conv_x` and `conv_y`: a radius their workgroup tile holds, the grid in their
    /// slots and the 1-D kernel in the taps.
    fn separable(&self) -> Result<()> {
        let p: ConvParams = self.op.params();
        if p.rx as usize > GPU_SEPARABLE_TILE_RADIUS {
            return self.fail(format!("radius {}", p.rx));
        }
        self.slots_hold(cells(p.nx, p.ny))?;
        self.taps_fit(p.tap_offset, 2 * p.rx as u64 + 1)
    }

    /// `conv2d`: a tile that fits its workgroup memory, the grid in its slots and the
    /// 2-D kernel in the taps.
    fn conv2d(&self) -> Result<()> {
        let p: ConvParams = self.op.params();
        let tile = (CONV2D_TILE as u64 + 2 * p.rx as u64) * (CONV2D_TILE as u64 + 2 * p.ry as u64);
        if tile > CONV2D_SHARED as u64 {
            return self.fail(format!("a tile of {tile} values"));
        }
        self.slots_hold(cells(p.nx, p.ny))?;
        self.taps_fit(p.tap_offset, (2 * p.rx as u64 + 1) * (2 * p.ry as u64 + 1))
    }

    /// `regrid`: the old grid in its source slot and the new one in its destination.
    fn regrid(&self) -> Result<()> {
        let p: RegridParams = self.op.params();
        let (src, dst) = (self.slot_cap(1), self.slot_cap(2));
        if cells(p.old_nx, p.old_ny) > src || cells(p.nx, p.ny) > dst {
            return self.fail(format!(
                "{}×{} → {}×{} cells in slots of {src} and {dst}",
                p.old_nx, p.old_ny, p.nx, p.ny
            ));
        }
        Ok(())
    }
}

/// Cells of an `nx × ny` grid, in u64.
fn cells(nx: u32, ny: u32) -> u64 {
    nx as u64 * ny as u64
}
