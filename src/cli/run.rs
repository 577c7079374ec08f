//! `vtrn run`: one simulated flight, with a table and plots.

use crate::error::Result;
use crate::report::flight::FlightRecord;
use crate::sim::montecarlo;
use crate::sim::scenario::{BaselineStart, Scenario};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `vtrn run`.
///
/// Flies one flight of the scenario: truth, radar altimeter, camera frames through the
/// homography VO (with `[camera] model = "render"`: frames rendered from the DEM and
/// flown through the navigator of `vtrn nav`, VO with DEM depths and filter in one
/// pass), the pure-INS and vision-only baselines and the vision-based TRN;
/// prints their errors and writes CSV files and SVG plots to --out, and the tracks as
/// GeoJSON (tracks.geojson, WGS84) when the terrain is geographic (DTED, HGT, or a
/// geographic GeoTIFF).
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario TOML, or a built-in name (paper-rough, paper-smooth). Default: paper-rough.
    pub scenario: Option<PathBuf>,
    #[command(flatten)]
    pub device: super::BackendArgs,
    /// Seed (the same seed gives the same random draws on any machine and thread count).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Which run of a Monte Carlo with this seed to fly (reproduces `vtrn montecarlo`'s
    /// run of that index, e.g. one listed in its terminal.csv).
    #[arg(long, default_value_t = 0)]
    pub run_index: u64,
    /// Output directory (created if missing).
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
}

/// Loads the named scenario, or the built-in default.
pub fn load_scenario(p: &Option<PathBuf>) -> Result<Scenario> {
    match p {
        Some(p) => Scenario::load(p),
        None => Ok(Scenario::builtin_default()),
    }
}

/// Runs `vtrn run`.
pub fn execute(a: RunArgs) -> Result<()> {
    let scn = load_scenario(&a.scenario)?;
    let kind = a.device.resolve_backend()?;
    let terrain = scn.terrain()?;
    super::warn_all(&scn.filter.slow_warnings());
    crate::fsio::create_dir(&a.out)?;
    if scn.camera.model == crate::sim::scenario::FrameModel::Render {
        // A rendered flight takes tens of seconds before its first output.
        eprintln!(
            "vtrn run: rendering {} camera frames of {} × {} px and running them through the image front end…",
            (scn.trajectory.duration_s * scn.camera.rate_hz).floor() as u64 + 1,
            scn.camera.width_px,
            scn.camera.height_px
        );
    }
    let started = std::time::Instant::now();
    let montecarlo::RunOutput {
        result: r,
        flight: f,
        estimates: est,
    } = montecarlo::run_one(
        &scn,
        &terrain,
        a.seed,
        a.run_index,
        kind,
        a.device.adapter.as_deref(),
    )?;
    let secs = started.elapsed().as_secs_f64();
    println!(
        "vtrn run — scenario {} ({}), seed {}, run {}, {} frames, {:.1} s of compute",
        scn.name,
        scn.description,
        a.seed,
        a.run_index,
        f.times.len(),
        secs
    );
    let fix_err = (f.prior_mean[0] - f.truth[0][0]).hypot(f.prior_mean[1] - f.truth[0][1]);
    println!(
        "initial fix {fix_err:.1} m from the truth (TRN prior σ {} m × {} m); {}",
        scn.filter.prior.sigma_x,
        scn.filter.prior.sigma_y,
        match scn.baselines.start {
            BaselineStart::Fix => "INS and vision only start from the fix too",
            BaselineStart::Truth => "INS and vision only start from the truth (drift only)",
        }
    );
    let record = FlightRecord {
        times: &f.times,
        truth: &f.truth,
        ins: &f.ins,
        vo: &f.vo,
        estimates: &est,
        score: &r,
        log: &f.log,
    };
    print!("{}", record.table());
    let b = r.pcrb.last().copied().unwrap_or(f64::NAN);
    println!(
        "PCRB at the end {b:.1} m; VO failures {}; flagged filter steps {}",
        r.vo_failures, r.flagged_steps
    );
    let files = record.write_outputs(&a.out, &scn.name, &terrain.dem, terrain.center)?;
    println!("wrote {}/{{{}}}", a.out.display(), files.join(", "));
    Ok(())
}
