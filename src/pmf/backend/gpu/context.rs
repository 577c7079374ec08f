//! A device opened on one adapter, shared by every backend of the process: its queue,
//! its pipelines, the capture of its errors, its cache of uploaded DEMs, and the buffer
//! and read-back helpers the [`Arena`](super::Arena) uses.
//!
//! At most one device per adapter, shared through a process-wide table (tests create
//! backends freely; they never create devices in a loop). Pipelines are built once per
//! device, each inside an error scope, so an invalid shader is a typed [`GpuError`]
//! rather than a panic; every allocation and submission runs inside validation and
//! out-of-memory error scopes too.
//!
//! Each device also keeps the DEMs it uploaded, keyed by `Arc<Dem>` identity (see
//! [`GpuContext::dem_uploads`]): the filter sets the terrain once per flight, and a
//! Monte Carlo study flies many flights over one `Arc<Dem>`, each on a new backend.

use super::adapters::{self, adapter_report, AdapterReport};
use super::engine::{dem_posts, EngineLimits};
use super::error::GpuError;
use super::params::WG;
use super::pipelines;
use super::workgroups::target_groups;
use crate::error::Result;
use crate::pmf::backend::DeviceClass;
use crate::terrain::Dem;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, Weak};

/// How long a read-back waits for the GPU before [`GpuError::Timeout`]:
/// `VTRN_GPU_TIMEOUT_S` seconds (default [`DEFAULT_GPU_TIMEOUT_S`]).
pub fn gpu_timeout() -> std::time::Duration {
    let s = std::env::var("VTRN_GPU_TIMEOUT_S")
        .ok()
        .and_then(|v| v.trim().parse::<f64>().ok())
        .filter(|v| v.is_finite() && *v > 0.0)
        .unwrap_or(DEFAULT_GPU_TIMEOUT_S);
    std::time::Duration::from_secs_f64(s)
}

/// Default bound on one wait for the GPU (s): far above any step here (a 4096² step on
/// the software adapter takes seconds), short enough that a hung device is reported
/// rather than blocking a run forever.
pub const DEFAULT_GPU_TIMEOUT_S: f64 = 120.0;

/// Minimum limits the shaders need.
const NEED_INVOCATIONS: u32 = WG;
const NEED_WORKGROUP_STORAGE: u32 = 16 * 1024;

/// Uploaded DEMs a device keeps (at most): a few flights' terrains, so that a process
/// alternating between some DEMs does not re-upload them, while a process going
/// through many holds no more than this many on the GPU.
pub const DEM_CACHE_ENTRIES: usize = 4;

/// One uploaded DEM.
struct CachedDem {
    /// The DEM's identity. A `Weak` keeps the `Arc`'s allocation (not the heights)
    /// alive, so its address cannot be reused while the entry exists; an entry whose
    /// DEM was dropped is removed at the next look-up.
    dem: Weak<Dem>,
    /// Its posts ([`dem_posts`]) on the device.
    buffer: wgpu::Buffer,
    /// Their reference height (m).
    reference_m: f64,
}

/// A device with its queue and pipelines (one per adapter per process).
pub struct GpuContext {
    pub(super) info: wgpu::AdapterInfo,
    pub(super) limits: wgpu::Limits,
    pub(super) device: wgpu::Device,
    pub(super) queue: wgpu::Queue,
    /// Every shader's bind-group layout and pipeline, in
    /// [`Shader::ALL`](super::shaders::Shader::ALL) order.
    pub(super) layouts: Vec<wgpu::BindGroupLayout>,
    pub(super) pipelines: Vec<wgpu::ComputePipeline>,
    /// Errors no scope captured, with the thread whose call raised them (wgpu runs the
    /// handler on that thread): a call reports only its own thread's errors, so one
    /// Monte Carlo worker's error cannot fail another's call.
    uncaptured: UncapturedErrors,
    /// Set by the device-lost callback.
    lost: Arc<Mutex<Option<String>>>,
    /// The uploaded DEMs, least recently used first (at most [`DEM_CACHE_ENTRIES`]).
    dems: Mutex<Vec<CachedDem>>,
    /// DEM uploads so far.
    dem_uploads: AtomicU64,
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuContext")
            .field("adapter", &self.info.name)
            .field("backend", &self.info.backend)
            .finish()
    }
}

