//! `vtrn montecarlo`: many seeded flights in parallel, with a summary and plots.

use crate::error::Result;
use crate::pmf::backend::BackendKind;
use crate::report::plots::{
    self, Series, BOUND_COLOR, INS_COLOR, SENSOR_BOUND_COLOR, TRN_COLOR, VO_COLOR,
};
use crate::sim::montecarlo;
use crate::fsio::write_atomic;
use clap::Args;
use std::io::IsTerminal;
use std::path::PathBuf;

/// Arguments of `vtrn montecarlo`.
///
/// Runs N flights of the scenario, each from its own seed (derived from --seed and the
/// run index, so the result does not depend on --jobs), and writes to --out:
/// summary.json (RMS, CEP, R95, terminal mean, divergence rate per method; TRN NEES;
/// PCRB), rms.csv (per-step RMS curves), terminal.csv (per-run terminal errors),
/// rms_vs_time.svg and terminal_scatter.svg.
#[derive(Debug, Args)]
pub struct MonteCarloArgs {
    /// Scenario TOML, or a built-in name (paper-rough, paper-smooth).
    pub scenario: PathBuf,
    /// Number of runs (default: the scenario's [montecarlo] runs).
    #[arg(long)]
    pub runs: Option<usize>,
    /// Seed (default: the scenario's [montecarlo] seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// Compute backend of the filter.
    #[arg(long, value_enum, default_value_t = BackendKind::Auto)]
    pub backend: BackendKind,
    /// GPU adapter to use (substring of its name; see `vtrn devices`). With a GPU
    /// backend, use --jobs 1 or 2: the runs share one device.
    #[arg(long)]
    pub adapter: Option<String>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `vtrn montecarlo`.
pub fn execute(a: MonteCarloArgs) -> Result<()> {
    let scn = crate::sim::scenario::Scenario::load(&a.scenario)?;
    let runs = a.runs.unwrap_or(scn.montecarlo.runs);
    if runs == 0 {
        return Err(crate::Error::invalid("--runs", "must be at least 1"));
    }
    let seed = a.seed.unwrap_or(scn.montecarlo.seed);
    std::fs::create_dir_all(&a.out).map_err(|e| crate::Error::io(&a.out, e))?;
    let bar = if std::io::stderr().is_terminal() {
        let b = indicatif::ProgressBar::new(runs as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} runs, eta {eta}",
            )
            .expect("valid template"),
        );
        Some(b)
    } else {
        None
    };
    let progress = |n: usize| {
        if let Some(b) = &bar {
            b.set_position(n as u64);
        }
    };
    let started = std::time::Instant::now();
    let (summary, curves, results) = montecarlo::run_many(
        &scn,
        runs,
        seed,
        a.jobs,
        a.backend,
        a.adapter.as_deref(),
        &progress,
    )?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let json = serde_json::to_string_pretty(&summary).expect("plain data serialises");
    write_atomic(&a.out.join("summary.json"), json.as_bytes())?;
    write_atomic(
        &a.out.join("rms.csv"),
        montecarlo::curves_csv(&curves).as_bytes(),
    )?;
    let mut term = String::from(
        "run,trn_e,trn_n,vision_only_e,vision_only_n,ins_e,ins_n,trn_nees,vo_failures\n",
    );
    for (i, r) in results.iter().enumerate() {
        let (t, v, n) = (r.trn.last(), r.vision_only.last(), r.ins.last());
        let (t, v, n) = (
            t.copied().unwrap_or_default(),
            v.copied().unwrap_or_default(),
            n.copied().unwrap_or_default(),
        );
        term.push_str(&format!(
            "{i},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.4},{}\n",
            t[0], t[1], v[0], v[1], n[0], n[1], r.final_nees, r.vo_failures
        ));
    }
    write_atomic(&a.out.join("terminal.csv"), term.as_bytes())?;
    let col = |k: usize| curves.iter().map(|c| (c[0], c[k])).collect::<Vec<_>>();
    let s = |name, color, points, dashed| Series {
        name,
        color,
        points,
        dashed,
    };
    plots::lines(
        &a.out.join("rms_vs_time.svg"),
        &format!("{}: radial RMS over {runs} runs", scn.name),
        "time (s)",
        "RMS error (m)",
        &[
            s("pure INS", INS_COLOR, col(3), false),
            s("vision only", VO_COLOR, col(2), false),
            s("TRN", TRN_COLOR, col(1), false),
            s("PCRB (filter model)", BOUND_COLOR, col(4), true),
            s("PCRB (sensor noise)", SENSOR_BOUND_COLOR, col(5), true),
        ],
    )?;
    let trn = &summary.methods["trn"];
    let pts: Vec<[f64; 2]> = results
        .iter()
        .filter_map(|r| r.trn.last().copied())
        .collect();
    plots::terminal_scatter(
        &a.out.join("terminal_scatter.svg"),
        &format!("{}: TRN terminal error, {runs} runs", scn.name),
        &pts,
        trn.cep_m,
    )?;
    println!(
        "{} — {runs} runs, seed {seed}, {:.1} s ({} threads)",
        scn.name,
        started.elapsed().as_secs_f64(),
        if a.jobs == 0 {
            rayon::current_num_threads()
        } else {
            a.jobs
        }
    );
    println!(
        "{:<12} {:>8} {:>8} {:>8} {:>18} {:>10}",
        "method", "RMS m", "CEP m", "R95 m", "terminal mean m", "diverged"
    );
    for (name, key) in [
        ("pure INS", "ins"),
        ("vision only", "vision_only"),
        ("TRN", "trn"),
    ] {
        let m = &summary.methods[key];
        println!(
            "{name:<12} {:>8.1} {:>8.1} {:>8.1} {:>8.1},{:>8.1} {:>9.1}%",
            m.rms_m,
            m.cep_m,
            m.r95_m,
            m.terminal_mean_m[0],
            m.terminal_mean_m[1],
            m.divergence_rate * 100.0
        );
    }
    println!(
        "TRN NEES mean {:.2} over converged runs (all runs: mean {:.2}, median {:.2}; 2 is consistent); VO failure rate {:.2}%",
        summary.trn_mean_nees_converged, summary.trn_mean_nees, summary.trn_median_nees, summary.vo_failure_rate * 100.0
    );
    println!(
        "PCRB RMS {:.1} m, at the end {:.1} m (the filter's model); with the sensors' own noise {:.1} m, at the end {:.1} m",
        summary.pcrb_rms_m, summary.pcrb_terminal_m, summary.pcrb_sensor_rms_m, summary.pcrb_sensor_terminal_m
    );
    println!(
        "wrote {}/{{summary.json, rms.csv, terminal.csv, rms_vs_time.svg, terminal_scatter.svg}}",
        a.out.display()
    );
    Ok(())
}
