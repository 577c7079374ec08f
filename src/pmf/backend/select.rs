//! Choosing a backend: [`BackendKind`] (the `--backend` option) and [`select`].

use super::{cpu, gpu, Backend, DeviceClass};
use serde::Serialize;

/// Which backend a command uses.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// A hardware GPU adapter when one exists, else the CPU with one warning line (a
    /// software adapter such as lavapipe is slower than the CPU backend).
    #[default]
    Auto,
    /// The f64 CPU reference backend.
    Cpu,
    /// The wgpu backend; an error when no adapter exists.
    Gpu,
}

/// Builds the backend for `kind` (`adapter`: a case-insensitive substring of the GPU
/// adapter's name, see `vtrn devices`).
///
/// - `Cpu`: the f64 reference backend.
/// - `Gpu`: the wgpu backend on the process's shared device; [`Error::Gpu`] when no
///   adapter exists or none matches `adapter` (the message lists the adapters).
/// - `Auto`: the GPU backend on a hardware adapter; with only a software adapter
///   ([`DeviceClass::SoftwareGpu`], e.g. lavapipe, slower than the CPU backend) or
///   none, the CPU backend with **one** warning line on stderr. A named `adapter` is
///   always used. A named `adapter` that matches nothing is an error here too: the
///   caller asked for that device.
///
/// [`Error::Gpu`]: crate::error::Error::Gpu
pub fn select(kind: BackendKind, adapter: Option<&str>) -> crate::error::Result<Box<dyn Backend>> {
    match kind {
        BackendKind::Cpu => Ok(Box::new(cpu::CpuBackend::new())),
        BackendKind::Gpu => Ok(Box::new(gpu::GpuBackend::shared(adapter)?)),
        BackendKind::Auto => match gpu::GpuContext::shared(adapter) {
            // A software adapter (lavapipe) is slower than the CPU backend: `auto` only
            // takes it when it was asked for by name.
            Ok(ctx) if adapter.is_none() && ctx.device_class() == DeviceClass::SoftwareGpu => {
                eprintln!(
                    "warning: only a software GPU adapter ({}) was found; using the CPU backend (`--backend gpu` uses the adapter anyway)",
                    ctx.adapter_name()
                );
                Ok(Box::new(cpu::CpuBackend::new()))
            }
            Ok(ctx) => Ok(Box::new(gpu::GpuBackend::new(ctx)?)),
            Err(e) if adapter.is_some() => Err(e),
            Err(e) => {
                eprintln!("warning: {e}; using the CPU backend");
                Ok(Box::new(cpu::CpuBackend::new()))
            }
        },
    }
}
