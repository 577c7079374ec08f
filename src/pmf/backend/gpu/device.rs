//! Adapters, the shared device, the pipelines, and the wgpu [`Engine`].
//!
//! One `wgpu::Instance` per process (created from the environment, so
//! `WGPU_BACKEND=vulkan` and friends apply), its adapters enumerated once, and at most
//! one device per adapter, shared by every backend in the process through a
//! `OnceLock` (tests create backends freely; they never create devices in a loop).
//! Pipelines are built once per device, labelled `vtrn.<shader>`, inside error scopes,
//! so an invalid shader is a typed [`GpuError`] rather than a panic. Every
//! submission runs inside a validation error scope too.
//!
//! Each device also keeps the DEMs it uploaded, keyed by `Arc<Dem>` identity (see
//! [`GpuContext::dem_uploads`]): the filter sets the terrain once per flight, and a
//! Monte Carlo study flies many flights over one `Arc<Dem>`, each on a new backend.

use super::engine::{
    check_in_range, Capacities, Engine, EngineLimits, Op, Readback, Res, Slot, MAX_RESOURCES,
};
use super::error::{AdapterId, GpuError};
use super::params::{MomentPartial, N_SCALARS, WG};
use super::shaders::{BindingKind, Shader};
use crate::error::Result;
use crate::pmf::backend::DeviceClass;
use crate::terrain::Dem;
use serde::Serialize;
use std::borrow::Cow;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock, Weak};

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

fn report(a: &wgpu::Adapter) -> AdapterReport {
    let i = a.get_info();
    let l = a.limits();
    AdapterReport {
        name: i.name,
        backend: i.backend.to_str().to_string(),
        device_type: device_type_name(i.device_type).to_string(),
        driver: i.driver,
        driver_info: i.driver_info,
        max_storage_buffer_binding_size: l.max_storage_buffer_binding_size,
        max_buffer_size: l.max_buffer_size,
        max_compute_workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
        max_compute_invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
        max_compute_workgroup_storage_size: l.max_compute_workgroup_storage_size,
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

struct Registry {
    /// Kept for the life of the process with the adapters it enumerated.
    _instance: wgpu::Instance,
    adapters: Vec<wgpu::Adapter>,
    devices: Mutex<Vec<Option<Arc<GpuContext>>>>,
}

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

static REGISTRY: OnceLock<Registry> = OnceLock::new();

fn registry() -> &'static Registry {
    REGISTRY.get_or_init(|| {
        // The primary backends (Vulkan, Metal, DX12) by default: the GL backend has no
        // compute advantage here and its EGL start-up prints loader noise on headless
        // machines. WGPU_BACKEND (read by `with_env`) still overrides.
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = wgpu::Backends::PRIMARY;
        let instance = wgpu::Instance::new(desc.with_env());
        let mut adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        adapters.sort_by_key(rank);
        let n = adapters.len();
        Registry {
            _instance: instance,
            adapters,
            devices: Mutex::new(vec![None; n]),
        }
    })
}

/// The adapters of this process's instance, best first (see [`GpuContext::shared`]).
pub fn adapters() -> Vec<AdapterReport> {
    registry().adapters.iter().map(report).collect()
}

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
    /// Its posts ([`super::dem_posts`]) on the device.
    buffer: wgpu::Buffer,
    /// Their reference height (m).
    reference_m: f64,
}

