//! The GPU backend: the filter's stages as WGSL compute shaders on wgpu, in f32.
//!
//! # Layout
//!
//! - `shaders/*.wgsl` (crate root): one entry point per file plus `common.wgsl`;
//!   [`shaders`] is their table, one row per shader (source, bindings, params size,
//!   partial type); [`params`] holds the Rust copies of their params structs, of the
//!   per-filter [`params::Bases`] and of `common.wgsl`'s constants.
//! - [`engine`]: the [`engine::Op`] list the host logic emits, the [`Engine`] trait
//!   that runs it, the bounds check every engine applies first
//!   ([`engine::check_in_range`]) and the DEM as every engine binds it ([`dem_posts`]).
//! - [`shader_backend`]: [`ShaderBackend`], the [`Backend`] contract run as the shader
//!   pipeline on any engine: [`GpuBackend`] on wgpu, [`PortBackend`] on the shaders'
//!   CPU twins.
//! - [`port`]: the shaders' CPU twins ("ports": line-by-line f32 CPU versions of the
//!   WGSL shaders) and [`PortEngine`], the engine that runs them, so tests check the
//!   host logic without an adapter and compare the GPU with them op by op.
//! - [`mod@adapters`]: the process's wgpu instance and its adapters, best first
//!   ([`adapters()`]), chosen by name or index.
//! - [`context`]: [`GpuContext`], the device opened on one adapter and shared by the
//!   process: its queue, its pipelines (built once per device by the private
//!   `pipelines`, labelled `vtrn.<shader>`), its error capture and its DEM cache.
//! - [`arena`]: [`Arena`], the buffers of one or many filters on a device and the
//!   execution of their op lists, several filters per dispatch (each dispatch's y
//!   dimension is its filters, each filter's data found through its item's
//!   [`params::Bases`]; the private `merge` turns the lists into dispatches), and
//!   [`Transfers`], the round trips that cost.
//! - [`wgpu_engine`]: [`WgpuEngine`], the engine of one filter (an arena of one).
//! - [`batch`]: [`GpuBatch`], many filters stepped together by their own threads, one
//!   dispatch per stage and one submission per step for all of them.
//! - [`workgroups`]: the workgroups a dispatch aims at per device class
//!   ([`target_groups`]).
//! - [`error`]: [`GpuError`], the backend's typed errors.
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
//!   lane-wise and fold `(x + y) + (z + w)`, mirrored by the CPU twins.
//! - The convolutions, `loglik` and `regrid` stay scalar: a grid row starts at
//!   `j·nx`, and with the odd row widths of a centred grid rows are not 16-byte
//!   aligned, and vec4 row loads would need a padded row stride through every pass,
//!   the ports and the read-backs.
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
//!
//! [`Backend`]: crate::pmf::Backend
//! [`Backend::run_step`]: crate::pmf::Backend::run_step
//! [`Engine`]: engine::Engine
//! [`Error::TooLarge`]: crate::Error::TooLarge

pub mod adapters;
pub mod arena;
pub mod batch;
pub mod context;
pub mod engine;
pub mod error;
mod merge;
pub mod params;
mod pipelines;
pub mod port;
pub mod shader_backend;
pub mod shaders;
pub mod wgpu_engine;
pub mod workgroups;

pub use adapters::{adapters, AdapterReport};
pub use arena::{Arena, Transfers};
pub use batch::{BatchEngine, BatchedGpuBackend, GpuBatch};
pub use context::GpuContext;
pub use engine::{dem_posts, EngineLimits};
pub use error::{AdapterId, GpuError};
pub use params::{CONV2D_SHARED, GPU_SEPARABLE_TILE_RADIUS, MIN_UPDATE_SUM};
pub use port::PortEngine;
pub use shader_backend::{GpuBackend, PortBackend, ShaderBackend};
pub use wgpu_engine::WgpuEngine;
pub use workgroups::{target_groups, HARDWARE_TARGET_GROUPS, SOFTWARE_TARGET_GROUPS};
