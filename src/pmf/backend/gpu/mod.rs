//! The GPU backend: the filter's stages as WGSL compute shaders on wgpu, in f32.
//!
//! # Layout
//!
//! - `shaders/*.wgsl` (crate root): one entry point per file plus `common.wgsl`;
//!   [`shaders`] is their table, one row per shader (source, bindings, params size,
//!   partial type, CPU port); [`params`] holds the Rust copies of their params structs
//!   and of the per-filter [`params::Bases`].
//! - [`engine`]: the [`engine::Op`] list the host logic emits and the
//!   [`Engine`] trait that runs it, implemented by wgpu ([`device::WgpuEngine`], one
//!   filter; [`batch::BatchEngine`], one filter of a [`GpuBatch`]) and by the
//!   line-by-line f32 CPU ports of the shaders ([`port::PortEngine`]).
//! - [`device`]'s [`Arena`]: the buffers of one or many filters on a device and the
//!   execution of their op lists, several filters per dispatch (each dispatch's y
//!   dimension is its filters, each filter's data found through its item's
//!   [`params::Bases`]); [`batch`]: many filters stepped together by their own
//!   threads, one dispatch per stage and one submission per step for all of them.
//! - [`ShaderBackend`] (this module): the [`Backend`] contract in f32 over any engine.
//!   [`GpuBackend`] is `ShaderBackend<WgpuEngine>`; [`PortBackend`] the same host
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
//!   f32 sum underflows (< 1e-20: the likely cells carry almost no mass) the shift is
//!   `m' = max(ℓ + ln p)` instead, `w = exp(ℓ + ln p − m')`, exactly like the CPU
//!   backend. Both sums are formed in the same pass and the choice is made on the GPU
//!   (`update_mode` in `common.wgsl`), so the fallback costs no round trip; the host
//!   replays the same choice on the read-back scalars and forms the log-evidence
//!   `shift + ln S − ½ ln(2πσ²)` in f64.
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
//! Every density region of an engine lives in one storage binding (`cells`), so a
//! grid's density and its scratch together must fit the adapter's
//! `max_storage_buffer_binding_size / 4` values: grids beyond
//! [`EngineLimits::max_grid_cells`] (half of it: 16 777 216 cells, 4096², with the
//! 128 MiB of lavapipe and the WebGPU defaults) are refused before any allocation with
//! [`Error::TooLarge`] naming that limit, and so are DEMs beyond the binding. A batch's
//! filters share the binding too; the arena refuses a filter that would overflow it
//! with [`GpuError::LimitExceeded`]. Dispatches aim at [`target_groups`] workgroups per
//! filter (thousands on a hardware GPU, a few per host thread on a software adapter;
//! in a batch [`batch::HARDWARE_BATCH_GROUPS`] or [`batch::SOFTWARE_BATCH_GROUPS`])
//! with grid-stride loops, never more than the adapter's per-dimension limit; a batch
//! holds at most that limit's filters (its dispatches' y count).
//!
//! # Memory access
//!
//! - The element-wise passes (`sum`, `normalize`, `weight`, `posterior`, `moments`,
//!   `mass_outside`) bind `cells` as `array<vec4<f32>>` and take a quad of 4
//!   consecutive cells per invocation and iteration: one 16-byte load per region
//!   (`quad_lanes` in `common.wgsl`). That is legal because every density region starts
//!   at a multiple of 64 cells and owns a multiple of 64 cells ([`Arena`]), so the last
//!   quad of an n-cell grid lies inside its region; its cells ≥ n are masked, never
//!   summed and written back unchanged (test
//!   `gpu::quad_passes_leave_the_padding_of_the_last_quad_alone`). Sums accumulate
//!   lane-wise and fold `(x + y) + (z + w)`, mirrored by the ports.
//! - The convolutions, `loglik` and `regrid` stay scalar: a grid row starts at
//!   `j·nx`, and with the odd row widths of a centred grid rows are not 16-byte
//!   aligned; vec4 row loads would need a padded row stride through every pass, the
//!   ports and the read-backs (not done).
//!
//! # Round trips
//!
//! [`Backend::run_step`] (predict, update, estimate) is one submission and one
//! read-back of 68 bytes (the scalars and the moments); called stage by stage, the
//! update's submission computes the posterior's moments too, so `estimate` after it is
//! free, and a prediction after an estimate takes its mass before the convolution from
//! those moments. A [`GpuBatch`] of B filters at the same stage runs a step as the
//! same dispatches as one filter (each for up to [`params::MAX_ITEMS`] = 512 filters;
//! a larger batch takes one per 512), one submission, and one read-back of 68·B
//! bytes.
//! Bind groups are built once per shader and buffer set and reused; the item table of
//! each dispatch is a window of one buffer chosen by a dynamic offset ([`Arena`]).

pub mod batch;
pub mod device;
pub mod engine;
mod error;
pub mod params;
pub mod port;
pub mod shader_backend;
pub mod shaders;
pub mod workgroups;

pub use batch::{BatchEngine, BatchedGpuBackend, GpuBatch};
pub use device::{adapters, AdapterReport, Arena, GpuContext, Transfers, WgpuEngine};
pub use engine::{dem_posts, EngineLimits};
pub use error::{AdapterId, GpuError};
pub use params::{CONV2D_SHARED, GPU_SEPARABLE_TILE_RADIUS, MIN_UPDATE_SUM};
pub use port::PortEngine;
pub use shader_backend::{GpuBackend, PortBackend, ShaderBackend};
pub use workgroups::{target_groups, HARDWARE_TARGET_GROUPS, SOFTWARE_TARGET_GROUPS};
