//! # vtrn — vision-based terrain-referenced navigation
//!
//! A UAV without GPS estimates its horizontal position from a downward camera
//! (homography visual odometry), a radar altimeter and a stored elevation map, fused by
//! a grid point-mass filter (PMF) whose heavy stages run as WGSL compute shaders on
//! wgpu, with a nalgebra CPU reference backend.
//!
//! ```text
//! terrain (DEM files, synthetic)  ─┐
//! camera frames (files, rendered) ─┼─> vision (homography VO) ─┐
//! sim (scenario → truth → sensors) ┘                           ├─> sensor_log ─> pmf (grid filter, Backend) ─> report
//! radar altimeter ─────────────────────────────────────────────┘
//! ```
//!
//! The [`sensor_log`] is the contract between the sensors and the filter: [`sim`]
//! writes it for a simulated flight, a real flight's tools write the same CSV, and
//! [`pmf`] reads it without knowing where it came from.
//!
//! ## Crate map (dependencies point one way, down this list)
//!
//! - [`cli`]: one module per subcommand: arguments → resolved options → one library
//!   call → report writers; it alone parses arguments (clap) and prints. No library
//!   module names it.
//! - [`sim`]: scenarios, one flight in [`sim::flight`] (truth, sensors and the three
//!   navigation solutions together, since they share one seeded stream per run),
//!   rendered camera frames ([`sim::frames`]), the VO's per-pair accuracy and the Monte
//!   Carlo. Uses nav, pmf, vision, report and terrain.
//! - [`report`]: metrics (RMS, CEP, R95, NEES, quantiles), the PCRB, the Monte Carlo
//!   summary and the files of `vtrn run` and `vtrn montecarlo`, plots, GeoJSON, the
//!   estimate CSV. Names pmf's estimates, never sim.
//! - [`nav`]: the navigator of camera frames from disk or memory and its inputs
//!   (TELEMETRY.csv, `frames.csv`). Above vision and pmf, below sim and cli: names
//!   vision, pmf, terrain and the leaves, never sim, report or cli.
//! - [`pmf`]: the filter ([`pmf::Backend`] trait, the f64 CPU backend
//!   [`pmf::backend::cpu`], the wgpu backend [`pmf::backend::gpu`] with its shaders in
//!   `shaders/`), its configuration and the replay of a sensor log. Names terrain,
//!   never sim, vision, report or cli.
//! - [`vision`]: the image front end (frames → correspondences) and the homography VO.
//!   Names terrain (for simulated features and DEM depths), never pmf or sim.
//! - [`terrain`] ([`terrain::Dem`]: the map and its frames; readers, synthesis,
//!   shaded-relief rendering, plane fits) and [`geo`] (the local east/north frame of
//!   geographic DEMs). Name nothing above them.
//! - Leaves every module may use: [`sensor_log`], [`toml_input`] (TOML parsing and
//!   range checks), [`csv_input`] (the CSV readers' header, cell and time checks),
//!   [`fsio`] (whole-file reads, atomic writes, file extensions, image lists),
//!   [`simd`] (CPU feature detection), [`error`] (which names only the leaf error
//!   types [`pmf::backend::gpu::error`] and [`vision::error`]).
//!
//! Where to start reading: [`terrain::Dem`], then [`pmf`] and its driver
//! [`pmf::filter`], the VO in [`vision`], then [`sim`] and [`report`].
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
pub mod csv_input;
pub mod error;
pub mod fsio;
pub mod geo;
pub mod nav;
pub mod online;
pub mod pmf;
pub mod report;
pub mod sensor_log;
pub mod sim;
pub mod simd;
pub mod terrain;
pub mod toml_input;
pub mod vision;

pub use error::{Error, FormatKind, Location, Result};
