//! The navigator's layer: camera frames, altimeter, altitude and attitude in, positions
//! out, whether the frames come from disk (`vtrn nav`) or from memory.
//!
//! - [`navigator`]: [`Navigator`], one flight's state (the front end's previous frame,
//!   the VO, the point-mass filter), fed samples in time order; per frame the estimate,
//!   the VO step it used and a status. Its parts: [`samples`] (the time-ordered sample
//!   buffers: attitude by slerp, altimeter and altitude nearest within a window) and
//!   [`vo_step`] (the VO step with DEM depths at the filter's estimate, the position's
//!   uncertainty in its covariance, the plane fallback).
//! - [`offline`]: a recorded flight (telemetry rows and frames at their own times) fed
//!   through a navigator in time order.
//! - [`telemetry`]: TELEMETRY.csv, the altimeter, altitude and airframe attitude
//!   readings (and the truth, for scoring), each row at its own time;
//! - [`frames`]: the frames of a directory and their times, from a `frames.csv` or a
//!   frame rate.
//! - `vtrn vo`'s VO without a map or filter: [`vo_run`] (the inputs' checks, the pair
//!   loop, the sensor log and its failed-pair policy), [`poses`] (POSES.csv: parser,
//!   checks, writer), [`vo_csv`] (VO.csv: row, writer and reader), [`vo_debug`] (a
//!   pair's debug image).
//!
//! The camera's mount on the airframe and the airframe's attitude are
//! [`crate::vision::mount`]'s; the camera file is [`crate::vision::camera_file`].
//!
//! Layering: nav names vision, pmf, terrain and the leaves (sensor_log, toml_input,
//! csv_input, fsio, geo, error); sim, report and cli name nav; vision and pmf never do.

pub mod frames;
pub mod navigator;
pub mod offline;
pub mod poses;
pub mod samples;
pub mod telemetry;
pub mod vo_csv;
pub mod vo_debug;
pub mod vo_run;
pub mod vo_step;

pub use frames::{default_frames_csv, frame_times, write_frames_csv, FRAMES_CSV};
pub use navigator::{NavOptions, NavStatus, NavStep, Navigator, VoMethod, VoStep};
pub use telemetry::{Telemetry, TelemetryRow};
