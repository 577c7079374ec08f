//! `vtrn montecarlo`: many seeded flights in parallel, with a summary and plots.

use crate::error::Result;
use crate::report::montecarlo as report;
use crate::sim::montecarlo;
use clap::Args;
use std::path::PathBuf;

/// Arguments of `vtrn montecarlo`.
///
/// Runs N flights of the scenario, each from its own seed (derived from --seed and the
/// run index, so the result does not depend on --jobs), and writes to --out:
/// summary.json (RMS, CEP, R95, terminal mean, divergence rate per method; TRN NEES;
/// PCRB), rms.csv (per-step RMS curves), terminal.csv (per-run terminal errors),
/// rms_vs_time.svg and terminal_scatter.svg. Progress: a bar on a terminal, else a line
/// to stderr each minute (runs done, time elapsed and left).
#[derive(Debug, Args)]
pub struct MonteCarloArgs {
    /// Scenario TOML, or a built-in name (paper-rough, paper-smooth).
    pub scenario: PathBuf,
    /// Number of runs, [1, 1000000] [default: the scenario's [montecarlo] runs].
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = super::parse_count)]
    pub runs: Option<usize>,
    /// Seed [default: the scenario's [montecarlo] seed].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (0 = all cores). At most the core count and the number of runs
    /// are used: more threads would only take turns on the cores. A GPU batch
    /// (--batch ≥ 2) runs one thread per filter in the batch instead.
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// Print where the runs' time went: simulation (sensors and VO), each filter stage
    /// (predict, update, estimate, re-grid) and the PCRB, per run and as shares.
    #[arg(long)]
    pub profile: bool,
    #[command(flatten)]
    pub device: super::BackendArgs,
    /// GPU only: how many runs' filters are stepped together, each stage one dispatch
    /// and each step one submission for all of them. 0 = automatic: 64 on a software
    /// adapter (lavapipe), 1024 on a GPU, at most --runs and what the adapter's
    /// storage binding holds (4 × each prior grid); 1 = a backend of its own per run, on
    /// --jobs threads. Every B ≥ 2 gives the same results; B = 1 differs from them only
    /// by f32 rounding (other workgroup counts, within the parity tolerances).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=65535))]
    pub batch: u32,
    /// Output directory (created once the runs are done, so an interrupted study
    /// leaves none behind).
    #[arg(long, default_value = "out/montecarlo")]
    pub out: PathBuf,
}

/// Runs `vtrn montecarlo`.
pub fn execute(a: MonteCarloArgs) -> Result<()> {
    let scn = crate::sim::scenario::Scenario::load(&a.scenario)?;
    let runs = a.runs.unwrap_or(scn.montecarlo.runs);
    crate::sim::scenario::MonteCarloConfig::check_runs(runs)?;
    let seed = a.seed.unwrap_or(scn.montecarlo.seed);
    super::warn_all(&scn.filter.slow_warnings());
    crate::fsio::check_output_dir(&a.out)?;
    let bar = super::progress::Progress::new("montecarlo", "runs", runs);
    let progress = |n: usize| bar.set(n);
    let started = std::time::Instant::now();
    let plan = montecarlo::Plan {
        jobs: a.jobs,
        kind: a.device.resolve_backend()?,
        adapter: a.device.adapter.as_deref(),
        batch: a.batch as usize,
    };
    let batch = match plan.kind {
        crate::pmf::backend::BackendKind::Gpu => montecarlo::batch_size(&scn, runs, &plan)?,
        _ => {
            if a.batch > 1 {
                super::warn_all(&[format!(
                    "--batch {} applies to the GPU backend only; the CPU backend runs the flights on --jobs threads",
                    a.batch
                )]);
            }
            1
        }
    };
    let plan = montecarlo::Plan { batch, ..plan };
    let (summary, curves, results) = montecarlo::run_many(&scn, runs, seed, &plan, &progress)?;
    bar.finish();
    crate::fsio::create_dir(&a.out)?;
    report::write_outputs(&a.out, &scn.name, &summary, &curves, &results)?;
    let how = if batch > 1 {
        format!("GPU batch of {batch}")
    } else {
        format!("{} threads", montecarlo::threads(a.jobs, runs))
    };
    println!(
        "{} — {runs} runs, seed {seed}, {:.1} s ({how})",
        scn.name,
        started.elapsed().as_secs_f64(),
    );
    print!("{}", summary.table());
    if a.profile {
        print!("{}", report::profile_table(&results));
    }
    println!(
        "wrote {}/{{{}}}",
        a.out.display(),
        report::OUTPUT_FILES.join(", ")
    );
    Ok(())
}
