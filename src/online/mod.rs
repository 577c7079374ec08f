//! `vtrn nav` online: frames as they are written, telemetry and position over the
//! wire, bounded latency.
//!
//! - [`link`]: what crosses between the runner and a telemetry source or a fix sink
//!   (the types both sides name: [`link::LinkEvent`], [`link::Fix`], the
//!   [`link::TelemetrySource`] and [`link::FixSink`] traits).
//! - [`runner`]: the loop (frames, telemetry, the navigator, the outputs, the end on a
//!   signal or an idle timeout); [`order`]: the order in which telemetry meets the
//!   frames, which makes an online run equal `vtrn nav` on its recording.
//! - [`follow`]: the frames of a directory as they are written (never read half-way;
//!   the newest taken when the navigator is busy); [`frame_clock`]: their times.
//! - [`csv_source`]: a TELEMETRY.csv played at its times, a
//!   [`link::TelemetrySource`].
//! - [`sinks`]: the estimate log (CSV or NDJSON, flushed per row); [`stats`]: the
//!   latency histogram, the status line and the summary; [`record`]: `--record DIR`;
//!   [`signal`]: SIGINT / SIGTERM as a flag.
//! - [`mavlink`]: MAVLink 2 on UDP, a telemetry source and a fix sink.
//!
//! Layering: online names nav, pmf, vision, terrain and the leaves; cli names online.

pub mod csv_source;
pub mod follow;
pub mod frame_clock;
pub mod link;
pub mod mavlink;
pub mod order;
pub mod record;
pub mod runner;
pub mod signal;
pub mod sinks;
pub mod stats;
