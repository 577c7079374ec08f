//! `vtrn run`: one simulated flight, with a table and plots.

use crate::error::Result;
use crate::pmf::backend::BackendKind;
use crate::report::geojson;
use crate::report::metrics::method_metrics;
use crate::report::plots::{self, Series, BOUND_COLOR, INS_COLOR, TRN_COLOR, TRUE_COLOR, VO_COLOR};
use crate::sim::montecarlo::{self, RMS_SKIP_S};
use crate::sim::scenario::{BaselineStart, Scenario};
use crate::fsio::write_atomic;
use clap::Args;
use std::path::PathBuf;

/// Arguments of `vtrn run`.
///
/// Flies one flight of the scenario: truth, radar altimeter, camera frames through the
/// homography VO, the pure-INS and vision-only baselines and the vision-based TRN;
/// prints their errors and writes CSV files and SVG plots to --out, and the tracks as
/// GeoJSON (tracks.geojson, WGS84) when the terrain is geographic (DTED, HGT, or a
/// geographic GeoTIFF).
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario TOML, or a built-in name (paper-rough, paper-smooth). Default: paper-rough.
    pub scenario: Option<PathBuf>,
    /// Compute backend of the filter.
    #[arg(long, value_enum, default_value_t = BackendKind::Auto)]
    pub backend: BackendKind,
    /// GPU adapter to use (substring of its name; see `vtrn devices`).
    #[arg(long)]
    pub adapter: Option<String>,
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
    let kind = montecarlo::resolve(a.backend, a.adapter.as_deref())?;
    let terrain = scn.terrain()?;
    let started = std::time::Instant::now();
    let (r, f, est) = montecarlo::run_one(
        &scn,
        &terrain,
        a.seed,
        a.run_index,
        kind,
        a.adapter.as_deref(),
    )?;
    let secs = started.elapsed().as_secs_f64();
    std::fs::create_dir_all(&a.out).map_err(|e| crate::Error::io(&a.out, e))?;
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
    println!(
        "{:<13} {:>12} {:>14}",
        "method", "terminal (m)", "RMS > 10 s (m)"
    );
    for (name, e) in [
        ("pure INS", &r.ins),
        ("vision only", &r.vision_only),
        ("TRN", &r.trn),
    ] {
        let m = method_metrics(std::slice::from_ref(e), &f.times, RMS_SKIP_S, f64::INFINITY);
        println!("{name:<13} {:>12.1} {:>14.1}", m.cep_m, m.rms_m);
    }
    let b = r.pcrb.last().copied().unwrap_or(f64::NAN);
    println!(
        "PCRB at the end {b:.1} m; VO failures {}; flagged filter steps {}",
        r.vo_failures, r.flagged_steps
    );
    // CSV of the flight.
    let mut csv = String::from("t,true_x,true_y,ins_x,ins_y,vo_x,vo_y,trn_x,trn_y,trn_var_x,trn_cov_xy,trn_var_y,ins_err_m,vo_err_m,trn_err_m,pcrb_m,flags\n");
    for (k, e) in est.iter().enumerate() {
        let m = &e.moments;
        let (t, i, v) = (f.truth[k], f.ins[k], f.vo[k]);
        csv.push_str(&format!(
            "{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.4},{:.4},{:.4},{:.3},{:.3},{:.3},{:.3},{}\n",
            f.times[k], t[0], t[1], i[0], i[1], v[0], v[1], m.mean[0], m.mean[1], m.cov[0][0], m.cov[0][1], m.cov[1][1],
            r.ins[k][0].hypot(r.ins[k][1]), r.vision_only[k][0].hypot(r.vision_only[k][1]), r.trn[k][0].hypot(r.trn[k][1]),
            r.pcrb[k], e.flags
        ));
    }
    write_atomic(&a.out.join("flight.csv"), csv.as_bytes())?;
    crate::sensor_log::write(&a.out.join("log.csv"), &f.log)?;
    let pts = |v: &[[f64; 2]]| v.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>();
    let trn_pts: Vec<[f64; 2]> = est.iter().map(|e| e.moments.mean).collect();
    let s = |name, color, points, dashed| Series {
        name,
        color,
        points,
        dashed,
    };
    plots::track_map(
        &a.out.join("map.svg"),
        &format!("{}: tracks over the terrain", scn.name),
        &terrain.dem,
        terrain.center,
        &[
            s("true", TRUE_COLOR, pts(&f.truth), false),
            s("pure INS", INS_COLOR, pts(&f.ins), false),
            s("vision only", VO_COLOR, pts(&f.vo), false),
            s("TRN", TRN_COLOR, pts(&trn_pts), false),
        ],
    )?;
    let series = |sel: &dyn Fn([f64; 2]) -> f64| {
        [
            ("pure INS", INS_COLOR, &r.ins),
            ("vision only", VO_COLOR, &r.vision_only),
            ("TRN", TRN_COLOR, &r.trn),
        ]
        .into_iter()
        .map(|(n, c, e)| {
            s(
                n,
                c,
                f.times
                    .iter()
                    .zip(e.iter())
                    .map(|(&t, &v)| (t, sel(v)))
                    .collect(),
                false,
            )
        })
        .collect::<Vec<_>>()
    };
    plots::lines(
        &a.out.join("north_error.svg"),
        "north error",
        "time (s)",
        "m",
        &series(&|e| e[1]),
    )?;
    plots::lines(
        &a.out.join("east_error.svg"),
        "east error",
        "time (s)",
        "m",
        &series(&|e| e[0]),
    )?;
    let mut range = series(&|e| e[0].hypot(e[1]));
    range.push(s(
        "PCRB",
        BOUND_COLOR,
        f.times.iter().zip(&r.pcrb).map(|(&t, &b)| (t, b)).collect(),
        true,
    ));
    plots::lines(
        &a.out.join("range_error.svg"),
        "range error",
        "time (s)",
        "m",
        &range,
    )?;
    // GeoJSON needs latitude/longitude: only for terrain with a geographic frame.
    let geo = if let Some(frame) = terrain.dem.frame() {
        let t = |name, color, points| geojson::Track {
            name,
            color,
            points,
        };
        let v = geojson::tracks(
            frame,
            &[
                t("true", TRUE_COLOR, &f.truth),
                t("pure INS", INS_COLOR, &f.ins),
                t("vision only", VO_COLOR, &f.vo),
                t("TRN", TRN_COLOR, &trn_pts),
            ],
        );
        write_atomic(&a.out.join("tracks.geojson"), v.to_string().as_bytes())?;
        ", tracks.geojson"
    } else {
        ""
    };
    println!(
        "wrote {}/{{flight.csv, log.csv, map.svg, north_error.svg, east_error.svg, range_error.svg{geo}}}",
        a.out.display()
    );
    Ok(())
}
