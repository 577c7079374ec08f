//! Simulation: scenarios, the INS error model, flights and Monte Carlo. A simulated
//! flight's sensors are written as a [`crate::sensor_log`], the same contract a real
//! flight's logs follow.
//!
//! - [`scenario`]: the scenario TOML (terrain, trajectory, camera, altimeter, attitude,
//!   INS, filter, Monte Carlo).
//! - [`ins`]: the horizontal INS error-state model (the pure-INS baseline).
//! - [`flight`]: one flight: truth, sensors, INS, vision-only and TRN solutions.
//! - [`montecarlo`]: many seeded flights in parallel and their statistics.
//! - [`frames`]: camera frames rendered from the DEM (an albedo texture, ray casting,
//!   shading, sensor noise, PNG encoding), for `[camera] model = "render"` and
//!   `vtrn simulate --frames`.
//! - [`vo_accuracy`]: per-pair front-end and VO errors against the exact truth, rendered
//!   frames beside the point model.

pub mod flight;
pub mod frames;
pub mod ins;
pub mod montecarlo;
pub mod scenario;
pub mod vo_accuracy;
