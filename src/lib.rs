//! # vtrn — vision-based terrain-referenced navigation
//!
//! A UAV without GPS estimates its horizontal position from a downward camera
//! (homography visual odometry), a radar altimeter and a stored elevation map, fused by
//! a grid point-mass filter (PMF) whose heavy stages run as WGSL compute shaders on
//! wgpu, with a nalgebra CPU reference backend.
//!
//! ```text
//! terrain (DEM files, synthetic)  ─┐
//! sim (scenario → truth → sensors) ─┼─> sensor log ─> vision (homography VO) ─┐
//!                                   │                                          ├─> pmf (grid filter, Backend) ─> report
//!                                   └──────────────────────────────────────────┘
//! ```
//!
//! Where to start reading: [`terrain::Dem`] (the map and its frames), [`geo`] (the
//! local east/north frame of geographic DEMs), the filter in [`pmf`] (its
//! [`pmf::Backend`] trait, the f64 CPU backend and the wgpu backend), the homography
//! VO in [`vision`], then [`sim`] (scenarios, one flight in [`sim::flight`] — truth,
//! sensors and the three navigation solutions together, since they share one seeded
//! stream per run — and the Monte Carlo) and [`report`] (metrics, PCRB, plots).
//! [`mod@bench`] is the benchmark step shared by `vtrn bench` and the criterion benches.
//!
//! ## Frames and units
//! - Map frame: x east, y north, z up, metres ([`terrain`] explains projected and
//!   geographic DEMs).
//! - Camera frame: x right, y down, z along the optical axis; `X2 = R X1 + T`,
//!   `Nᵀ X1 = d` ([`vision`]).
//! - SI units everywhere inside; names carry units where ambiguous.

pub mod bench;
pub mod cli;
pub mod config;
pub mod error;
pub mod fsio;
pub mod geo;
pub mod pmf;
pub mod report;
pub mod sensor_log;
pub mod sim;
pub mod terrain;
pub mod vision;

pub use error::{Error, FormatKind, Location, Result};
