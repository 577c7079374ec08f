//! `vtrn montecarlo`: many seeded flights in parallel, with a summary and plots.

use crate::error::Result;
use crate::report::montecarlo as report;
use crate::sim::montecarlo;
use clap::Args;

pub mod or_subcommand;
use std::path::PathBuf;

/// `vtrn montecarlo`: a Monte Carlo (or one shard of it), or `vtrn montecarlo merge`.
pub type MonteCarloCli = or_subcommand::OrSubcommand<MonteCarloArgs, MonteCarloCommand>;

/// Subcommands of `vtrn montecarlo`.
#[derive(Debug, clap::Subcommand)]
pub enum MonteCarloCommand {
    /// Merge the shard directories of one Monte Carlo (written by `vtrn montecarlo …
    /// --shard K/N --out SHARD_DIR`) into its outputs: summary.json, rms.csv,
    /// terminal.csv and the plots, byte for byte those of the single-process run.
    /// Shards may be given in any order; shards of another scenario, seed, run count,
    /// backend or vtrn build, and shards whose runs overlap or leave runs out, are
    /// refused with an error naming the shard.
    Merge(MergeArgs),
}

/// Arguments of `vtrn montecarlo merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Shard directories.
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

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
    /// Run only shard K of N (1 ≤ K ≤ N): the runs ⌊(K−1)·R/N⌋ to ⌊K·R/N⌋ − 1 of the R
    /// runs. --out is then the shard's directory (shard.json and runs.bin, written
    /// under a hidden name and renamed into place when complete: a shard killed
    /// half-way leaves nothing a merge accepts); `vtrn montecarlo merge` combines the
    /// shards into exactly the outputs of the whole run. Each run's draws depend only on
    /// the seed and its index, so any N gives the same merged result.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Output directory (created once the runs are done, so an interrupted study
    /// leaves none behind; with --shard, the shard's directory).
    #[arg(long, default_value = "out/montecarlo")]
    pub out: PathBuf,
}

/// Runs `vtrn montecarlo` or its subcommand.
pub fn execute_cli(c: MonteCarloCli) -> Result<()> {
    match c {
        MonteCarloCli::Sub(MonteCarloCommand::Merge(m)) => merge(m),
        MonteCarloCli::Run(a) => execute(a),
    }
}

/// Runs `vtrn montecarlo merge`.
pub fn merge(m: MergeArgs) -> Result<()> {
    let merged = crate::report::merge::merge_dirs(&m.shards)?;
    if merged.header.build != crate::sim::shard::build_hash() {
        super::warn_all(&["the shards were run by another vtrn build than this one".into()]);
    }
    crate::fsio::create_dir(&m.out)?;
    let summary = merged.write_outputs(&m.out)?;
    println!(
        "{} — {} runs from {} shards, seed {}",
        summary.scenario,
        summary.runs,
        m.shards.len(),
        summary.seed
    );
    print!("{}", summary.table());
    println!(
        "wrote {}/{{{}}}",
        m.out.display(),
        report::OUTPUT_FILES.join(", ")
    );
    Ok(())
}

/// The scenario, runs and seed `a` asks for (warning of slow filter settings).
fn load(a: &MonteCarloArgs) -> Result<(crate::sim::scenario::Scenario, usize, u64)> {
    let scn = crate::sim::scenario::Scenario::load(&a.scenario)?;
    let runs = a.runs.unwrap_or(scn.montecarlo.runs);
    crate::sim::scenario::MonteCarloConfig::check_runs(runs)?;
    let seed = a.seed.unwrap_or(scn.montecarlo.seed);
    super::warn_all(&scn.filter.slow_warnings());
    crate::fsio::check_output_dir(&a.out)?;
    Ok((scn, runs, seed))
}

/// The Monte Carlo plan of a command's `--backend`/`--adapter`, `--jobs` and `--batch`
/// (`auto` resolved once, its warning deferred).
pub(super) fn plan(
    device: &super::BackendArgs,
    jobs: usize,
    batch: usize,
) -> Result<montecarlo::Plan<'_>> {
    Ok(montecarlo::Plan {
        jobs,
        kind: device.resolve_backend()?,
        adapter: device.adapter.as_deref(),
        batch,
    })
}

/// Runs shard `spec` (`K/N`) of `vtrn montecarlo` into the shard directory `--out`.
fn execute_shard(a: &MonteCarloArgs, spec: &str) -> Result<()> {
    let shard = crate::sim::shard::Shard::parse("--shard", spec)?;
    let (scn, runs, seed) = load(a)?;
    let plan = plan(&a.device, a.jobs, a.batch as usize)?;
    let range = shard.range(runs);
    let bar = super::progress::Progress::new("montecarlo shard", "runs", range.len());
    let terrain = scn.terrain()?;
    let data =
        crate::sim::shard::run_shard(&scn, &terrain, runs, seed, shard, &plan, &|n| bar.set(n))?;
    bar.finish();
    crate::report::merge::write_shard(&a.out, &data)?;
    println!(
        "{} — shard {shard}: runs {}..{} of {runs}, seed {seed}; wrote {}/{{shard.json, runs.bin}}",
        scn.name,
        range.start,
        range.end,
        a.out.display()
    );
    Ok(())
}

/// Runs `vtrn montecarlo`.
pub fn execute(a: MonteCarloArgs) -> Result<()> {
    if let Some(spec) = &a.shard {
        return execute_shard(&a, spec);
    }
    let (scn, runs, seed) = load(&a)?;
    let bar = super::progress::Progress::new("montecarlo", "runs", runs);
    let progress = |n: usize| bar.set(n);
    let started = std::time::Instant::now();
    let plan = plan(&a.device, a.jobs, a.batch as usize)?;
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
