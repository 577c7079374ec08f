//! vtrn's integration tests: one binary, one module per concern, shared fixtures in
//! `common`.
mod common;
mod cli_terrain;
mod terrain_io_dem;