impl GpuContext {
    /// The shared context of the adapter whose name contains `adapter`
    /// (case-insensitive; `None`: `WGPU_ADAPTER_NAME` if set, else the best adapter,
    /// lavapipe included). Created on first use and then reused by the whole process.
    ///
    /// Errors ([`GpuError`]): [`NoAdapter`](GpuError::NoAdapter);
    /// [`AdapterNotFound`](GpuError::AdapterNotFound) (it lists the adapters);
    /// [`LimitExceeded`](GpuError::LimitExceeded) for an adapter below the limits the
    /// shaders need (256 invocations and 16 KiB of workgroup memory);
    /// [`DeviceCreation`](GpuError::DeviceCreation) or
    /// [`ShaderValidation`](GpuError::ShaderValidation).
    pub fn shared(adapter: Option<&str>) -> Result<Arc<GpuContext>> {
        let (idx, n, wgpu_adapter) = adapters::select(adapter)?;
        let mut devices = DEVICES.lock().map_err(|_| GpuError::Poisoned {
            lock: "device registry",
        })?;
        if devices.len() < n {
            devices.resize(n, None);
        }
        if let Some(c) = &devices[idx] {
            return Ok(c.clone());
        }
        let ctx = Arc::new(GpuContext::create(wgpu_adapter)?);
        devices[idx] = Some(ctx.clone());
        Ok(ctx)
    }

    /// Opens a device on `adapter` (refused below the limits the shaders need), with
    /// its error sinks and every shader's pipeline.
    fn create(adapter: &wgpu::Adapter) -> Result<GpuContext> {
        let info = adapter.get_info();
        let al = adapter.limits();
        let name = &info.name;
        check_adapter_limits(name, &al)?;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("vtrn"),
            required_features: wgpu::Features::empty(),
            required_limits: al.clone(),
            ..Default::default()
        }))
        .map_err(|e| GpuError::DeviceCreation {
            adapter: name.clone(),
            message: e.to_string(),
        })?;
        let (uncaptured, lost) = error_sinks(&device);
        let (layouts, pipelines) = pipelines::build_all(&device, name)?;
        Ok(GpuContext {
            info,
            limits: device.limits(),
            device,
            queue,
            layouts,
            pipelines,
            uncaptured,
            lost,
            dems: Mutex::new(Vec::new()),
            dem_uploads: AtomicU64::new(0),
        })
    }

    /// The adapter's name.
    pub fn adapter_name(&self) -> &str {
        &self.info.name
    }

    /// Software adapter (wgpu device type `Cpu`, e.g. lavapipe) or hardware GPU.
    pub fn device_class(&self) -> DeviceClass {
        match self.info.device_type {
            wgpu::DeviceType::Cpu => DeviceClass::SoftwareGpu,
            _ => DeviceClass::HardwareGpu,
        }
    }

    /// The adapter as `vtrn devices` reports it (with the device's limits).
    pub fn report(&self) -> AdapterReport {
        adapter_report(&self.info, &self.limits)
    }

    /// The engine limits of this device; the workgroup target from the device class
    /// ([`target_groups`]) or `VTRN_GPU_GROUPS`.
    pub fn engine_limits(&self) -> EngineLimits {
        let max_groups = self.limits.max_compute_workgroups_per_dimension;
        EngineLimits {
            max_storage_binding_bytes: self
                .limits
                .max_storage_buffer_binding_size
                .min(self.limits.max_buffer_size),
            max_groups,
            target_groups: std::env::var("VTRN_GPU_GROUPS")
                .ok()
                .and_then(|v| v.trim().parse::<u32>().ok())
                .filter(|g| *g > 0)
                .map_or_else(
                    || target_groups(self.device_class(), max_groups),
                    |g| g.min(max_groups),
                ),
        }
    }

    /// Fails if the device was lost, or with the first error no scope captured.
    fn check_uncaptured(&self) -> Result<()> {
        let poisoned = |lock| GpuError::Poisoned { lock };
        if let Some(message) = self
            .lost
            .lock()
            .map_err(|_| poisoned("device-lost flag"))?
            .clone()
        {
            return Err(GpuError::DeviceLost { message }.into());
        }
        let mut v = self.uncaptured.lock().map_err(|_| poisoned("error sink"))?;
        let me = std::thread::current().id();
        if let Some(k) = v.iter().position(|(t, _)| *t == me) {
            let message = v.remove(k).1;
            v.retain(|(t, _)| *t != me);
            return Err(GpuError::Uncaptured { message }.into());
        }
        Ok(())
    }

    /// Runs `f` inside out-of-memory and validation error scopes.
    pub(super) fn scoped<T>(&self, what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let r = f();
        let ve = pollster::block_on(val.pop());
        let oe = pollster::block_on(oom.pop());
        if let Some(e) = ve {
            return Err(GpuError::Validation {
                what: what.into(),
                message: e.to_string(),
            }
            .into());
        }
        if let Some(e) = oe {
            return Err(GpuError::OutOfMemory {
                what: what.into(),
                message: e.to_string(),
            }
            .into());
        }
        self.check_uncaptured()?;
        r
    }

    /// The device buffer of `dem`'s posts and their reference height, and whether they
    /// were uploaded by this call: an `Arc` uploaded before (and still cached) is
    /// reused, else the posts are uploaded and cached, evicting the least recently
    /// used entry beyond [`DEM_CACHE_ENTRIES`]. Concurrent calls wait for each other,
    /// so a DEM that many threads set at once is uploaded once.
    pub(super) fn dem_buffer(&self, dem: &Arc<Dem>) -> Result<(wgpu::Buffer, f64, bool)> {
        let mut cache = self
            .dems
            .lock()
            .map_err(|_| GpuError::Poisoned { lock: "DEM cache" })?;
        cache.retain(|c| c.dem.strong_count() > 0);
        if let Some(i) = cache
            .iter()
            .position(|c| std::ptr::eq(c.dem.as_ptr(), Arc::as_ptr(dem)))
        {
            let c = cache.remove(i);
            let hit = (c.buffer.clone(), c.reference_m, false);
            cache.push(c);
            return Ok(hit);
        }
        let (posts, reference_m) = dem_posts(dem);
        let buffer = self.scoped("uploading the DEM", || {
            let b = self.storage("vtrn.dem", posts.len() as u64 * 4);
            self.queue.write_buffer(&b, 0, bytemuck::cast_slice(&posts));
            Ok(b)
        })?;
        if cache.len() >= DEM_CACHE_ENTRIES {
            cache.remove(0);
        }
        cache.push(CachedDem {
            dem: Arc::downgrade(dem),
            buffer: buffer.clone(),
            reference_m,
        });
        self.dem_uploads.fetch_add(1, Ordering::Relaxed);
        Ok((buffer, reference_m, true))
    }

    /// DEM uploads on this device so far (one per `Arc<Dem>` while it stays cached).
    pub fn dem_uploads(&self) -> u64 {
        self.dem_uploads.load(Ordering::Relaxed)
    }

    /// The item tables' buffer (written by the host, read by the shaders as uniforms).
    pub(super) fn item_buffer(&self, bytes: u64) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("vtrn.items"),
            size: bytes.max(16).next_multiple_of(16),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    pub(super) fn storage(&self, label: &str, bytes: u64) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes.max(16).next_multiple_of(4),
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_DST
                | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        })
    }

    /// Maps `staging` (already filled by a finished submission) and copies `bytes`.
    pub(super) fn read_staging(
        &self,
        staging: &wgpu::Buffer,
        bytes: u64,
        idx: wgpu::SubmissionIndex,
    ) -> Result<Vec<u8>> {
        let slice = staging.slice(0..bytes);
        let failed = |why: String| GpuError::ReadbackFailed { why };
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        let limit = gpu_timeout();
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(idx),
                timeout: Some(limit),
            })
            .map_err(|e| match e {
                wgpu::PollError::Timeout => GpuError::Timeout {
                    seconds: limit.as_secs_f64(),
                },
                e => failed(format!("waiting for the GPU: {e}")),
            })?;
        rx.recv()
            .map_err(|_| failed("the buffer map callback never ran".into()))?
            .map_err(|e| failed(format!("mapping a read-back buffer: {e}")))?;
        let out = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| failed(format!("reading a mapped buffer: {e}")))?;
            view.to_vec()
        };
        staging.unmap();
        Ok(out)
    }
}

