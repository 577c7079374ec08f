//! `vtrn bench`: the median time of one filter step on an N×N grid (N odd), beside
//! this machine's memory bound (CPU backend); or the step as a scenario's Monte Carlo
//! runs it (`--scenario`).

use crate::bench::{bandwidth, bound};
use crate::error::Result;
use crate::pmf::backend::{BackendKind, DeviceClass};
use clap::Args;

/// Arguments of `vtrn bench`.
///
/// Times K filter steps (after one warm-up) on an N×N grid over synthetic rough
/// terrain: bilinear DEM lookup + log-likelihood + max-shift normalisation (update),
/// separable Gaussian diffusion with σ = 2 cells (predict), mean and covariance
/// (estimate). Prints the median milliseconds per step and per stage.
///
/// On the CPU backend, each stage's time is printed beside its memory bound and their
/// ratio: a STREAM-like probe first measures this machine's bandwidth (copy
/// `b = a`, scale `b = q·a`, read `Σ a`, over arrays of max(4 × last-level cache,
/// 64 MiB), the cache size read from /sys, on the threads the step uses, best of 5),
/// and each stage's bytes are counted per pass as the reads plus writes of the
/// density and scratch buffers (update 16 B per cell, separable predict 24, estimate
/// 8; the table is in `src/bench/bound.rs`); bound = read–write bytes / copy-or-scale
/// bandwidth + read-only bytes / read bandwidth. Grids whose two buffers fit in the
/// cache can beat this DRAM bound (ratio < 1).
#[derive(Debug, Args)]
#[command(mut_arg("backend", |a| a.default_value("cpu")))]
pub struct BenchArgs {
    /// Grid points per side, [3, 16385]; an even N is timed and printed as N + 1, since
    /// the filter's grids have a centre cell.
    #[arg(long, default_value_t = 1024)]
    pub grid: usize,
    /// Timed steps, [1, 1000000] (one untimed warm-up step runs first). The grids'
    /// memory (24 bytes per cell for one filter, 8 per cell and filter in a GPU batch,
    /// and the terrain) is checked against what is available (`MemAvailable`,
    /// `ulimit -v`) before anything is allocated.
    #[arg(long, default_value_t = 20)]
    pub steps: usize,
    #[command(flatten)]
    pub device: super::BackendArgs,
    /// GPU only: time B filters on N×N grids stepped together in one GPU batch (each
    /// stage one dispatch for all, one submission per step; what `vtrn montecarlo`
    /// uses) instead of one filter's stages. Prints the median ms per batch step and
    /// per filter step. [1, 65535]; 1 (the default) times one filter alone.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=65535))]
    pub batch: u32,
    /// The step as the Monte Carlo of this scenario (a file or a built-in name, as for
    /// `vtrn montecarlo`) runs it, CPU backend: run 0 simulated at --seed and filtered
    /// with the scenario's filter (adaptive grid, re-grids, the VO's correlated
    /// kernel), each stage's mean time per step beside its bound at the mean cell
    /// count (predict counted as the correlated stencil, 40 B per cell; a re-grid 48 B
    /// per cell, times the share of steps that re-grid). --grid and --steps do not
    /// apply.
    #[arg(long)]
    pub scenario: Option<std::path::PathBuf>,
    /// With --scenario: the Monte Carlo seed whose run 0 is timed (default: the
    /// scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print JSON: {"grid" (N as given), "cells_per_side" (as timed), "backend", "adapter",
    /// "steps", "ms_per_step", "ms_per_fused_step", "stages" {"update", "predict",
    /// "estimate"} (ms), "memory" (null, or {"density_mib", "before_mib", "peak_mib",
    /// "peak_over_density"}: host memory), "bandwidth", "bound"}; "bandwidth" =
    /// {"threads", "llc_bytes", "array_bytes", "copy_gbs", "scale_gbs", "read_gbs"} and
    /// "bound" = {"update", "predict", "estimate", "step", "fused"}, each {"ms",
    /// "mbytes", "bound_ms", "ratio"} (both null on the GPU backend). With --batch:
    /// {"grid", "cells_per_side", "backend", "adapter", "steps", "batch",
    /// "ms_per_batch_step", "ms_per_filter_step", "partial_rounds"}. With --scenario:
    /// {"scenario", "seed", "backend", "steps", "mean_cells", "regrids", "bandwidth",
    /// "bound"}, "bound" = {"predict", "update", "estimate", "regrid", "step"} as above,
    /// times in ms per step.
    #[arg(long)]
    pub json: bool,
    /// Time the updates with the `[altimeter]` outlier mixture (outlier_probability =
    /// 0.05, one-sided, 60 m) in every cell.
    #[arg(long)]
    pub outliers: bool,
    /// Time the updates with an offset plane, and report the offset's fit to the
    /// posterior per step (`offset_fit_ms`: the density read back and one host pass).
    #[arg(long)]
    pub offset: bool,
}

