//! The process's wgpu instance and its adapters: enumerated once, ranked best first,
//! listed for `vtrn devices` ([`adapters`]) and chosen by name or index.
//!
//! One `wgpu::Instance` per process, created from the environment (so
//! `WGPU_BACKEND=vulkan` and friends apply) and kept with the adapters it enumerated
//! for the life of the process; the devices opened on them are in [`super::context`].

use super::error::{AdapterId, GpuError};
use crate::error::Result;
use serde::Serialize;
use std::sync::OnceLock;

/// One adapter as `vtrn devices` lists it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct AdapterReport {
    /// Adapter name, e.g. `llvmpipe (LLVM 15.0.6, 256 bits)`.
    pub name: String,
    /// Graphics API backend, e.g. `vulkan`.
    pub backend: String,
    /// `discrete_gpu`, `integrated_gpu`, `virtual_gpu`, `cpu` or `other`.
    pub device_type: String,
    /// Driver name and version information.
    pub driver: String,
    pub driver_info: String,
    /// Largest storage-buffer binding (bytes): bounds the grid (÷ 4 cells) and the DEM.
    pub max_storage_buffer_binding_size: u64,
    /// Largest buffer (bytes).
    pub max_buffer_size: u64,
    /// Largest workgroup count per dispatch dimension.
    pub max_compute_workgroups_per_dimension: u32,
    /// Largest workgroup (invocations); vtrn needs 256.
    pub max_compute_invocations_per_workgroup: u32,
    /// Workgroup memory (bytes); vtrn needs 16 384.
    pub max_compute_workgroup_storage_size: u32,
}

fn device_type_name(t: wgpu::DeviceType) -> &'static str {
    match t {
        wgpu::DeviceType::DiscreteGpu => "discrete_gpu",
        wgpu::DeviceType::IntegratedGpu => "integrated_gpu",
        wgpu::DeviceType::VirtualGpu => "virtual_gpu",
        wgpu::DeviceType::Cpu => "cpu",
        wgpu::DeviceType::Other => "other",
    }
}

/// The report of an adapter described by `info` with `limits` (the adapter's, or those
/// of a device opened on it).
pub(super) fn adapter_report(info: &wgpu::AdapterInfo, limits: &wgpu::Limits) -> AdapterReport {
    AdapterReport {
        name: info.name.clone(),
        backend: info.backend.to_str().to_string(),
        device_type: device_type_name(info.device_type).to_string(),
        driver: info.driver.clone(),
        driver_info: info.driver_info.clone(),
        max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size,
        max_buffer_size: limits.max_buffer_size,
        max_compute_workgroups_per_dimension: limits.max_compute_workgroups_per_dimension,
        max_compute_invocations_per_workgroup: limits.max_compute_invocations_per_workgroup,
        max_compute_workgroup_storage_size: limits.max_compute_workgroup_storage_size,
    }
}

/// Preference order: discrete, integrated, virtual, CPU (lavapipe), other; native APIs
/// before GL.
fn rank(a: &wgpu::Adapter) -> (u8, u8) {
    let i = a.get_info();
    let t = match i.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    };
    let b = u8::from(i.backend == wgpu::Backend::Gl);
    (t, b)
}

/// The instance and its adapters, best first.
struct Registry {
    /// Kept for the life of the process with the adapters it enumerated.
    _instance: wgpu::Instance,
    adapters: Vec<wgpu::Adapter>,
}

static REGISTRY: OnceLock<Registry> = OnceLock::new();

fn registry() -> &'static Registry {
    REGISTRY.get_or_init(|| {
        private_runtime_dir();
        // The primary backends (Vulkan, Metal, DX12) by default: the GL backend has no
        // compute advantage here and its EGL start-up prints loader noise on headless
        // machines. WGPU_BACKEND (read by `with_env`) still overrides.
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = wgpu::Backends::PRIMARY;
        let instance = wgpu::Instance::new(desc.with_env());
        let mut adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        adapters.sort_by_key(rank);
        Registry {
            _instance: instance,
            adapters,
        }
    })
}

