//! vtrn's integration tests: one binary, one module per concern, shared fixtures in
//! `common`.
mod cli_newcomer;
mod cli_terrain;
mod common;
mod fuzz;
mod gpu;
mod gpu_batch;
mod hostile;
mod navigator;
mod pmf;
mod sim;
mod sim_render;
mod terrain_io_dem;
mod terrain_io_tiff;
mod terrain_synth;
mod vision;
mod vision_frames;
