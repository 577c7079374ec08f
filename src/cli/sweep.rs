//! `vtrn sweep`: a study's cells (a Monte Carlo each) listed, run whole or in shards,
//! and merged into one table.

use crate::error::{Error, Result};
use crate::report::sweep as report;
use crate::sim::shard::Shard;
use crate::sim::sweep::{run_cell, shard_dir, Study};
use clap::Args;
use std::path::PathBuf;

/// `vtrn sweep`, or `vtrn sweep merge`.
pub type SweepCli = super::montecarlo::or_subcommand::OrSubcommand<SweepArgs, SweepCommand>;

/// Subcommands of `vtrn sweep`.
#[derive(Debug, clap::Subcommand)]
pub enum SweepCommand {
    /// Merge the shards of a study's cells (the directories `vtrn sweep … --cell I
    /// [--shard K/N] --out DIR` wrote, or folders holding them, searched recursively,
    /// hidden ones skipped) into --out: sweep.csv (one row per cell: its levels, RMS,
    /// CEP, R95, divergence, NEES, both PCRBs, the terrain's height std and mean slope,
    /// and the study's late_from_s / over_m figures), rms_vs_<A>_by_<B>.svg per pair of
    /// axes (TRN RMS and the sensor PCRB against A, a line per level of B, other axes
    /// at their first level), and each cell's Monte Carlo outputs in cells/cell-I/.
    /// Shards of other studies, and studies with cells missing, are refused.
    Merge(SweepMergeArgs),
}

/// Arguments of `vtrn sweep merge`.
#[derive(Debug, Args)]
pub struct SweepMergeArgs {
    /// Shard directories, or folders holding them.
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `vtrn sweep STUDY.toml`.
///
/// A study file names a scenario, axes of its settings and the runs per cell (see
/// studies/ and the README's "Bigger studies"). --list prints the cells and the
/// commands of their shards; --cell I [--shard K/N] runs one cell (or shard) into the
/// shard directory --out, for `vtrn sweep merge`; with neither, every cell runs here,
/// one after the other, and --out gets what `vtrn sweep merge` writes.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Study TOML.
    pub study: PathBuf,
    /// Print the cells (index and levels) and, per cell, the shard commands (the
    /// study's `shards`, or --shards), with outputs under --out (default: the study's
    /// name + "-shards").
    #[arg(long, conflicts_with_all = ["cell", "shard"])]
    pub list: bool,
    /// Shards per cell that --list prints (default: the study's `shards`).
    #[arg(long, requires = "list")]
    pub shards: Option<usize>,
    /// Run only this cell (0-based, as --list numbers them).
    #[arg(long)]
    pub cell: Option<usize>,
    /// With --cell: run only shard K of N of the cell's runs.
    #[arg(long, value_name = "K/N", requires = "cell")]
    pub shard: Option<String>,
    /// Runs per cell instead of the study's `runs` (every shard of a study must be run
    /// with the same value: it is part of the study's hash).
    #[arg(long)]
    pub runs: Option<usize>,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    #[command(flatten)]
    pub device: super::BackendArgs,
    /// Output directory: the shard's (--cell), the merged study's (no --cell), or the
    /// root of the listed commands' outputs (--list).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs `vtrn sweep` or `vtrn sweep merge`.
pub fn execute(c: SweepCli) -> Result<()> {
    match c {
        SweepCli::Sub(SweepCommand::Merge(m)) => {
            let cells = report::merge_cells(&m.shards)?;
            finish(&m.out, &cells)
        }
        SweepCli::Run(a) => run(a),
    }
}

/// Writes the merged study and prints where.
fn finish(out: &std::path::Path, cells: &[report::CellResult]) -> Result<()> {
    let plots = report::write_sweep(out, cells)?;
    print!("{}", report::table_csv(cells));
    println!(
        "wrote {}/sweep.csv, {} plots ({}), cells/cell-*/",
        out.display(),
        plots.len(),
        plots.join(", ")
    );
    Ok(())
}

fn run(a: SweepArgs) -> Result<()> {
    let mut study = Study::load(&a.study)?;
    if let Some(r) = a.runs {
        study = study.with_runs(r)?;
    }
    if a.list {
        let out = a
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("{}-shards", study.name)));
        let n = a.shards.unwrap_or(study.file.shards).max(1);
        println!(
            "{}: {} cells × {} runs, seed {}",
            study.name,
            study.cells(),
            study.file.runs,
            study.file.seed
        );
        for i in 0..study.cells() {
            let lv: Vec<String> = study
                .axes
                .iter()
                .zip(study.labels(i))
                .map(|(x, l)| format!("{} = {l}", x.name))
                .collect();
            println!("cell {i}: {}", lv.join(", "));
            for k in 1..=n {
                println!("  {}", study.shard_command(i, k, n, &out, a.runs.is_some()));
            }
        }
        println!(
            "then: vtrn sweep merge {} --out {}-merged",
            out.display(),
            study.name
        );
        return Ok(());
    }
    let out = a
        .out
        .clone()
        .ok_or_else(|| Error::invalid("--out", "required unless --list"))?;
    let plan = super::montecarlo::plan(&a.device, a.jobs, 0)?;
    if let Some(i) = a.cell {
        let shard = match &a.shard {
            Some(s) => Shard::parse("--shard", s)?,
            None => Shard::WHOLE,
        };
        let data = run_cell(&study, i, shard, &plan, &|_| {})?;
        crate::report::merge::write_shard(&out, &data)?;
        println!(
            "{}: cell {i} shard {shard}: wrote {}/{{shard.json, runs.bin}}",
            study.name,
            out.display()
        );
        return Ok(());
    }
    let bar = super::progress::Progress::new("sweep", "cells", study.cells());
    let mut cells = Vec::with_capacity(study.cells());
    for i in 0..study.cells() {
        let data = run_cell(&study, i, Shard::WHOLE, &plan, &|_| {})?;
        let merged = crate::report::merge::merge(vec![(shard_dir(&out, i, 1), data)])?;
        cells.push(report::cell_result(merged)?);
        bar.set(i + 1);
    }
    bar.finish();
    finish(&out, &cells)
}
