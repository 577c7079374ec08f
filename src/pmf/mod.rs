//! The grid point-mass filter (the paper's eqs. 7–13): translate the grid rather than
//! resample it, diffuse with cell-integrated kernels, update in the log domain,
//! re-grid from the moments.
//!
//! - [`grid`]: grid geometry (centre, spacing, odd counts, rotation).
//! - [`kernel`]: cell-integrated Gaussian diffusion kernels.
//! - [`backend`]: the [`backend::Backend`] trait (the stage contract), its stage
//!   values and input checks, and choosing a backend ([`backend::select()`]); with
//!   - [`backend::cpu`]: the f64 CPU reference backend (rayon, vectorised kernels, FFT);
//!   - [`backend::gpu`]: the wgpu backend: the stages as f32 WGSL compute shaders, the
//!     shared device and its buffers, the shaders' line-by-line CPU ports (tests
//!     without an adapter), and many filters stepped together in one batch (the GPU
//!     Monte Carlo).
//! - [`filter`]: the backend-independent recursion, re-gridding and health flags.
//! - [`integrity`]: whether a fix may be used (converging, converged, lost,
//!   re-acquiring) from the filter's own statistics.
//! - [`config`]: the filter's tuning, the per-flight prior, and the TOML filter file.
//! - [`replay`]: running the filter over a [`crate::sensor_log`].
//! - [`input_check`]: whether a log, a DEM and a filter file belong together.
//!
//! The model: `x_{t+1} = x_t + u_t + w_t`, `w_t ~ N(0, Q_t)` (horizontal position,
//! map frame, metres); `y_t = h(x_t) + v_t`, `v_t ~ N(0, σ_alt² + σ_map²)` with h the
//! DEM's bilinear height and y_t the measured terrain height
//! `alt − (agl − altimeter_bias)`.

pub mod altimeter_state;
pub mod altimetry;
pub mod backend;
pub mod config;
pub mod filter;
pub mod grid;
pub mod input_check;
pub mod integrity;
pub mod kernel;
pub mod replay;

pub use backend::{Backend, DiffusionMethod, Measurement, Moments};
pub use config::{FilterConfig, FilterFile, Prior};
pub use filter::{Estimate, Filter, Flags, StageTimes, Step};
pub use grid::Grid;
