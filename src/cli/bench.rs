//! `vtrn bench`: the median time of one filter step on an N×N grid (N odd).

use crate::error::Result;
use crate::pmf::backend::{BackendKind, DeviceClass};
use clap::Args;

/// Arguments of `vtrn bench`.
///
/// Times K filter steps (after one warm-up) on an N×N grid over synthetic rough
/// terrain: bilinear DEM lookup + log-likelihood + max-shift normalisation (update),
/// separable Gaussian diffusion with σ = 2 cells (predict), mean and covariance
/// (estimate). Prints the median milliseconds per step and per stage.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Grid points per side, [3, 16385]; an even N is timed and printed as N + 1, since
    /// the filter's grids have a centre cell.
    #[arg(long, default_value_t = 1024)]
    pub grid: usize,
    /// Timed steps (at least 1; one untimed warm-up step runs first).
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
    /// Print JSON: {"grid" (N as given), "cells_per_side" (as timed), "backend", "adapter",
    /// "ms_per_step", "ms_per_fused_step", "stages"} (with --batch: {"grid",
    /// "cells_per_side", "backend", "adapter", "batch", "ms_per_batch_step",
    /// "ms_per_filter_step", "partial_rounds"}).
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
    if !(3..=16385).contains(&a.grid) {
        return Err(crate::Error::invalid(
            "--grid",
            format!("{}: expected 3..=16385", a.grid),
        ));
    }
    if a.steps == 0 {
        return Err(crate::Error::invalid(
            "--steps",
            "0: expected at least 1 timed step",
        ));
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
        });
        let mut j = j;
        if a.outliers || a.offset {
            j["outliers"] = a.outliers.into();
            j["offset"] = a.offset.into();
            j["offset_fit_ms"] = fit.into();
        }
        println!("{j}");
    } else {
        println!(
            "grid {0}×{0} on {name}: median {1:.3} ms per step over {2} steps",
            side, t.step, a.steps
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
    }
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