/// Runs `vtrn bench`.
pub fn execute(a: BenchArgs) -> Result<()> {
    crate::bench::check_limits(a.grid, a.steps, a.batch as usize)?;
    if let Some(path) = &a.scenario {
        return scenario(&a, path);
    }
    if a.batch > 1 {
        return batch(&a);
    }
    let mut be = a.device.select_backend(BackendKind::Cpu)?;
    let name = be.name();
    let side = crate::bench::cells_per_side(a.grid);
    let (t, mem, fit) = if a.outliers || a.offset {
        let (t, fit) = crate::bench::run_altimetry(&mut be, a.grid, a.steps, a.outliers, a.offset)?;
        (t, None, fit)
    } else {
        let (t, mem) = crate::bench::run_with_memory(&mut be, a.grid, a.steps)?;
        (t, mem, None)
    };
    let kind = match be.kind() {
        DeviceClass::Cpu => "cpu",
        _ => "gpu",
    };
    // The probe right after the step, in the same process and on the same threads.
    let (bw, bounds) = if kind == "cpu" {
        let bw = bandwidth::probe(PROBE_REPEATS, None)?;
        let cells = (side * side) as f64;
        (Some(bw), Some(bound::of_bench(&t, cells, &bw)))
    } else {
        (None, None)
    };
    if a.json {
        let j = serde_json::json!({
            "grid": a.grid,
            "cells_per_side": side,
            "backend": kind,
            "adapter": name,
            "steps": a.steps,
            "ms_per_step": t.step,
            "ms_per_fused_step": t.fused,
            "stages": {"update": t.update, "predict": t.predict, "estimate": t.estimate},
            "memory": mem,
            "bandwidth": bw,
            "bound": bounds,
        });
        let mut j = j;
        if a.outliers || a.offset {
            j["outliers"] = a.outliers.into();
            j["offset"] = a.offset.into();
            j["offset_fit_ms"] = fit.into();
        }
        println!("{j}");
    } else {
        print_grid(side, &name, &t, a.steps, mem, fit, bw.zip(bounds));
    }
    Ok(())
}

/// The text output of the grid benchmark.
fn print_grid(
    side: usize,
    name: &str,
    t: &crate::bench::StepTimes,
    steps: usize,
    mem: Option<crate::bench::Memory>,
    fit: Option<f64>,
    bounds: Option<(bandwidth::Bandwidth, bound::BenchBounds)>,
) {
    println!(
        "grid {0}×{0} on {name}: median {1:.3} ms per step over {2} steps",
        side, t.step, steps
    );
    println!(
        "  update {:.3} ms, predict {:.3} ms, estimate {:.3} ms",
        t.update, t.predict, t.estimate
    );
    println!(
        "  the same stages as one fused step (Backend::run_step): {:.3} ms",
        t.fused
    );
    if let Some(f) = fit {
        println!("  the offset's fit to the posterior: {f:.3} ms per step");
    }
    if let Some(m) = mem {
        println!(
            "  host memory: density buffer {:.1} MiB; backend + step peak {:.1} MiB = {:.2} density buffers",
            m.density_mib,
            m.peak_mib - m.before_mib,
            m.peak_over_density
        );
    }
    if let Some((bw, b)) = bounds {
        let stages = [
            ("update", b.update),
            ("predict", b.predict),
            ("estimate", b.estimate),
            ("step", b.step),
            ("fused step", b.fused),
        ];
        print_bounds(&bw, &stages);
    }
}

/// The text output's bandwidth line and one line per stage.
fn print_bounds(bw: &bandwidth::Bandwidth, stages: &[(&str, bound::StageBound)]) {
    print_bandwidth(bw);
    for (name, s) in stages {
        print_stage(name, s);
    }
}

