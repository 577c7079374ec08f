//! `vtrn bench`: the median time of one filter step on an N×N grid.

use crate::error::Result;
use crate::pmf::backend::{self, BackendKind, DeviceClass};
use clap::Args;

/// Arguments of `vtrn bench`.
///
/// Times K filter steps (after one warm-up) on an N×N grid over synthetic rough
/// terrain: bilinear DEM lookup + log-likelihood + max-shift normalisation (update),
/// separable Gaussian diffusion with σ = 2 cells (predict), mean and covariance
/// (estimate). Prints the median milliseconds per step and per stage.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Grid points per side, [3, 16385]: the grid is N×N as given.
    #[arg(long, default_value_t = 1024)]
    pub grid: usize,
    /// Timed steps (at least 1; one untimed warm-up step runs first).
    #[arg(long, default_value_t = 20)]
    pub steps: usize,
    #[command(flatten)]
    pub device: super::BackendArgs,
    /// Print JSON: {"grid", "backend", "adapter", "ms_per_step", "ms_per_fused_step", "stages"}.
    #[arg(long)]
    pub json: bool,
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
    let mut be = backend::select(a.device.kind(BackendKind::Cpu), a.device.adapter.as_deref())?;
    let name = be.name();
    let (t, mem) = crate::bench::run_with_memory(&mut be, a.grid, a.steps)?;
    let kind = match be.kind() {
        DeviceClass::Cpu => "cpu",
        _ => "gpu",
    };
    if a.json {
        let j = serde_json::json!({
            "grid": a.grid,
            "backend": kind,
            "adapter": name,
            "steps": a.steps,
            "ms_per_step": t.step,
            "ms_per_fused_step": t.fused,
            "stages": {"update": t.update, "predict": t.predict, "estimate": t.estimate},
            "memory": mem,
        });
        println!("{j}");
    } else {
        println!(
            "grid {0}×{0} on {name}: median {1:.3} ms per step over {2} steps",
            a.grid, t.step, a.steps
        );
        println!(
            "  update {:.3} ms, predict {:.3} ms, estimate {:.3} ms",
            t.update, t.predict, t.estimate
        );
        println!(
            "  the same stages as one fused step (Backend::run_step): {:.3} ms",
            t.fused
        );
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
