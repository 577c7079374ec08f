//! Simulation and sensor logs. [`log`] is the sensor-log CSV every flight can be
//! written to and replayed from.

pub mod log;