/// The contexts opened so far, one entry per adapter of [`adapters::adapters`]'s list.
static DEVICES: Mutex<Vec<Option<Arc<GpuContext>>>> = Mutex::new(Vec::new());

/// Refuses an adapter `name` whose limits `al` are below what the shaders need.
fn check_adapter_limits(name: &str, al: &wgpu::Limits) -> Result<()> {
    let need = |what: &str, needed: u32, limit: u32| {
        if limit < needed {
            return Err(GpuError::LimitExceeded {
                what: format!("adapter `{name}`: {what}"),
                needed: needed as u64,
                limit: limit as u64,
            });
        }
        Ok(())
    };
    need(
        "invocations per workgroup (max_compute_invocations_per_workgroup)",
        NEED_INVOCATIONS,
        al.max_compute_invocations_per_workgroup,
    )?;
    need(
        "workgroup size x (max_compute_workgroup_size_x)",
        NEED_INVOCATIONS,
        al.max_compute_workgroup_size_x,
    )?;
    need(
        "bytes of workgroup memory (max_compute_workgroup_storage_size)",
        NEED_WORKGROUP_STORAGE,
        al.max_compute_workgroup_storage_size,
    )?;
    Ok(())
}

/// Errors no scope captured, by thread.
type UncapturedErrors = Arc<Mutex<Vec<(std::thread::ThreadId, String)>>>;

/// Installs `device`'s handlers for errors outside any scope and for a lost device,
/// and returns where they record them.
fn error_sinks(device: &wgpu::Device) -> (UncapturedErrors, Arc<Mutex<Option<String>>>) {
    let uncaptured = Arc::new(Mutex::new(Vec::new()));
    {
        let sink = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push((std::thread::current().id(), e.to_string()));
            }
        }));
    }
    let lost = Arc::new(Mutex::new(None));
    {
        let sink = lost.clone();
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut v) = sink.lock() {
                *v = Some(format!("{reason:?}: {message}"));
            }
        });
    }
    (uncaptured, lost)
}