/// Mesa's Vulkan drivers print `error: XDG_RUNTIME_DIR is invalid or not set` on every
/// process where that variable is unset, with the same `error:` prefix as vtrn's own
/// errors (and a test run's output reads as failing). When it is unset (or not a
/// directory), point it at a private folder `$TMPDIR/vtrn-runtime-<uid>` (mode 0700),
/// which is what the variable is for. The CLI calls it at start-up; the instance calls
/// it before its creation, so that library users and the tests get it too. It sets a
/// process environment variable, so it runs before the first instance only (once), when
/// no GPU driver code is running yet.
pub fn private_runtime_dir() {
    #[cfg(unix)]
    {
        use std::os::unix::fs::{DirBuilderExt, PermissionsExt};
        let ok = std::env::var_os("XDG_RUNTIME_DIR")
            .map(std::path::PathBuf::from)
            .is_some_and(|p| p.is_dir());
        if ok {
            return;
        }
        // SAFETY: getuid has no preconditions and cannot fail.
        let uid = unsafe { libc::getuid() };
        let dir = std::env::temp_dir().join(format!("vtrn-runtime-{uid}"));
        let _ = std::fs::DirBuilder::new().mode(0o700).create(&dir);
        let private = std::fs::metadata(&dir)
            .is_ok_and(|m| m.is_dir() && m.permissions().mode() & 0o077 == 0);
        if private {
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
}

/// The adapters of this process's instance, best first (see
/// [`GpuContext::shared`](super::GpuContext::shared)).
pub fn adapters() -> Vec<AdapterReport> {
    registry()
        .adapters
        .iter()
        .map(|a| adapter_report(&a.get_info(), &a.limits()))
        .collect()
}

/// The adapter `wanted` names (`None`: `WGPU_ADAPTER_NAME` if set, else the best),
/// with its position in [`adapters`]'s list and the number of adapters.
///
/// `wanted` is an index as `vtrn devices` lists it (identical GPUs share a name), else
/// a case-insensitive substring of the name. Errors: [`GpuError::NoAdapter`] when the
/// instance found none, [`GpuError::AdapterNotFound`] (listing them) when none matches.
pub(super) fn select(wanted: Option<&str>) -> Result<(usize, usize, &'static wgpu::Adapter)> {
    let reg = registry();
    if reg.adapters.is_empty() {
        return Err(GpuError::NoAdapter {
            wgpu_backend: std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "unset".into()),
        }
        .into());
    }
    let env_name = std::env::var("WGPU_ADAPTER_NAME").ok();
    let wanted = wanted.or(env_name.as_deref()).filter(|s| !s.is_empty());
    let idx = match wanted {
        None => 0,
        Some(w) => position(&reg.adapters, w).ok_or_else(|| GpuError::AdapterNotFound {
            wanted: w.to_string(),
            available: reg.adapters.iter().map(adapter_id).collect(),
        })?,
    };
    Ok((idx, reg.adapters.len(), &reg.adapters[idx]))
}

/// The position of the adapter `w` names among `adapters` (an index, else the first
/// whose name contains `w`, case-insensitive).
fn position(adapters: &[wgpu::Adapter], w: &str) -> Option<usize> {
    let wl = w.to_lowercase();
    match w.trim().parse::<usize>() {
        Ok(i) => (i < adapters.len()).then_some(i),
        Err(_) => adapters
            .iter()
            .position(|a| a.get_info().name.to_lowercase().contains(&wl)),
    }
}

/// An adapter as the error messages name it.
fn adapter_id(a: &wgpu::Adapter) -> AdapterId {
    let i = a.get_info();
    AdapterId {
        name: i.name,
        backend: i.backend.to_str().to_string(),
    }
}
