//! `vtrn simulate`: one flight's sensor log, replayable with `vtrn replay`.

use crate::error::Result;
use crate::sim::flight::{self, run_seed};
use crate::sim::scenario::Scenario;
use crate::terrain::io;
use clap::Args;
use std::path::{Path, PathBuf};

/// Arguments of `vtrn simulate`.
///
/// Writes the sensor log of one flight (t, dx, dy from the VO, alt, agl, truth, and the
/// VO covariance q_xx, q_xy, q_yy) and, beside it, the filter configuration
/// (`<log>.filter.toml`, with the prior drawn for this run and, for geographic DEMs, the
/// local frame) and the map the flight used (`<log>.dem.tif`: the synthetic map or the
/// DEM file's window), then prints the `vtrn replay` command that filters it.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Scenario TOML, or a built-in name (paper-rough, paper-smooth).
    pub scenario: PathBuf,
    /// Seed (run 0 of a Monte Carlo with this seed).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output sensor log (CSV).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `vtrn simulate`.
pub fn execute(a: SimulateArgs) -> Result<()> {
    let scn = Scenario::load(&a.scenario)?;
    let terrain = scn.terrain()?;
    let f = flight::simulate(&scn, &terrain, run_seed(a.seed, 0))?;
    let stem = a.out.with_extension("");
    let cfg_path = PathBuf::from(format!("{}.filter.toml", stem.display()));
    let mut cfg = scn.filter.clone();
    cfg.prior.x = Some(f.prior_mean[0]);
    cfg.prior.y = Some(f.prior_mean[1]);
    // The map the flight was simulated on (a file's window, or the synthetic map),
    // so that the replay sees the same terrain support; for a geographic DEM the log
    // is in the scenario's local frame, which the configuration's [frame] names.
    if let Some(fr) = terrain.dem.frame() {
        cfg.frame = Some(crate::pmf::config::FrameConfig {
            origin_lat: fr.lat0_deg,
            origin_lon: fr.lon0_deg,
        });
    }
    let dem_path = PathBuf::from(format!("{}.dem.tif", stem.display()));
    crate::fsio::create_parent_dir(&a.out)?;
    io::save(&terrain.dem, &dem_path)?;
    let toml =
        toml::to_string(&cfg).map_err(|e| crate::Error::invalid("filter config", e.to_string()))?;
    finish(&a, &f, &cfg_path, &toml, &dem_path)
}

fn finish(
    a: &SimulateArgs,
    f: &flight::Flight,
    cfg_path: &Path,
    toml: &str,
    dem: &Path,
) -> Result<()> {
    crate::fsio::write_atomic(cfg_path, toml.as_bytes())?;
    crate::sensor_log::write(&a.out, &f.log)?;
    println!(
        "wrote {} ({} rows, {} VO failures), {} and {}",
        a.out.display(),
        f.log.len(),
        f.vo_failures,
        cfg_path.display(),
        dem.display()
    );
    let est = PathBuf::from(format!("{}.est.csv", a.out.with_extension("").display()));
    println!(
        "replay it: vtrn replay --dem {} --log {} --config {} --out {}",
        dem.display(),
        a.out.display(),
        cfg_path.display(),
        est.display()
    );
    Ok(())
}
