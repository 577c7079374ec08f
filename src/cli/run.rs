//! `vtrn run`: one simulated flight.
use clap::Args;
use std::path::PathBuf;

/// Arguments of `vtrn run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario TOML; without it, the built-in paper-rough scenario.
    pub scenario: Option<PathBuf>,
    /// Seed of the run's random generator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory for CSV and plots.
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
}

/// Runs `vtrn run`.
pub fn execute(_args: RunArgs) -> crate::Result<()> {
    println!("vtrn run: the flight simulation is not built yet (issue 6).");
    println!("What works now: `vtrn terrain info|sample|generate|render`.");
    Ok(())
}
