//! The compute backends of the point-mass filter.
//!
//! # Design
//!
//! A [`Backend`] owns the density on its grid and the terrain, and performs one filter
//! stage per method; the driver ([`crate::pmf::filter`]) owns the recursion and the
//! decisions (when to re-grid, what to flag) and never sees how a backend stores its
//! data. Results come back as f64 whatever the backend computes in. The CPU backend
//! ([`cpu::CpuBackend`]) is the f64 reference; a GPU backend must match it within the
//! parity tolerances of the test suite. The same test bodies run on every backend.
//!
//! Stage contract (all positions in the map frame, metres):
//! - [`Backend::update`]: `p_k ← p_k · exp(ℓ_k − m) / S` with
//!   `ℓ_k = −½ (y − h(x_k))² / σ²`, h the bilinear DEM height, `m = max ℓ` over cells
//!   with mass, S the sum. Cells outside the DEM or touching a void have ℓ = −∞ (zero
//!   likelihood). When no cell with mass has finite likelihood (or S underflows) the
//!   density is left unchanged and [`UpdateOutcome::applied`] is false.
//!   `log_evidence = m + ln S − ½ ln(2πσ²)` is `ln p(y | Y_{t−1})`.
//! - [`Backend::predict`]: translates the grid centre by `shift` and convolves the
//!   density with the cell-integrated Gaussian of covariance `Q` (zero padding), then
//!   renormalises; returns the mass that left the grid.
//! - [`Backend::estimate`]: the [`Moments`] of the current density.
//! - [`Backend::regrid`]: bilinear resampling onto a new grid, zero outside the old one,
//!   negatives clamped, renormalised.
//!
//! # Layout
//!
//! - `interface.rs`: the [`Backend`] trait and its forwarding impls (`&mut B`,
//!   `Box<dyn Backend>`), and [`mass_outside_of`], its default `mass_outside`.
//! - `stages.rs`: what the stages take and return ([`Measurement`], [`Prediction`],
//!   [`UpdateOutcome`], [`StepOutcome`], [`Moments`]), [`DiffusionMethod`] and
//!   [`DeviceClass`].
//! - `checks.rs`: the input checks every backend runs ([`validate_density`],
//!   [`validate_measurement`], [`noise_in_cells`]).
//! - `select.rs`: [`BackendKind`], [`select()`] and [`resolve`], which return the
//!   warning of an `auto` that falls back to the CPU for the caller to show.
//! - [`cpu`] and [`gpu`]: the two backends.

mod checks;
pub mod cpu;
pub mod gpu;
mod interface;
mod select;
mod stages;

pub use checks::{noise_in_cells, validate_density, validate_measurement};
pub use interface::{mass_outside_of, Backend};
pub use select::{resolve, select, BackendKind, Resolved, Selection};
pub use stages::{DeviceClass, DiffusionMethod, Measurement, Moments, Prediction};
pub use stages::{StepOutcome, UpdateOutcome};
pub use stages::{AUTO_SEPARABLE_MAX_RADIUS, BORDER_CELLS, MAX_DIRECT_CELLS};
