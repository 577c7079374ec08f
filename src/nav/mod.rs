//! The navigator: frames, altimeter, altitude and attitude in time order → positions.

pub mod navigator;
pub mod samples;
pub mod vo_step;