/// A device with its queue and pipelines (one per adapter per process).
pub struct GpuContext {
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    device: wgpu::Device,
    queue: wgpu::Queue,
    layouts: Vec<wgpu::BindGroupLayout>,
    pipelines: Vec<wgpu::ComputePipeline>,
    /// Errors no scope captured, with the thread whose call raised them (wgpu runs the
    /// handler on that thread): a call reports only its own thread's errors, so one
    /// Monte Carlo worker's error cannot fail another's call.
    uncaptured: Arc<Mutex<Vec<(std::thread::ThreadId, String)>>>,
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
        let reg = registry();
        if reg.adapters.is_empty() {
            return Err(GpuError::NoAdapter {
                wgpu_backend: std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "unset".into()),
            }
            .into());
        }
        let env_name = std::env::var("WGPU_ADAPTER_NAME").ok();
        let wanted = adapter.or(env_name.as_deref()).filter(|s| !s.is_empty());
        let idx = match wanted {
            None => 0,
            Some(w) => {
                // An index as `vtrn devices` lists it (identical GPUs share a name),
                // else a case-insensitive substring of the name.
                let wl = w.to_lowercase();
                match w.trim().parse::<usize>() {
                    Ok(i) => (i < reg.adapters.len()).then_some(i),
                    Err(_) => reg
                        .adapters
                        .iter()
                        .position(|a| a.get_info().name.to_lowercase().contains(&wl)),
                }
                .ok_or_else(|| GpuError::AdapterNotFound {
                    wanted: w.to_string(),
                    available: reg
                        .adapters
                        .iter()
                        .map(|a| {
                            let i = a.get_info();
                            AdapterId {
                                name: i.name,
                                backend: i.backend.to_str().to_string(),
                            }
                        })
                        .collect(),
                })?
            }
        };
        let mut devices = reg.devices.lock().map_err(|_| GpuError::Poisoned {
            lock: "device registry",
        })?;
        if let Some(c) = &devices[idx] {
            return Ok(c.clone());
        }
        let ctx = Arc::new(GpuContext::create(&reg.adapters[idx])?);
        devices[idx] = Some(ctx.clone());
        Ok(ctx)
    }

    fn create(adapter: &wgpu::Adapter) -> Result<GpuContext> {
        let info = adapter.get_info();
        let al = adapter.limits();
        let name = &info.name;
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
        let mut layouts = Vec::new();
        let mut pipelines = Vec::new();
        for sh in Shader::ALL {
            let label = sh.label();
            let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
            let entries: Vec<wgpu::BindGroupLayoutEntry> = sh
                .bindings()
                .iter()
                .enumerate()
                .map(|(b, kind)| wgpu::BindGroupLayoutEntry {
                    binding: b as u32,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: match kind {
                            BindingKind::Uniform => wgpu::BufferBindingType::Uniform,
                            BindingKind::Read => {
                                wgpu::BufferBindingType::Storage { read_only: true }
                            }
                            BindingKind::ReadWrite => {
                                wgpu::BufferBindingType::Storage { read_only: false }
                            }
                        },
                        // The uniform (binding 0) is one slot of the engine's uniform
                        // arena, chosen per dispatch by a dynamic offset, so that one
                        // bind group serves every dispatch of a shader on the same
                        // buffers.
                        has_dynamic_offset: *kind == BindingKind::Uniform,
                        min_binding_size: None,
                    },
                    count: None,
                })
                .collect();
            let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(&label),
                entries: &entries,
            });
            let desc = wgpu::ShaderModuleDescriptor {
                label: Some(&label),
                source: wgpu::ShaderSource::Wgsl(Cow::Borrowed(sh.source())),
            };
            // Without runtime bounds checks (loop bounding stays on): every index the
            // shaders form is in range for the ops the engines accept, as
            // `engine::check_in_range` states shader by shader and checks before each
            // dispatch (both engines, so the port tests exercise it too).
            let checks = wgpu::ShaderRuntimeChecks {
                bounds_checks: false,
                ..wgpu::ShaderRuntimeChecks::checked()
            };
            // SAFETY: wgpu requires that the shaders never index out of bounds with
            // the checks off; `WgpuEngine::run` refuses any op `check_in_range` cannot
            // prove in range, before recording it.
            let module = unsafe { device.create_shader_module_trusted(desc, checks) };
            let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(&label),
                bind_group_layouts: &[Some(&bgl)],
                immediate_size: 0,
            });
            let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(&label),
                layout: Some(&layout),
                module: &module,
                entry_point: Some(sh.spec().entry_point),
                compilation_options: Default::default(),
                cache: None,
            });
            if let Some(e) = pollster::block_on(scope.pop()) {
                return Err(GpuError::ShaderValidation {
                    adapter: name.clone(),
                    pipeline: label,
                    message: e.to_string(),
                }
                .into());
            }
            layouts.push(bgl);
            pipelines.push(pipeline);
        }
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
        let l = &self.limits;
        AdapterReport {
            name: self.info.name.clone(),
            backend: self.info.backend.to_str().to_string(),
            device_type: device_type_name(self.info.device_type).to_string(),
            driver: self.info.driver.clone(),
            driver_info: self.info.driver_info.clone(),
            max_storage_buffer_binding_size: l.max_storage_buffer_binding_size,
            max_buffer_size: l.max_buffer_size,
            max_compute_workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
            max_compute_invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
            max_compute_workgroup_storage_size: l.max_compute_workgroup_storage_size,
        }
    }

    /// The engine limits of this device; the workgroup target from the device class
    /// ([`super::target_groups`]) or `VTRN_GPU_GROUPS`.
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
                    || super::target_groups(self.device_class(), max_groups),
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
    fn scoped<T>(&self, what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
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
    fn dem_buffer(&self, dem: &Arc<Dem>) -> Result<(wgpu::Buffer, f64, bool)> {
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
        let (posts, reference_m) = super::dem_posts(dem);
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

    fn storage(&self, label: &str, bytes: u64) -> wgpu::Buffer {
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
    fn read_staging(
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

/// Bytes reserved per dispatch for its uniform (at least).
const UNIFORM_SLOT: u64 = 256;

/// Bytes read back per [`Engine::run`]: the scalars then the moments.
const SCALAR_BYTES: u64 = (N_SCALARS * 4) as u64;
const MOMENT_BYTES: u64 = std::mem::size_of::<MomentPartial>() as u64;

/// The wgpu [`Engine`]: buffers on one [`GpuContext`], reused across steps.
pub struct WgpuEngine {
    ctx: Arc<GpuContext>,
    slots: [(wgpu::Buffer, usize); 2],
    dem: wgpu::Buffer,
    taps: (wgpu::Buffer, usize),
    /// First-pass partials and how many workgroups' [`MomentPartial`]s they hold.
    partials: (wgpu::Buffer, u32),
    scalars: wgpu::Buffer,
    moments: wgpu::Buffer,
    uniforms: (wgpu::Buffer, usize),
    uniform_stride: u64,
    staging: wgpu::Buffer,
    dem_uploads: u64,
    transfers: Transfers,
    /// Bind groups by shader and buffers, built on first use and reused by every
    /// later dispatch of that shader on those buffers (the uniform is bound with a
    /// dynamic offset); emptied whenever a buffer is replaced.
    bind_groups: HashMap<(Shader, [Res; MAX_RESOURCES]), wgpu::BindGroup>,
    /// Bind groups built so far (a test pins that steady steps build none).
    bind_groups_built: u64,
}

/// What an engine has cost in host–device round trips since it was made: queue
/// submissions, blocking waits for the device, and bytes read back. Counted so that a
/// test can pin them per filter step and they cannot creep up unnoticed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Transfers {
    /// `queue.submit` calls.
    pub submissions: u64,
    /// Blocking waits for a submission (one per read-back).
    pub waits: u64,
    /// Bytes mapped and copied back to the host.
    pub bytes_read: u64,
}

impl WgpuEngine {
    /// The round trips so far (see [`Transfers`]).
    pub fn transfers(&self) -> Transfers {
        self.transfers
    }

    /// Counts one submission, the wait for it and `bytes` read back.
    fn count_round_trip(&mut self, bytes: u64) {
        self.transfers.submissions += 1;
        self.transfers.waits += 1;
        self.transfers.bytes_read += bytes;
    }

    /// Small initial buffers on `ctx`; they grow on demand.
    pub fn new(ctx: Arc<GpuContext>) -> Result<Self> {
        let c = ctx.clone();
        c.scoped("allocating the vtrn buffers", move || {
            // Every uniform struct is at most `MAX_UNIFORM_BYTES` = 96 bytes (checked at
            // compile time); slots are 256 bytes or the adapter's alignment if larger.
            let align = (ctx.limits.min_uniform_buffer_offset_alignment as u64)
                .max(1)
                .next_power_of_two()
                .max(UNIFORM_SLOT);
            let groups = ctx.engine_limits().target_groups.max(1);
            let e = WgpuEngine {
                slots: [
                    (ctx.storage("vtrn.density_a", 64), 16),
                    (ctx.storage("vtrn.density_b", 64), 16),
                ],
                dem: ctx.storage("vtrn.dem", 16),
                taps: (ctx.storage("vtrn.taps", 1024), 256),
                partials: (
                    ctx.storage("vtrn.partials", groups as u64 * MOMENT_BYTES),
                    groups,
                ),
                scalars: ctx.storage("vtrn.scalars", SCALAR_BYTES),
                moments: ctx.storage("vtrn.moments", MOMENT_BYTES),
                uniforms: (uniform_buffer(&ctx, 16 * align), 16),
                uniform_stride: align,
                staging: ctx.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("vtrn.readback"),
                    size: (SCALAR_BYTES + MOMENT_BYTES).next_multiple_of(16),
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                }),
                dem_uploads: 0,
                transfers: Transfers::default(),
                bind_groups: HashMap::new(),
                bind_groups_built: 0,
                ctx,
            };
            Ok(e)
        })
    }

    /// Bind groups built so far: one per shader and buffer set, then reused.
    pub fn bind_groups_built(&self) -> u64 {
        self.bind_groups_built
    }

    /// Makes the partials hold `groups` workgroups' [`MomentPartial`]s (the largest
    /// partial type), dropping the cached bind groups when the buffer is replaced.
    fn ensure_partials(&mut self, groups: u32) -> Result<()> {
        if self.partials.1 >= groups {
            return Ok(());
        }
        let ctx = self.ctx.clone();
        let b = ctx.scoped("allocating the partials", || {
            Ok(ctx.storage("vtrn.partials", groups as u64 * MOMENT_BYTES))
        })?;
        self.partials = (b, groups);
        self.bind_groups.clear();
        Ok(())
    }

    /// The context this engine runs on.
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// DEM uploads this engine made: 0 when every DEM it was given was already on the
    /// device (see [`GpuContext::dem_uploads`]).
    pub fn dem_uploads(&self) -> u64 {
        self.dem_uploads
    }

    fn buffer(&self, r: Res) -> &wgpu::Buffer {
        match r {
            Res::Slot(s) => &self.slots[s.index()].0,
            Res::Dem => &self.dem,
            Res::Partials => &self.partials.0,
            Res::Scalars => &self.scalars,
            Res::Moments => &self.moments,
            Res::Taps => &self.taps.0,
        }
    }
}

fn uniform_buffer(ctx: &GpuContext, bytes: u64) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("vtrn.uniforms"),
        size: bytes,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

impl Engine for WgpuEngine {
    fn name(&self) -> String {
        format!(
            "gpu (f32, {} via {})",
            self.ctx.info.name,
            self.ctx.info.backend.to_str()
        )
    }

    fn kind(&self) -> DeviceClass {
        self.ctx.device_class()
    }

    fn limits(&self) -> EngineLimits {
        self.ctx.engine_limits()
    }

    fn ensure_slot(&mut self, slot: Slot, cells: usize) -> Result<()> {
        if self.slots[slot.index()].1 >= cells {
            return Ok(());
        }
        self.limits()
            .check_binding(&format!("{cells} f32 density values"), cells)?;
        let ctx = self.ctx.clone();
        let label = format!("vtrn.density_{}", ["a", "b"][slot.index()]);
        let buf = ctx.scoped("allocating the density", || {
            Ok(ctx.storage(&label, cells as u64 * 4))
        })?;
        self.slots[slot.index()] = (buf, cells);
        self.bind_groups.clear();
        Ok(())
    }

    fn write_slot(&mut self, slot: Slot, data: &[f32]) -> Result<()> {
        let (buf, cap) = &self.slots[slot.index()];
        if data.len() > *cap {
            return Err(GpuError::Misuse(format!(
                "slot {slot:?} holds {cap} values, {} written",
                data.len()
            ))
            .into());
        }
        self.ctx
            .queue
            .write_buffer(buf, 0, bytemuck::cast_slice(data));
        Ok(())
    }

    fn set_dem(&mut self, dem: &Arc<Dem>) -> Result<f64> {
        let n = dem.heights().len();
        self.limits().check_binding(&format!("{n} DEM posts"), n)?;
        let (buffer, reference_m, uploaded) = self.ctx.dem_buffer(dem)?;
        if buffer != self.dem {
            self.bind_groups.clear();
        }
        self.dem = buffer;
        self.dem_uploads += u64::from(uploaded);
        Ok(reference_m)
    }

    fn write_taps(&mut self, taps: &[f32]) -> Result<()> {
        if taps.len() > self.taps.1 {
            let ctx = self.ctx.clone();
            let n = taps.len().next_power_of_two();
            let b = ctx.scoped("allocating the taps", || {
                Ok(ctx.storage("vtrn.taps", n as u64 * 4))
            })?;
            self.taps = (b, n);
            self.bind_groups.clear();
        }
        self.ctx
            .queue
            .write_buffer(&self.taps.0, 0, bytemuck::cast_slice(taps));
        Ok(())
    }

    fn read_words(&mut self, res: Res, n: usize) -> Result<Vec<u32>> {
        let src = self.buffer(res);
        let bytes = (n as u64 * 4).max(4);
        if bytes > src.size() {
            return Err(GpuError::Misuse(format!(
                "{res:?} holds {} bytes, {bytes} requested",
                src.size()
            ))
            .into());
        }
        let ctx = self.ctx.clone();
        let out = ctx.scoped("reading a buffer back", || {
            let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("vtrn.readback_large"),
                size: bytes,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let mut enc = ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("vtrn.read"),
                });
            enc.copy_buffer_to_buffer(src, 0, &staging, 0, bytes);
            let idx = ctx.queue.submit(Some(enc.finish()));
            ctx.read_staging(&staging, bytes, idx)
        })?;
        self.count_round_trip(bytes);
        Ok(bytemuck::cast_slice::<u8, u32>(&out)[..n].to_vec())
    }

    fn run(&mut self, ops: &[Op]) -> Result<Readback> {
        let limits = self.limits();
        for op in ops {
            limits.check_groups(op)?;
        }
        let most = ops.iter().map(|o| o.groups()).max().unwrap_or(1);
        self.ensure_partials(most)?;
        let caps = Capacities {
            slots: [self.slots[0].1, self.slots[1].1],
            dem: (self.dem.size() / 4) as usize,
            taps: self.taps.1,
            partial_groups: self.partials.1,
        };
        for op in ops {
            check_in_range(op, &caps)?;
        }
        let stride = self.uniform_stride;
        if ops.len() > self.uniforms.1 {
            let n = ops.len().next_power_of_two();
            let ctx = self.ctx.clone();
            let b = ctx.scoped("allocating uniforms", || {
                Ok(uniform_buffer(&ctx, n as u64 * stride))
            })?;
            self.uniforms = (b, n);
            self.bind_groups.clear();
        }
        let ctx = self.ctx.clone();
        let bytes = ctx.scoped("running the vtrn shaders", || {
            let mut arena = vec![0u8; ops.len() * stride as usize];
            for (i, op) in ops.iter().enumerate() {
                let p = op.params_bytes();
                if p.len() as u64 > stride {
                    return Err(GpuError::LimitExceeded {
                        what: format!("{}: uniform bytes in one slot", op.shader().label()),
                        needed: p.len() as u64,
                        limit: stride,
                    }
                    .into());
                }
                let at = i * stride as usize;
                arena[at..at + p.len()].copy_from_slice(p);
            }
            ctx.queue.write_buffer(&self.uniforms.0, 0, &arena);
            for op in ops {
                let key = bind_key(op);
                if !self.bind_groups.contains_key(&key) {
                    let bg = self.create_bind_group(op);
                    self.bind_groups.insert(key, bg);
                    self.bind_groups_built += 1;
                }
            }
            let mut enc = ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("vtrn.stage"),
                });
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("vtrn.stage"),
                    timestamp_writes: None,
                });
                for (i, op) in ops.iter().enumerate() {
                    let offset = u32::try_from(i as u64 * stride).map_err(|_| {
                        GpuError::Misuse(format!("{} dispatches in one submission", ops.len()))
                    })?;
                    pass.set_pipeline(&ctx.pipelines[op.shader().index()]);
                    pass.set_bind_group(0, &self.bind_groups[&bind_key(op)], &[offset]);
                    pass.dispatch_workgroups(op.groups(), 1, 1);
                }
            }
            enc.copy_buffer_to_buffer(&self.scalars, 0, &self.staging, 0, SCALAR_BYTES);
            enc.copy_buffer_to_buffer(&self.moments, 0, &self.staging, SCALAR_BYTES, MOMENT_BYTES);
            let idx = ctx.queue.submit(Some(enc.finish()));
            ctx.read_staging(&self.staging, SCALAR_BYTES + MOMENT_BYTES, idx)
        })?;
        self.count_round_trip(SCALAR_BYTES + MOMENT_BYTES);
        let mut scalars = [0.0f32; N_SCALARS];
        scalars.copy_from_slice(bytemuck::cast_slice(&bytes[..SCALAR_BYTES as usize]));
        let moments: MomentPartial = bytemuck::pod_read_unaligned(&bytes[SCALAR_BYTES as usize..]);
        Ok(Readback { scalars, moments })
    }
}

/// The bind-group cache key of `op`: its shader and buffers (unused entries are
/// `Res::Scalars` for every op of a shader, so they do not split the key).
fn bind_key(op: &Op) -> (Shader, [Res; MAX_RESOURCES]) {
    let mut r = [Res::Scalars; MAX_RESOURCES];
    r[..op.resources().len()].copy_from_slice(op.resources());
    (op.shader(), r)
}

impl WgpuEngine {
    /// The bind group of `op`'s shader on `op`'s buffers, with the uniform arena at
    /// binding 0 (offset per dispatch; size that of the shader's uniform).
    fn create_bind_group(&self, op: &Op) -> wgpu::BindGroup {
        let sh = op.shader();
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &self.uniforms.0,
                offset: 0,
                size: wgpu::BufferSize::new(op.params_bytes().len() as u64),
            }),
        }];
        for (b, &r) in op.resources().iter().enumerate() {
            entries.push(wgpu::BindGroupEntry {
                binding: b as u32 + 1,
                resource: self.buffer(r).as_entire_binding(),
            });
        }
        self.ctx
            .device
            .create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(&sh.label()),
                layout: &self.ctx.layouts[sh.index()],
                entries: &entries,
            })
    }
}
