//! The CPU reference backend: f64 on nalgebra storage, rayon over grid rows.
//!
//! The density is a `DMatrix<f64>` of shape `nx × ny` (column j = grid row j, so the
//! flat index is `k = j·nx + i` as in [`Grid`](crate::pmf::Grid)). Every reduction is
//! computed per row in parallel and the per-row partial results are then combined
//! **sequentially in row order**, so results are bit-identical whatever the number of
//! threads.
//!
//! The files: `state.rs` holds [`CpuBackend`]'s state and the helpers every stage
//! uses; `backend.rs` its [`Backend`](crate::pmf::Backend) impl (density, prediction,
//! moments, re-grid); `update.rs` the log-domain measurement update over the per-row
//! log-likelihoods of `rows.rs`; `diffusion.rs` the separable, stencil and direct
//! diffusion passes and `fft.rs` the FFT one; `regrid.rs` the re-grid's resample; `vectorised.rs` the inner loops they
//! share, each built plain and for AVX2.

mod backend;
mod diffusion;
mod fft;
mod regrid;
mod rows;
mod state;
mod update;
mod vectorised;

pub use diffusion::STENCIL_MAX_TAPS;
pub use fft::next_smooth;
pub use state::CpuBackend;
