//! The seam between the f32 host logic ([`super::F32Backend`]) and what executes the
//! shaders: wgpu ([`super::device::WgpuEngine`]) or their line-by-line CPU ports
//! ([`super::port::PortEngine`]). The host builds the same [`Op`] lists for
//! both, so the two can be compared op by op and stage by stage.

use super::error::GpuError;
use super::params::*;
use super::shaders::Shader;
use crate::error::Result;
use crate::pmf::backend::DeviceClass;

/// One of the two density-sized buffers; the host keeps the density in one and uses
/// the other as scratch, swapping roles instead of copying.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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

/// A buffer an [`Op`] binds (besides its uniform).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Res {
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

/// One shader dispatch with its parameters, buffers and workgroup count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Op {
    Loglik {
        p: LoglikParams,
        density: Slot,
        ll: Slot,
        groups: u32,
    },
    ReduceMax {
        p: ReduceParams,
    },
    Weight {
        p: WeightParams,
        density: Slot,
        w: Slot,
        groups: u32,
    },
    Sum {
        p: SumParams,
        src: Slot,
        groups: u32,
    },
    ReduceSum {
        p: ReduceParams,
    },
    Normalize {
        p: NormParams,
        data: Slot,
        groups: u32,
    },
    Moments {
        p: MomentParams,
        density: Slot,
        groups: u32,
    },
    ReduceMoments {
        p: ReduceParams,
    },
    ConvX {
        p: ConvParams,
        src: Slot,
        dst: Slot,
        groups: u32,
    },
    ConvY {
        p: ConvParams,
        src: Slot,
        dst: Slot,
        groups: u32,
    },
    Conv2d {
        p: ConvParams,
        src: Slot,
        dst: Slot,
        groups: u32,
    },
    Regrid {
        p: RegridParams,
        src: Slot,
        dst: Slot,
        groups: u32,
    },
}

impl Op {
    /// The shader this op runs.
    pub fn shader(&self) -> Shader {
        match self {
            Op::Loglik { .. } => Shader::Loglik,
            Op::ReduceMax { .. } => Shader::ReduceMax,
            Op::Weight { .. } => Shader::Weight,
            Op::Sum { .. } => Shader::Sum,
            Op::ReduceSum { .. } => Shader::ReduceSum,
            Op::Normalize { .. } => Shader::Normalize,
            Op::Moments { .. } => Shader::Moments,
            Op::ReduceMoments { .. } => Shader::ReduceMoments,
            Op::ConvX { .. } => Shader::ConvX,
            Op::ConvY { .. } => Shader::ConvY,
            Op::Conv2d { .. } => Shader::Conv2d,
            Op::Regrid { .. } => Shader::Regrid,
        }
    }

    /// The uniform's bytes (binding 0).
    pub fn params_bytes(&self) -> &[u8] {
        match self {
            Op::Loglik { p, .. } => bytemuck::bytes_of(p),
            Op::ReduceMax { p } | Op::ReduceSum { p } | Op::ReduceMoments { p } => {
                bytemuck::bytes_of(p)
            }
            Op::Weight { p, .. } => bytemuck::bytes_of(p),
            Op::Sum { p, .. } => bytemuck::bytes_of(p),
            Op::Normalize { p, .. } => bytemuck::bytes_of(p),
            Op::Moments { p, .. } => bytemuck::bytes_of(p),
            Op::ConvX { p, .. } | Op::ConvY { p, .. } | Op::Conv2d { p, .. } => {
                bytemuck::bytes_of(p)
            }
            Op::Regrid { p, .. } => bytemuck::bytes_of(p),
        }
    }

    /// Workgroups dispatched (1 for the second reduction passes).
    pub fn groups(&self) -> u32 {
        match *self {
            Op::Loglik { groups, .. }
            | Op::Weight { groups, .. }
            | Op::Sum { groups, .. }
            | Op::Normalize { groups, .. }
            | Op::Moments { groups, .. }
            | Op::ConvX { groups, .. }
            | Op::ConvY { groups, .. }
            | Op::Conv2d { groups, .. }
            | Op::Regrid { groups, .. } => groups,
            Op::ReduceMax { .. } | Op::ReduceSum { .. } | Op::ReduceMoments { .. } => 1,
        }
    }

    /// The buffers of bindings 1.. in binding order (see [`Shader::bindings`]).
    pub fn resources(&self) -> Vec<Res> {
        use Res::*;
        match *self {
            Op::Loglik { density, ll, .. } => vec![Dem, Slot(density), Slot(ll), Partials],
            Op::ReduceMax { .. } | Op::ReduceSum { .. } => vec![Partials, Scalars],
            Op::Weight { density, w, .. } => vec![Slot(density), Slot(w), Scalars, Partials],
            Op::Sum { src, .. } => vec![Slot(src), Partials],
            Op::Normalize { data, .. } => vec![Slot(data), Scalars],
            Op::Moments { density, .. } => vec![Slot(density), Partials],
            Op::ReduceMoments { .. } => vec![Partials, Moments],
            Op::ConvX { src, dst, .. }
            | Op::ConvY { src, dst, .. }
            | Op::Conv2d { src, dst, .. } => {
                vec![Slot(src), Slot(dst), Taps]
            }
            Op::Regrid { src, dst, .. } => vec![Slot(src), Slot(dst)],
        }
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
}

impl EngineLimits {
    /// Most f32 values one binding can hold.
    pub fn max_values(&self) -> u64 {
        self.max_storage_binding_bytes / 4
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
    /// Replaces the DEM posts.
    fn write_dem(&mut self, posts: &[f32]) -> Result<()>;
    /// Replaces the convolution taps.
    fn write_taps(&mut self, taps: &[f32]) -> Result<()>;
    /// The first `n` 32-bit words of a buffer (tests and `read_density` only).
    fn read_words(&mut self, res: Res, n: usize) -> Result<Vec<u32>>;
    /// Runs `ops` in order as one submission, then reads back the scalars and moments.
    fn run(&mut self, ops: &[Op]) -> Result<Readback>;
}