/// Repetitions of each bandwidth kernel (the best is kept).
const PROBE_REPEATS: usize = 5;

fn print_bandwidth(bw: &bandwidth::Bandwidth) {
    let llc = bw.llc_bytes.map_or("unknown".to_string(), |b| {
        format!("{:.0} MiB", b as f64 / 1048576.0)
    });
    println!(
        "  memory bandwidth ({} threads, 2 × {:.0} MiB arrays, last-level cache {llc}): copy {:.1}, scale {:.1}, read {:.1} GB/s",
        bw.threads,
        bw.array_bytes as f64 / 1048576.0,
        bw.copy_gbs,
        bw.scale_gbs,
        bw.read_gbs
    );
}

fn print_stage(name: &str, s: &bound::StageBound) {
    let ratio = s.ratio.map_or("–".to_string(), |r| format!("{r:.2}×"));
    println!(
        "  {name:<11} {:>9.3} ms, {:>8.1} MB moved, memory bound {:>9.3} ms, ratio {ratio}",
        s.ms, s.mbytes, s.bound_ms
    );
}

/// `vtrn bench --scenario S`: the Monte Carlo's step.
fn scenario(a: &BenchArgs, path: &std::path::Path) -> Result<()> {
    if a.device.kind(BackendKind::Cpu) != BackendKind::Cpu {
        return Err(crate::Error::invalid(
            "--scenario",
            "the Monte Carlo step is measured on the CPU backend only",
        ));
    }
    let scn = crate::sim::scenario::Scenario::load(path)?;
    let seed = a.seed.unwrap_or(scn.montecarlo.seed);
    let run = crate::bench::mc::run(&scn, seed)?;
    // The probe right after the flight, as for the grid benchmark.
    let bw = bandwidth::probe(PROBE_REPEATS, None)?;
    let m = run.bounds(&bw);
    if a.json {
        let j = serde_json::json!({
            "scenario": path.display().to_string(),
            "seed": seed,
            "backend": "cpu",
            "steps": m.steps,
            "mean_cells": m.mean_cells,
            "regrids": m.regrids,
            "bandwidth": bw,
            "bound": {"predict": m.predict, "update": m.update, "estimate": m.estimate,
                      "regrid": m.regrid, "step": m.step},
        });
        println!("{j}");
        return Ok(());
    }
    println!(
        "{}, run 0 of seed {seed}: {} steps, {:.0} cells per step on average, {} re-grids; per step:",
        path.display(),
        m.steps,
        m.mean_cells,
        m.regrids
    );
    let stages = [
        ("predict", m.predict),
        ("update", m.update),
        ("estimate", m.estimate),
        ("re-grid", m.regrid),
        ("step", m.step),
    ];
    print_bounds(&bw, &stages);
    Ok(())
}

/// `vtrn bench --batch B` (B > 1): the GPU batch.
fn batch(a: &BenchArgs) -> Result<()> {
    if a.device.kind(BackendKind::Cpu) != BackendKind::Gpu {
        return Err(crate::Error::invalid(
            "--batch",
            "batches run on the GPU only: add --backend gpu",
        ));
    }
    let ctx = crate::pmf::backend::gpu::GpuContext::shared(a.device.adapter.as_deref())?;
    let name = ctx.adapter_name().to_string();
    let side = crate::bench::cells_per_side(a.grid);
    let t = crate::bench::run_batch(ctx, a.grid, a.batch as usize, a.steps)?;
    if a.json {
        let j = serde_json::json!({
            "grid": a.grid,
            "cells_per_side": side,
            "backend": "gpu",
            "adapter": name,
            "steps": a.steps,
            "batch": t.batch,
            "ms_per_batch_step": t.ms_per_batch_step,
            "ms_per_filter_step": t.ms_per_filter_step,
            "partial_rounds": t.partial_rounds,
        });
        println!("{j}");
    } else {
        println!(
            "{} filters on {1}×{1} grids on {name}, stepped together: median {2:.3} ms per batch step ({3:.4} ms per filter step) over {4} steps",
            t.batch, side, t.ms_per_batch_step, t.ms_per_filter_step, a.steps
        );
    }
    Ok(())
}
