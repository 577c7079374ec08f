//! The navigator's layer: camera frames, altimeter, altitude and attitude in, positions
//! out, whether the frames come from disk (`vtrn nav`) or from the simulator's memory.
//!
//! Its inputs from disk:
//!
//! - [`telemetry`]: TELEMETRY.csv, the altimeter, altitude and airframe attitude
//!   readings (and the truth, for scoring), each row at its own time;
//! - [`frames`]: the frames of a directory and their times, from a `frames.csv` or a
//!   frame rate.
//!
//! The camera's mount on the airframe and the airframe's attitude are
//! [`crate::vision::mount`]'s; the camera file is [`crate::vision::camera_file`].
//!
//! Layering: nav names vision, pmf, terrain and the leaves (sensor_log, toml_input,
//! csv_input, fsio, geo, error); sim and cli name nav; vision and pmf never do.

pub mod frames;
pub mod telemetry;

pub use frames::{default_frames_csv, frame_times, write_frames_csv, FRAMES_CSV};
pub use telemetry::{Telemetry, TelemetryRow};
