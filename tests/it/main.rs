//! vtrn's integration tests: one binary, one module per concern, shared fixtures in
//! `common`.
mod common;
mod gpu;
mod pmf;
