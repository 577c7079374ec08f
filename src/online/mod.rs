//! `vtrn nav` online: frames as they are written, telemetry and position over the
//! wire, bounded latency.
//!
//! - [`link`]: what crosses between the runner and a telemetry source or a fix sink
//!   (the types both sides name: [`link::LinkEvent`], [`link::Fix`], the
//!   [`link::TelemetrySource`] and [`link::FixSink`] traits).
//! - [`mavlink`]: MAVLink 2 on UDP, a telemetry source and a fix sink.
//!
//! Layering: online names nav, pmf, vision, terrain and the leaves; cli names online.

pub mod link;
pub mod mavlink;
