//! Choosing a backend: [`BackendKind`] (what a command asks for), [`select()`] (the
//! backend it gets) and [`resolve`] (what `auto` comes to on this machine), each with
//! the warning for the user when `auto` falls back to the CPU. Nothing here prints:
//! the caller shows the warning.

use super::interface::{forward_backend, Backend};
use super::stages::{
    DeviceClass, DiffusionMethod, Measurement, Moments, Prediction, StepOutcome, UpdateOutcome,
};
use super::{cpu, gpu};
use crate::error::Result;
use crate::pmf::altimetry::LikelihoodTerms;
use crate::pmf::grid::Grid;
use crate::terrain::Dem;
use serde::Serialize;
use std::sync::Arc;

/// Which backend a command uses (scenario files name it in lower case).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// The GPU backend on a hardware adapter when one exists; else the CPU backend, with
    /// a warning for the user (a software adapter such as lavapipe is slower than the
    /// CPU backend).
    #[default]
    Auto,
    /// The f64 CPU reference backend.
    Cpu,
    /// The wgpu backend; an error when no adapter exists.
    Gpu,
}

/// What [`select()`] built: the backend, and the warning to show the user about the
/// choice. A `Selection` is itself a [`Backend`] (every call goes to `backend`), so a
/// caller with no one to warn can use it as one.
pub struct Selection {
    /// The backend.
    pub backend: Box<dyn Backend>,
    /// One line, without a `warning: ` prefix, when `auto` took the CPU because only a
    /// software GPU adapter, or none, was found; `None` otherwise.
    pub warning: Option<String>,
}

impl Selection {
    fn quiet(backend: Box<dyn Backend>) -> Selection {
        Selection {
            backend,
            warning: None,
        }
    }

    fn cpu_instead(warning: String) -> Selection {
        Selection {
            backend: Box::new(cpu::CpuBackend::new()),
            warning: Some(warning),
        }
    }
}

/// The backend it holds (what lets [`Backend`] forward to it).
impl std::ops::Deref for Selection {
    type Target = dyn Backend;
    fn deref(&self) -> &Self::Target {
        &*self.backend
    }
}

impl std::ops::DerefMut for Selection {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut *self.backend
    }
}

impl Backend for Selection {
    forward_backend!();
}

/// Builds the backend for `kind` (`adapter`: a case-insensitive substring of the GPU
/// adapter's name, see `vtrn devices`).
///
/// - `Cpu`: the f64 reference backend.
/// - `Gpu`: the wgpu backend on the process's shared device; [`Error::Gpu`] when no
///   adapter exists or none matches `adapter` (the message lists the adapters).
/// - `Auto`: the GPU backend on a hardware adapter; with only a software adapter
///   ([`DeviceClass::SoftwareGpu`], e.g. lavapipe, slower than the CPU backend) or
///   none, the CPU backend and **one** warning line in [`Selection::warning`]. A named
///   `adapter` is always used. A named `adapter` that matches nothing is an error here
///   too: the caller asked for that device.
///
/// [`Error::Gpu`]: crate::error::Error::Gpu
pub fn select(kind: BackendKind, adapter: Option<&str>) -> Result<Selection> {
    match kind {
        BackendKind::Cpu => Ok(Selection::quiet(Box::new(cpu::CpuBackend::new()))),
        BackendKind::Gpu => Ok(Selection::quiet(Box::new(gpu::GpuBackend::shared(
            adapter,
        )?))),
        BackendKind::Auto => match gpu::GpuContext::shared(adapter) {
            // A software adapter (lavapipe) is slower than the CPU backend: `auto` only
            // takes it when it was asked for by name.
            Ok(ctx) if adapter.is_none() && ctx.device_class() == DeviceClass::SoftwareGpu => {
                Ok(Selection::cpu_instead(format!(
                    "only a software GPU adapter ({}) was found; using the CPU backend (`--backend gpu` uses the adapter anyway)",
                    ctx.adapter_name()
                )))
            }
            Ok(ctx) => Ok(Selection::quiet(Box::new(gpu::GpuBackend::new(ctx)?))),
            Err(e) if adapter.is_some() => Err(e),
            Err(e) => Ok(Selection::cpu_instead(format!(
                "{e}; using the CPU backend"
            ))),
        },
    }
}

/// What [`resolve`] decided.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Resolved {
    /// `Cpu` or `Gpu`.
    pub kind: BackendKind,
    /// [`Selection::warning`] of the selection that decided `auto`.
    pub warning: Option<String>,
}

/// What `kind` comes to on this machine, decided once so that many runs (a Monte Carlo)
/// neither probe the adapters nor warn once each: `Cpu` and `Gpu` as they are, `Auto`
/// as [`select()`] decides it, with its warning.
pub fn resolve(kind: BackendKind, adapter: Option<&str>) -> Result<Resolved> {
    if kind != BackendKind::Auto {
        return Ok(Resolved {
            kind,
            warning: None,
        });
    }
    let chosen = select(BackendKind::Auto, adapter)?;
    let kind = match chosen.backend.kind() {
        DeviceClass::Cpu => BackendKind::Cpu,
        _ => BackendKind::Gpu,
    };
    Ok(Resolved {
        kind,
        warning: chosen.warning,
    })
}
