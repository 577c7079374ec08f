//! Simulation: scenarios, the INS error model, sensor logs, flights and Monte Carlo.
//!
//! - [`scenario`]: the scenario TOML (terrain, trajectory, camera, altimeter, attitude,
//!   INS, filter, Monte Carlo).
//! - [`ins`]: the horizontal INS error-state model (the pure-INS baseline).
//! - [`log`]: the sensor-log CSV every flight can be written to and replayed from.
//! - [`flight`]: one flight: truth, sensors, INS, vision-only and TRN solutions.
//! - [`montecarlo`]: many seeded flights in parallel and their statistics.

pub mod flight;
pub mod ins;
pub mod log;
pub mod montecarlo;
pub mod scenario;
