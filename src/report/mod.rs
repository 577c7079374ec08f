//! Scoring and output: error metrics (RMS, CEP, R95, NEES, divergence), the posterior
//! Cramér–Rao bound, and SVG plots.

pub mod metrics;
pub mod pcrb;
pub mod plots;
