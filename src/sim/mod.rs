//! Simulation: scenarios, the INS error model, flights, rendered camera frames, Monte
//! Carlo and the VO's per-pair accuracy. A simulated flight's sensors are written as a
//! [`crate::sensor_log`], the same contract a real flight's logs follow.
//!
//! - [`scenario`]: the scenario TOML (terrain, trajectory, camera, altimeter, attitude,
//!   INS, filter, Monte Carlo).
//! - [`ins`]: the horizontal INS error-state model (the pure-INS baseline).
//! - [`flight`]: one flight: truth, sensors, INS, vision-only and TRN solutions; its
//!   sensors' draws shared with the rendered flights are [`sensors`]'.
//! - [`plan`]: a scenario resolved once into what its flights need (track, camera,
//!   renderer, VO and navigator options) and each run's seeded streams.
//! - [`nav_flight`]: a rendered flight (`model = "render"`) flown by the navigator
//!   ([`crate::nav::Navigator`]), the real-frame path fed from memory.
//! - [`montecarlo`]: many seeded flights in parallel and their statistics.
//! - [`frames`]: camera frames rendered from the DEM (an albedo texture, ray casting,
//!   shading, sensor noise, PNG encoding), for `[camera] model = "render"` and
//!   `vtrn simulate --frames`.
//! - [`run_camera`]: the rendered camera of one run on its true track (poses, renderer,
//!   frames), for `vtrn simulate --frames` and [`vo_accuracy`].
//! - [`telemetry`]: a flight's TELEMETRY.csv and `frames.csv` for the navigator
//!   (`vtrn simulate --frames`).
//! - [`vo_accuracy`]: per-pair front-end and VO errors against the exact truth, rendered
//!   frames beside the point model.

pub mod faults;
pub mod flight;
pub mod frames;
pub mod ins;
pub mod montecarlo;
pub mod nav_flight;
pub mod plan;
pub mod run_camera;
pub mod scenario;
pub mod sensors;
pub mod shard;
pub mod sweep;
pub mod telemetry;
pub mod vo_accuracy;
pub mod vo_pair;
