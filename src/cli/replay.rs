//! `vtrn replay`: the point-mass filter over a recorded sensor log.

use crate::error::{FormatKind, Location, Result};
use crate::pmf::backend::BackendKind;
use crate::pmf::{input_check, replay, FilterFile, Prior};
use crate::report::estimates;
use crate::sensor_log as log;
use crate::terrain::io;
use crate::terrain::Dem;
use clap::Args;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Arguments of `vtrn replay`.
///
/// The log is CSV with a header: t (s, strictly increasing), dx, dy (odometry east and
/// north since the previous row, m), alt (vehicle altitude above the DEM datum, m),
/// agl (radar altimeter, m; empty = no reading), optionally true_x, true_y (truth, map
/// frame) and q_xx, q_xy, q_yy (per-step odometry covariance, m²). Extra columns are
/// ignored. Positions are in the DEM's map frame: projected DEMs use their own
/// coordinates, geographic DEMs the local east/north frame centred on the DEM (see
/// `vtrn terrain info`).
///
/// The summary counts the altimeter updates that were skipped (no terrain height under
/// the density) or beyond 5σ of every cell. One `warning:` line each (on stderr, the
/// file still written) when the inputs look as if they do not belong together: most
/// updates skipped or beyond 5σ; the log's first 20 readings not fitting the DEM within
/// 3σ of the prior (and where on the DEM they do fit); a time step that varies by more
/// than 2× (the filter's noise is per row); no process noise at all.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Elevation model (.hgt, .dt0/.dt1/.dt2, .tif, .asc).
    #[arg(long)]
    pub dem: PathBuf,
    /// Sensor log CSV.
    #[arg(long)]
    pub log: PathBuf,
    /// Filter configuration TOML (`[prior]`, `[grid]`, `[noise]`, `[altimeter]`; see the
    /// README).
    #[arg(long)]
    pub config: PathBuf,
    #[command(flatten)]
    pub device: super::BackendArgs,
    /// Output estimate CSV: t,x,y,var_x,cov_xy,var_y,map_x,map_y,log_evidence,cells,flags,...
    #[arg(long, default_value = "out/replay/est.csv")]
    pub out: PathBuf,
}

/// Runs `vtrn replay`.
pub fn execute(a: ReplayArgs) -> Result<()> {
    // Validate every input and output path before any work or output.
    crate::fsio::check_outputs(
        &[
            ("--dem", &a.dem),
            ("--log", &a.log),
            ("--config", &a.config),
        ],
        &[("--out", &a.out)],
    )?;
    let cfg = FilterFile::load(&a.config)?;
    let rows = log::read(&a.log)?;
    super::warn_all(&cfg.slow_warnings());
    let prior_sigma = [cfg.prior.sigma_x, cfg.prior.sigma_y];
    let step_sigma = log::largest_step_sigma_m(&rows);
    super::warn_all(&cfg.tuning().step_noise_warnings(prior_sigma, step_sigma));
    let (dem, prior) = dem_and_prior(&a.dem, &cfg, &a.config)?;
    let be = a.device.select_backend(BackendKind::Auto)?;
    let name = be.name();
    let est = replay::run(be, dem.clone(), cfg.tuning(), prior, &rows)?;
    crate::fsio::create_parent_dir(&a.out)?;
    crate::fsio::write_csv(&a.out, &estimates::estimates_csv(&est, &rows, &dem))?;
    // With `--out -` the estimates are on stdout: the summary goes to stderr.
    let to_stderr = crate::fsio::is_stdout(&a.out);
    let last = est.last().expect("a log has at least one row");
    let flagged = est.iter().filter(|e| e.flags.0 != 0).count();
    super::say(
        to_stderr,
        format!(
            "replayed {} rows on {} → {}",
            est.len(),
            name,
            a.out.display()
        ),
    );
    super::say(
        to_stderr,
        format!(
            "final estimate x {:.1} m, y {:.1} m, σ {:.1} × {:.1} m; {} rows flagged",
            last.moments.mean[0],
            last.moments.mean[1],
            last.moments.cov[0][0].sqrt(),
            last.moments.cov[1][1].sqrt(),
            flagged
        ),
    );
    let tally = input_check::UpdateTally::of(&est);
    println!("{}", tally.summary());
    if let Some(s) = estimates::error_summary(&est, &rows) {
        super::say(
            to_stderr,
            format!(
                "error vs truth: final {:.1} m, RMS {:.1} m, max {:.1} m",
                s.final_m, s.rms_m, s.max_m
            ),
        );
    }
    let fit = input_check::readings_fit(&dem, &rows, cfg.noise.altimeter_bias, &prior);
    let sigma = cfg.noise.measurement_sigma();
    super::warn_all(&input_check::warnings(&tally, fit.as_ref(), &prior, sigma));
    super::warn_all(&input_check::step_checks(&rows, &cfg.noise));
    Ok(())
}

/// Opens the DEM of a filter file `cfg` (read from `config`) in the file's `[frame]`
/// (geographic DEMs only), and the prior on it, refusing a prior mean outside the map.
pub(crate) fn dem_and_prior(
    dem_path: &Path,
    cfg: &FilterFile,
    config: &Path,
) -> Result<(Arc<Dem>, Prior)> {
    let mut dem = io::open(dem_path)?;
    if let Some(f) = &cfg.frame {
        if !dem.is_geographic() {
            return Err(crate::Error::format(
                config,
                Location::Key("frame".into()),
                FormatKind::BadValue,
                format!(
                    "the DEM {} is projected (map coordinates in its own units); [frame] is for geographic DEMs only: remove it",
                    dem_path.display()
                ),
            ));
        }
        dem = dem.with_frame(crate::geo::LocalFrame::new(f.origin_lat, f.origin_lon))?;
    }
    let dem = Arc::new(dem);
    let prior = cfg.prior_on(&dem)?;
    let (xa, xb, ya, yb) = dem.map_extent();
    let [px, py] = prior.mean;
    if !(px >= xa && px <= xb && py >= ya && py <= yb) {
        return Err(crate::Error::format(
            config,
            Location::Key("prior".into()),
            FormatKind::BadValue,
            format!(
                "the prior mean ({px:.1}, {py:.1}) lies outside the DEM {} (x {xa:.1}..{xb:.1}, y {ya:.1}..{yb:.1} in its map frame; `vtrn terrain info` prints it)",
                dem_path.display()
            ),
        ));
    }
    Ok((dem, prior))
}
