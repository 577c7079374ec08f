//! Simulation: scenarios, the INS error model, sensor logs, flights and Monte Carlo.
//!
//! - [`scenario`]: the scenario TOML (terrain, trajectory, camera, altimeter, attitude,
//!   INS, filter, Monte Carlo).
//! - [`ins`]: the horizontal INS error-state model (the pure-INS baseline).
//! - [`log`]: the sensor-log CSV every flight can be written to and replayed from.

pub mod ins;
pub mod log;
pub mod scenario;
