//! Fixtures several test modules share: where things are ([`paths`]), running the
//! `vtrn` binary ([`cli`]), test DEMs ([`dem`]) and DTED files ([`dted`]), flights,
//! filter configurations and replays ([`filter`]), the shared GPU device ([`device`]), a
//! portable PRNG ([`rng`]) and a CSV reader ([`csv`]).

mod cli;
mod csv;
mod dem;
mod device;
mod dted;
mod filter;
pub mod online;
mod paths;
mod rng;

pub use cli::{stderr, vtrn, vtrn_in, vtrn_replay};
pub use csv::read_csv;
pub use dem::{analytic_dem, projected, projected_dem, rough};
pub use device::{gpu, Gpu};
pub use dted::dted_file;
pub use filter::{config, fly, new_filter, replay};
pub use paths::{data_dir, data_file, root, s, scratch, vtrn_bin};
pub use rng::SplitMix;
