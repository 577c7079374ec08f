//! `vtrn devices`: the GPU adapters this process can use.

use crate::error::{Error, Result};
use crate::pmf::backend::gpu;
use clap::Args;

/// Arguments of `vtrn devices`.
///
/// Lists every adapter of the wgpu instance (honouring `WGPU_BACKEND`), best first:
/// the first is what `--backend auto`/`gpu` uses without `--adapter`. Per adapter:
/// name, backend, device type, driver, and the limits that bound vtrn's grids
/// (max storage buffer binding size: cells ≤ size / 4), its dispatches (max compute
/// workgroups per dimension) and its shaders (max invocations per workgroup, ≥ 256
/// needed). No adapter is not an error: the list is empty and `--backend auto` falls
/// back to the CPU.
#[derive(Debug, Args)]
pub struct DevicesArgs {
    /// Print JSON (an array of adapter objects) instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs `vtrn devices`.
pub fn execute(a: DevicesArgs) -> Result<()> {
    let list = gpu::adapters();
    if a.json {
        let s = serde_json::to_string_pretty(&list)
            .map_err(|e| Error::invalid("JSON output", e.to_string()))?;
        println!("{s}");
        return Ok(());
    }
    if list.is_empty() {
        println!(
            "no GPU adapters found (WGPU_BACKEND={}); --backend auto will use the CPU",
            std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "unset".into())
        );
        return Ok(());
    }
    for (i, r) in list.iter().enumerate() {
        println!("[{i}] {}", r.name);
        println!("    backend {}, type {}", r.backend, r.device_type);
        println!("    driver {} ({})", r.driver, r.driver_info);
        println!(
            "    max storage buffer binding {} bytes ({} f32 cells), max buffer {} bytes",
            r.max_storage_buffer_binding_size,
            r.max_storage_buffer_binding_size.min(r.max_buffer_size) / 4,
            r.max_buffer_size
        );
        println!(
            "    max compute workgroups per dimension {}, max invocations per workgroup {}, workgroup memory {} bytes",
            r.max_compute_workgroups_per_dimension,
            r.max_compute_invocations_per_workgroup,
            r.max_compute_workgroup_storage_size
        );
    }
    Ok(())
}
