//! Scoring and output: error metrics (RMS, CEP, R95, NEES, divergence), the posterior
//! Cramér–Rao bound, SVG plots, GeoJSON tracks, the estimate CSV of a replay, the
//! pictures of `vtrn vo --debug`.

pub mod estimates;
pub mod flight;
pub mod geojson;
pub mod merge;
pub mod metrics;
pub mod montecarlo;
pub mod nav;
pub mod pcrb;
pub mod plots;
pub mod sweep;
pub mod vo_debug;
