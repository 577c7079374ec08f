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
    check_in_range, dem_posts, Capacities, Engine, EngineLimits, Op, Readback, Res, Slot,
};
use super::error::{AdapterId, GpuError};
use super::params::MAX_ITEMS;
use super::params::{Bases, MomentPartial, BASES_BYTES, N_SCALARS, WG};
use super::shaders::{BindingKind, Buffer, Shader, MAX_ITEM_BYTES};
use super::workgroups::target_groups;
use crate::error::Result;
use crate::pmf::backend::DeviceClass;
use crate::terrain::Dem;
use serde::Serialize;
use std::borrow::Cow;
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
    /// Its posts ([`dem_posts`]) on the device.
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
                .map(|(b, (buf, kind))| wgpu::BindGroupLayoutEntry {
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
                        // The item table (binding 0) is one window of the engine's
                        // item buffer, chosen per dispatch by a dynamic offset, so
                        // that one bind group serves every dispatch of a shader.
                        has_dynamic_offset: *buf == Buffer::Items,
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
    fn item_buffer(&self, bytes: u64) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("vtrn.items"),
            size: bytes.max(16).next_multiple_of(16),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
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

/// Bytes of one filter's scalars and of its reduced moments.
const SCALAR_BYTES: u64 = (N_SCALARS * 4) as u64;
const MOMENT_BYTES: u64 = std::mem::size_of::<MomentPartial>() as u64;
/// Bytes read back per filter per submission: its scalars and its moments.
pub const READBACK_BYTES_PER_FILTER: u64 = SCALAR_BYTES + MOMENT_BYTES;

/// Taps one filter's region of the taps buffer holds: the largest kernel the
/// convolution shaders accept, a 2-D one whose 16 × 16 tile fits
/// [`CONV2D_SHARED`](super::params::CONV2D_SHARED) (at most 45 × 45 = 2025 taps), or two
/// separable ones of at most 129 taps.
pub const TAPS_PER_FILTER: usize = 2048;

/// Density regions are allocated in multiples of this many cells (256 bytes).
const CELL_ALIGN: usize = 64;

/// A filter's partials start at a multiple of this many bytes, so that they are a
/// whole number of f32, vec2 and [`MomentPartial`] (36-byte) elements from the start.
const PARTIAL_ALIGN: u64 = 72;

/// Where one filter's density slots lie in the `cells` buffer (first cell, capacity).
#[derive(Debug, Clone, Copy, Default)]
struct Member {
    slots: [(usize, usize); 2],
    /// Whether the filter set its terrain (the DEM is shared by every filter).
    has_dem: bool,
}

/// The buffers of up to `capacity` filters on one device, and the execution of their
/// [`Op`] lists, several filters per dispatch.
///
/// Layout: filter `m` (an index below `capacity`) owns two regions of the one `cells`
/// buffer (its density and its scratch, allocated on demand and compacted when the
/// buffer grows), its partials at `m · partial_stride` bytes, its scalars at
/// `m · N_SCALARS`, its reduced moments at index `m` and its taps at
/// `m · TAPS_PER_FILTER`; the DEM is shared. [`Arena::run`] merges the filters' op
/// lists into dispatches of one shader each (an [`Bases`] item per filter, the
/// dispatch's y dimension), records them in one compute pass, and reads back every
/// filter's scalars and moments after one submission.
pub struct Arena {
    ctx: Arc<GpuContext>,
    /// One entry per filter index (`capacity` of them).
    members: Vec<Option<Member>>,
    /// The limits an op of one filter obeys: the device's, with this arena's
    /// workgroup target (fixed when it is made).
    limits: EngineLimits,
    /// The density regions; its capacity in cells is `cells.size() / 4`.
    cells: wgpu::Buffer,
    cells_next: usize,
    dem: wgpu::Buffer,
    /// MomentPartials each filter's partials hold, and the bytes between filters.
    partial_groups: u32,
    partial_stride: u64,
    partials: wgpu::Buffer,
    scalars: wgpu::Buffer,
    moments: wgpu::Buffer,
    taps: wgpu::Buffer,
    /// The item tables of a submission: dispatch d's table at a multiple of
    /// `item_align`, right after the previous one's items; each is bound as a window
    /// of [`MAX_ITEMS`] items (the windows overlap; a shader reads only its items).
    items: wgpu::Buffer,
    item_align: u64,
    staging: wgpu::Buffer,
    dem_uploads: u64,
    transfers: Transfers,
    /// One bind group per shader (every dispatch of a shader binds the same buffers;
    /// the item window is a dynamic offset), built on first use; emptied whenever a
    /// buffer is replaced.
    bind_groups: Vec<Option<wgpu::BindGroup>>,
    bind_groups_built: u64,
}

/// What an engine has cost in host–device round trips since it was made: queue
/// submissions, blocking waits for the device, and bytes read back. Counted so that a
/// test can pin them per filter step and they cannot creep up unnoticed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Transfers {
    /// `queue.submit` calls that ran shaders or read buffers back.
    pub submissions: u64,
    /// Blocking waits for a submission (one per read-back).
    pub waits: u64,
    /// Bytes mapped and copied back to the host.
    pub bytes_read: u64,
    /// Compute dispatches recorded.
    pub dispatches: u64,
}

impl Arena {
    /// Buffers for up to `capacity` filters (at most the adapter's workgroups per
    /// dimension, the dispatch's y count) whose ops aim at `target_groups` workgroups.
    pub fn new(ctx: Arc<GpuContext>, capacity: usize, target_groups: u32) -> Result<Arena> {
        let max_y = ctx.limits.max_compute_workgroups_per_dimension as usize;
        if capacity == 0 || capacity > max_y {
            return Err(GpuError::LimitExceeded {
                what: "filters in one batch (max_compute_workgroups_per_dimension; at least 1)"
                    .into(),
                needed: capacity as u64,
                limit: max_y as u64,
            }
            .into());
        }
        let item_align = (ctx.limits.min_uniform_buffer_offset_alignment as u64)
            .max(1)
            .next_power_of_two()
            .max(256);
        let window_bytes = (MAX_ITEMS * MAX_ITEM_BYTES) as u64;
        let max_uniform = ctx.limits.max_uniform_buffer_binding_size;
        if window_bytes > max_uniform {
            return Err(GpuError::LimitExceeded {
                what: "bytes of an item table in one uniform binding (max_uniform_buffer_binding_size)".into(),
                needed: window_bytes,
                limit: max_uniform,
            }
            .into());
        }
        let groups = target_groups.max(1);
        let partial_stride = (groups as u64 * MOMENT_BYTES).next_multiple_of(PARTIAL_ALIGN);
        let cap = capacity as u64;
        // Every per-filter buffer is one binding: refuse a batch they cannot hold.
        let binding = ctx.engine_limits().max_storage_binding_bytes;
        for (what, bytes) in [
            ("taps", cap * TAPS_PER_FILTER as u64 * 4),
            ("first-pass partials", cap * partial_stride),
        ] {
            if bytes > binding {
                return Err(GpuError::LimitExceeded {
                    what: format!(
                        "bytes of the {what} of a batch of {capacity} filters in one storage binding (max_storage_buffer_binding_size; use a smaller batch)"
                    ),
                    needed: bytes,
                    limit: binding,
                }
                .into());
            }
        }
        let c = ctx.clone();
        c.scoped("allocating the vtrn buffers", move || {
            let items_bytes = 16 * item_align + window_bytes;
            Ok(Arena {
                members: vec![None; capacity],
                limits: EngineLimits {
                    target_groups: groups,
                    ..ctx.engine_limits()
                },
                cells: ctx.storage("vtrn.cells", 64 * 4),
                cells_next: 0,
                dem: ctx.storage("vtrn.dem", 16),
                partial_groups: groups,
                partial_stride,
                partials: ctx.storage("vtrn.partials", cap * partial_stride),
                scalars: ctx.storage("vtrn.scalars", cap * SCALAR_BYTES),
                moments: ctx.storage("vtrn.moments", cap * MOMENT_BYTES),
                taps: ctx.storage("vtrn.taps", cap * TAPS_PER_FILTER as u64 * 4),
                items: ctx.item_buffer(items_bytes),
                item_align,
                staging: ctx.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("vtrn.readback"),
                    size: (cap * READBACK_BYTES_PER_FILTER).next_multiple_of(16),
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                }),
                dem_uploads: 0,
                transfers: Transfers::default(),
                bind_groups: vec![None; Shader::ALL.len()],
                bind_groups_built: 0,
                ctx,
            })
        })
    }

    /// Filters the arena holds at most.
    pub fn capacity(&self) -> usize {
        self.members.len()
    }

    /// Cells the `cells` buffer holds.
    fn cells_cap(&self) -> usize {
        (self.cells.size() / 4) as usize
    }

    /// Filters it holds now.
    pub fn members(&self) -> usize {
        self.members.iter().filter(|m| m.is_some()).count()
    }

    /// A new filter's index, or an error when all `capacity` are taken.
    pub fn add_member(&mut self) -> Result<usize> {
        let m = self
            .members
            .iter()
            .position(|m| m.is_none())
            .ok_or_else(|| GpuError::LimitExceeded {
                what: "filters in one batch (its capacity)".into(),
                needed: self.capacity() as u64 + 1,
                limit: self.capacity() as u64,
            })?;
        self.members[m] = Some(Member::default());
        Ok(m)
    }

    /// Frees filter `m`'s index; its density regions are reclaimed at the next
    /// compaction.
    pub fn remove_member(&mut self, m: usize) {
        if let Some(slot) = self.members.get_mut(m) {
            *slot = None;
        }
    }

    fn member(&self, m: usize) -> Result<&Member> {
        self.members
            .get(m)
            .and_then(|x| x.as_ref())
            .ok_or_else(|| GpuError::Misuse(format!("no filter {m} in the batch")).into())
    }

    /// The round trips so far (see [`Transfers`]).
    pub fn transfers(&self) -> Transfers {
        self.transfers
    }

    /// Bind groups built so far: one per shader and buffer set, then reused.
    pub fn bind_groups_built(&self) -> u64 {
        self.bind_groups_built
    }

    /// The context this arena runs on.
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// DEM uploads this arena made: 0 when every DEM it was given was already on the
    /// device (see [`GpuContext::dem_uploads`]).
    pub fn dem_uploads(&self) -> u64 {
        self.dem_uploads
    }

    /// The limits an op of one filter obeys; `target_groups` is this arena's.
    pub fn limits(&self) -> EngineLimits {
        self.limits
    }

    /// Human-readable name, e.g. `gpu (f32, llvmpipe … via vulkan)`.
    pub fn name(&self) -> String {
        format!(
            "gpu (f32, {} via {})",
            self.ctx.info.name,
            self.ctx.info.backend.to_str()
        )
    }

    /// What the arena computes on.
    pub fn kind(&self) -> DeviceClass {
        self.ctx.device_class()
    }

    /// Makes filter `m`'s `slot` hold at least `cells` values (its contents become
    /// unspecified when it grows; the other slot and the other filters' keep theirs).
    /// When the `cells` buffer is full, it is replaced by one twice the live size
    /// (capped at the binding limit) with the live regions packed at its start.
    pub fn ensure_slot(&mut self, m: usize, slot: Slot, cells: usize) -> Result<()> {
        if self.member(m)?.slots[slot.index()].1 >= cells {
            return Ok(());
        }
        let need = cells.max(1).next_multiple_of(CELL_ALIGN);
        // The slot's old region is not kept by a compaction (its contents may go), but
        // it stays the slot's when the compaction fails, so a refused growth leaves
        // the filter as it was.
        let old = self.member(m)?.slots[slot.index()];
        if let Some(mem) = self.members[m].as_mut() {
            mem.slots[slot.index()] = (0, 0);
        }
        if self.cells_next + need > self.cells_cap() {
            if let Err(e) = self.compact(need) {
                if let Some(mem) = self.members[m].as_mut() {
                    mem.slots[slot.index()] = old;
                }
                return Err(e);
            }
        }
        if let Some(mem) = self.members[m].as_mut() {
            mem.slots[slot.index()] = (self.cells_next, need);
        }
        self.cells_next += need;
        Ok(())
    }

    /// Replaces `cells` by a buffer with room for the live regions plus `extra` cells,
    /// the live regions copied to its start (one copy per region, in the queue before
    /// any later submission).
    fn compact(&mut self, extra: usize) -> Result<()> {
        let live: usize = self
            .members
            .iter()
            .flatten()
            .map(|m| m.slots[0].1 + m.slots[1].1)
            .sum();
        let total = live + extra;
        let limits = self.limits();
        let max = limits.max_values() as usize;
        if total > max {
            return Err(GpuError::LimitExceeded {
                what: format!(
                    "f32 density values of {} filter(s) in one storage binding (the adapter's max_storage_buffer_binding_size of {} bytes, ÷ 4)",
                    self.members(),
                    limits.max_storage_binding_bytes
                ),
                needed: total as u64,
                limit: max as u64,
            }
            .into());
        }
        let cap = (2 * total).clamp(total, max);
        let ctx = self.ctx.clone();
        let mut members = self.members.clone();
        let (buf, next) = ctx.scoped("allocating the density", || {
            let buf = ctx.storage("vtrn.cells", cap as u64 * 4);
            let mut enc = ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("vtrn.compact"),
                });
            let mut next = 0usize;
            for mem in members.iter_mut().flatten() {
                for s in &mut mem.slots {
                    if s.1 > 0 {
                        enc.copy_buffer_to_buffer(
                            &self.cells,
                            s.0 as u64 * 4,
                            &buf,
                            next as u64 * 4,
                            s.1 as u64 * 4,
                        );
                        s.0 = next;
                        next += s.1;
                    }
                }
            }
            ctx.queue.submit(Some(enc.finish()));
            Ok((buf, next))
        })?;
        self.members = members;
        self.cells = buf;
        self.cells_next = next;
        self.forget_bind_groups();
        Ok(())
    }

    /// Writes `data` at the start of filter `m`'s `slot`.
    pub fn write_slot(&mut self, m: usize, slot: Slot, data: &[f32]) -> Result<()> {
        let (base, cap) = self.member(m)?.slots[slot.index()];
        if data.len() > cap {
            return Err(GpuError::Misuse(format!(
                "slot {slot:?} holds {cap} values, {} written",
                data.len()
            ))
            .into());
        }
        self.ctx
            .queue
            .write_buffer(&self.cells, base as u64 * 4, bytemuck::cast_slice(data));
        Ok(())
    }

    /// Binds `dem` for filter `m` (uploaded once per `Arc` and device, see
    /// [`GpuContext::dem_uploads`]). The filters of an arena share one DEM: another
    /// DEM is refused while a different filter has set one.
    pub fn set_dem(&mut self, m: usize, dem: &Arc<Dem>) -> Result<f64> {
        let n = dem.heights().len();
        self.limits().check_binding(&format!("{n} DEM posts"), n)?;
        self.member(m)?;
        let (buffer, reference_m, uploaded) = self.ctx.dem_buffer(dem)?;
        if buffer != self.dem {
            let others = self
                .members
                .iter()
                .enumerate()
                .any(|(k, x)| k != m && x.is_some_and(|x| x.has_dem));
            if others {
                return Err(GpuError::Misuse(
                    "the filters of one GPU batch fly over one DEM; this one set another".into(),
                )
                .into());
            }
            self.dem = buffer;
            self.forget_bind_groups();
        }
        if let Some(mem) = self.members[m].as_mut() {
            mem.has_dem = true;
        }
        self.dem_uploads += u64::from(uploaded);
        Ok(reference_m)
    }

    /// Replaces filter `m`'s convolution taps.
    pub fn write_taps(&mut self, m: usize, taps: &[f32]) -> Result<()> {
        self.member(m)?;
        if taps.len() > TAPS_PER_FILTER {
            return Err(GpuError::LimitExceeded {
                what: "convolution taps of one filter".into(),
                needed: taps.len() as u64,
                limit: TAPS_PER_FILTER as u64,
            }
            .into());
        }
        self.ctx.queue.write_buffer(
            &self.taps,
            (m * TAPS_PER_FILTER * 4) as u64,
            bytemuck::cast_slice(taps),
        );
        Ok(())
    }

    /// The buffer, first byte and byte capacity of filter `m`'s `res`.
    fn region(&self, m: usize, res: Res) -> Result<(&wgpu::Buffer, u64, u64)> {
        let mem = self.member(m)?;
        let m = m as u64;
        Ok(match res {
            Res::Slot(s) => {
                let (b, c) = mem.slots[s.index()];
                (&self.cells, b as u64 * 4, c as u64 * 4)
            }
            Res::Dem => (&self.dem, 0, self.dem.size()),
            Res::Partials => (&self.partials, m * self.partial_stride, self.partial_stride),
            Res::Scalars => (&self.scalars, m * SCALAR_BYTES, SCALAR_BYTES),
            Res::Moments => (&self.moments, m * MOMENT_BYTES, MOMENT_BYTES),
            Res::Taps => {
                let t = TAPS_PER_FILTER as u64 * 4;
                (&self.taps, m * t, t)
            }
        })
    }

    /// The first `n` 32-bit words of filter `m`'s `res` (tests and `read_density`).
    pub fn read_words(&mut self, m: usize, res: Res, n: usize) -> Result<Vec<u32>> {
        let (src, at, cap) = self.region(m, res)?;
        let bytes = (n as u64 * 4).max(4);
        if bytes > cap {
            return Err(
                GpuError::Misuse(format!("{res:?} holds {cap} bytes, {bytes} requested")).into(),
            );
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
            enc.copy_buffer_to_buffer(src, at, &staging, 0, bytes);
            let idx = ctx.queue.submit(Some(enc.finish()));
            ctx.read_staging(&staging, bytes, idx)
        })?;
        self.transfers.submissions += 1;
        self.transfers.waits += 1;
        self.transfers.bytes_read += bytes;
        Ok(bytemuck::cast_slice::<u8, u32>(&out)[..n].to_vec())
    }

    /// Drops the cached bind groups (after a buffer they bind was replaced).
    fn forget_bind_groups(&mut self) {
        self.bind_groups.iter_mut().for_each(|b| *b = None);
    }

    /// What filter `m`'s buffers hold, for [`check_in_range`].
    fn capacities(&self, m: usize) -> Result<Capacities> {
        let mem = self.member(m)?;
        Ok(Capacities {
            slots: [mem.slots[0].1, mem.slots[1].1],
            dem: (self.dem.size() / 4) as usize,
            taps: TAPS_PER_FILTER,
            partial_groups: self.partial_groups,
        })
    }

    /// Makes every filter's partials hold `groups` workgroups' [`MomentPartial`]s
    /// (partials are scratch within a submission, so the old contents are dropped).
    fn ensure_partials(&mut self, groups: u32) -> Result<()> {
        if self.partial_groups >= groups {
            return Ok(());
        }
        let stride = (groups as u64 * MOMENT_BYTES).next_multiple_of(PARTIAL_ALIGN);
        let ctx = self.ctx.clone();
        let cap = self.capacity() as u64;
        let b = ctx.scoped("allocating the partials", || {
            Ok(ctx.storage("vtrn.partials", cap * stride))
        })?;
        self.partials = b;
        self.partial_groups = groups;
        self.partial_stride = stride;
        self.forget_bind_groups();
        Ok(())
    }

    /// Runs each filter's ops in order, all filters in one submission, and reads back
    /// every filter's scalars and moments (one wait).
    ///
    /// The lists are merged into dispatches of one shader each, greedily: the next
    /// dispatch runs the shader at the head of the longest remaining list, for every
    /// filter whose next op is of that shader (one op per filter per dispatch, so each
    /// filter's order is kept; different filters touch disjoint regions). Filters at
    /// the same stage (the usual case in a Monte Carlo) thus share every dispatch,
    /// and a filter that re-grids or uses the 2-D kernel adds only its own dispatches.
    /// A dispatch holds at most [`MAX_ITEMS`] filters (the item table is a uniform
    /// array of that length); more at one stage are dispatched in chunks. Each
    /// filter's arithmetic does not depend on the others in its dispatches: its ops
    /// carry their own workgroup counts.
    pub fn run(&mut self, work: &[(usize, &[Op])]) -> Result<Vec<Readback>> {
        let limits = self.limits();
        let most = work
            .iter()
            .flat_map(|w| w.1.iter().map(|o| o.groups()))
            .max()
            .unwrap_or(1);
        self.ensure_partials(most)?;
        for (m, ops) in work {
            let caps = self.capacities(*m)?;
            for op in *ops {
                limits.check_groups(op)?;
                check_in_range(op, &caps)?;
            }
        }
        let dispatches = merge(work);
        // The item tables, packed: dispatch d's at `offsets[d]` (a multiple of the
        // uniform offset alignment), one `write_buffer` for all (each call stages its
        // own copy; one per dispatch cost ~1 ms a dispatch on lavapipe).
        let mut tables: Vec<u8> = Vec::new();
        let mut offsets = Vec::with_capacity(dispatches.len());
        for (_, items) in &dispatches {
            tables.resize(
                (tables.len() as u64).next_multiple_of(self.item_align) as usize,
                0,
            );
            offsets.push(tables.len() as u64);
            for &(w, op) in items {
                tables.extend_from_slice(op.params_bytes());
                tables.extend_from_slice(bytemuck::bytes_of(&self.bases(work[w].0, op)?));
            }
        }
        tables.resize(tables.len().next_multiple_of(4), 0);
        // The last window is bound up to MAX_ITEMS items past its start.
        let need = offsets
            .last()
            .map_or(0, |o| o + (MAX_ITEMS * MAX_ITEM_BYTES) as u64);
        if need > self.items.size() {
            let bytes = need.next_power_of_two();
            let ctx = self.ctx.clone();
            let b = ctx.scoped("allocating the item tables", || Ok(ctx.item_buffer(bytes)))?;
            self.items = b;
            self.forget_bind_groups();
        }
        for (sh, _) in &dispatches {
            if self.bind_groups[sh.index()].is_none() {
                let bg = self.create_bind_group(*sh);
                self.bind_groups[sh.index()] = Some(bg);
                self.bind_groups_built += 1;
            }
        }
        let ctx = self.ctx.clone();
        let cap = self.capacity() as u64;
        let rb_bytes = cap * READBACK_BYTES_PER_FILTER;
        let bytes = ctx.scoped("running the vtrn shaders", || {
            if !tables.is_empty() {
                ctx.queue.write_buffer(&self.items, 0, &tables);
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
                for (d, (sh, items)) in dispatches.iter().enumerate() {
                    let offset = u32::try_from(offsets[d]).map_err(|_| {
                        GpuError::Misuse(format!(
                            "{} dispatches in one submission",
                            dispatches.len()
                        ))
                    })?;
                    let groups = items.iter().map(|(_, o)| o.groups()).max().unwrap_or(1);
                    let bg = self.bind_groups[sh.index()]
                        .as_ref()
                        .ok_or_else(|| GpuError::Misuse("a bind group is missing".into()))?;
                    pass.set_pipeline(&ctx.pipelines[sh.index()]);
                    pass.set_bind_group(0, bg, &[offset]);
                    pass.dispatch_workgroups(groups, items.len() as u32, 1);
                }
            }
            enc.copy_buffer_to_buffer(&self.scalars, 0, &self.staging, 0, cap * SCALAR_BYTES);
            enc.copy_buffer_to_buffer(
                &self.moments,
                0,
                &self.staging,
                cap * SCALAR_BYTES,
                cap * MOMENT_BYTES,
            );
            let idx = ctx.queue.submit(Some(enc.finish()));
            ctx.read_staging(&self.staging, rb_bytes, idx)
        })?;
        self.transfers.submissions += 1;
        self.transfers.waits += 1;
        self.transfers.bytes_read += rb_bytes;
        self.transfers.dispatches += dispatches.len() as u64;
        let sc = SCALAR_BYTES as usize;
        let mo = MOMENT_BYTES as usize;
        let moments_at = self.capacity() * sc;
        Ok(work
            .iter()
            .map(|&(m, _)| {
                let mut scalars = [0.0f32; N_SCALARS];
                scalars.copy_from_slice(bytemuck::cast_slice(&bytes[m * sc..(m + 1) * sc]));
                let at = moments_at + m * mo;
                let moments: MomentPartial = bytemuck::pod_read_unaligned(&bytes[at..at + mo]);
                Readback { scalars, moments }
            })
            .collect())
    }

    /// The item bases of filter `m`'s `op`.
    fn bases(&self, m: usize, op: &Op) -> Result<Bases> {
        let mem = self.member(m)?;
        let mut slots = op.slots().map(|s| mem.slots[s.index()].0 as u32);
        let (a, b) = (slots.next().unwrap_or(0), slots.next().unwrap_or(0));
        let pb = op.shader().spec().partial_bytes as u64;
        // 0 for a shader without partials.
        let partials = (m as u64 * self.partial_stride)
            .checked_div(pb)
            .unwrap_or(0) as u32;
        Ok(Bases {
            groups: op.groups(),
            a,
            b,
            partials,
            scalars: (m * N_SCALARS) as u32,
            moments: m as u32,
            taps: (m * TAPS_PER_FILTER) as u32,
            _pad0: 0,
        })
    }

    /// The bind group of `sh` on the arena's buffers, the item buffer's first window at
    /// binding 0 (moved per dispatch by the dynamic offset).
    fn create_bind_group(&self, sh: Shader) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry> = sh
            .bindings()
            .iter()
            .enumerate()
            .map(|(b, (buf, _))| wgpu::BindGroupEntry {
                binding: b as u32,
                resource: match buf {
                    Buffer::Items => wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: &self.items,
                        offset: 0,
                        size: wgpu::BufferSize::new(
                            (MAX_ITEMS * (sh.spec().params_bytes + BASES_BYTES)) as u64,
                        ),
                    }),
                    Buffer::Dem => self.dem.as_entire_binding(),
                    Buffer::Cells => self.cells.as_entire_binding(),
                    Buffer::Partials => self.partials.as_entire_binding(),
                    Buffer::Scalars => self.scalars.as_entire_binding(),
                    Buffer::Moments => self.moments.as_entire_binding(),
                    Buffer::Taps => self.taps.as_entire_binding(),
                },
            })
            .collect();
        self.ctx
            .device
            .create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(&sh.label()),
                layout: &self.ctx.layouts[sh.index()],
                entries: &entries,
            })
    }
}

/// The dispatches of [`Arena::run`]: each a shader and its (list index, op) items, at
/// most [`MAX_ITEMS`] of them.
type Dispatch<'a> = (Shader, Vec<(usize, &'a Op)>);

/// Merges op lists into dispatches (see [`Arena::run`]).
fn merge<'a>(work: &'a [(usize, &'a [Op])]) -> Vec<Dispatch<'a>> {
    let mut heads = vec![0usize; work.len()];
    let mut out = Vec::new();
    loop {
        let left = |w: usize| work[w].1.len() - heads[w];
        let Some(first) = (0..work.len())
            .filter(|&w| left(w) > 0)
            .max_by_key(|&w| (left(w), std::cmp::Reverse(w)))
        else {
            return out;
        };
        let sh = work[first].1[heads[first]].shader();
        let mut items = Vec::new();
        for (w, (_, ops)) in work.iter().enumerate() {
            if let Some(op) = ops.get(heads[w]) {
                if op.shader() == sh {
                    items.push((w, op));
                    heads[w] += 1;
                }
            }
        }
        // At most MAX_ITEMS items per dispatch (the item table's length).
        let mut rest = items.as_slice();
        while !rest.is_empty() {
            let (chunk, tail) = rest.split_at(rest.len().min(MAX_ITEMS));
            out.push((sh, chunk.to_vec()));
            rest = tail;
        }
    }
}

/// The wgpu [`Engine`] of one filter: an [`Arena`] of capacity 1, whose every op list
/// runs as one submission with one read-back of [`READBACK_BYTES_PER_FILTER`] bytes.
pub struct WgpuEngine {
    arena: Arena,
}

impl WgpuEngine {
    /// Small initial buffers on `ctx`; they grow on demand. Ops aim at the device's
    /// workgroup target ([`GpuContext::engine_limits`]).
    pub fn new(ctx: Arc<GpuContext>) -> Result<Self> {
        let target = ctx.engine_limits().target_groups;
        Self::with_target_groups(ctx, target)
    }

    /// The same, with ops aiming at `target_groups` workgroups (a batch's per-filter
    /// target, to compare a filter alone with the same filter in a batch bit for bit).
    pub fn with_target_groups(ctx: Arc<GpuContext>, target_groups: u32) -> Result<Self> {
        let mut arena = Arena::new(ctx, 1, target_groups)?;
        arena.add_member()?;
        Ok(WgpuEngine { arena })
    }

    /// The round trips so far (see [`Transfers`]).
    pub fn transfers(&self) -> Transfers {
        self.arena.transfers()
    }

    /// Bind groups built so far: one per shader, then reused.
    pub fn bind_groups_built(&self) -> u64 {
        self.arena.bind_groups_built()
    }

    /// The context this engine runs on.
    pub fn context(&self) -> &Arc<GpuContext> {
        self.arena.context()
    }

    /// DEM uploads this engine made: 0 when every DEM it was given was already on the
    /// device (see [`GpuContext::dem_uploads`]).
    pub fn dem_uploads(&self) -> u64 {
        self.arena.dem_uploads()
    }
}

impl Engine for WgpuEngine {
    fn name(&self) -> String {
        self.arena.name()
    }

    fn kind(&self) -> DeviceClass {
        self.arena.kind()
    }

    fn limits(&self) -> EngineLimits {
        self.arena.limits()
    }

    fn ensure_slot(&mut self, slot: Slot, cells: usize) -> Result<()> {
        self.arena.ensure_slot(0, slot, cells)
    }

    fn write_slot(&mut self, slot: Slot, data: &[f32]) -> Result<()> {
        self.arena.write_slot(0, slot, data)
    }

    fn set_dem(&mut self, dem: &Arc<Dem>) -> Result<f64> {
        self.arena.set_dem(0, dem)
    }

    fn write_taps(&mut self, taps: &[f32]) -> Result<()> {
        self.arena.write_taps(0, taps)
    }

    fn read_words(&mut self, res: Res, n: usize) -> Result<Vec<u32>> {
        self.arena.read_words(0, res, n)
    }

    fn run(&mut self, ops: &[Op]) -> Result<Readback> {
        let mut r = self.arena.run(&[(0, ops)])?;
        r.pop()
            .ok_or_else(|| GpuError::Misuse("no read-back".into()).into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pmf::backend::gpu::params::*;

    fn sum(n: u32) -> Op {
        let p = SumParams {
            n,
            _pad0: 0,
            _pad1: 0,
            _pad2: 0,
        };
        Op::sum(p, Slot::A, 1)
    }

    fn reduce(out_index: u32) -> Op {
        Op::reduce_sum(ReduceParams {
            n_partials: 1,
            out_index,
            _pad0: 0,
            _pad1: 0,
        })
    }

    fn moments() -> Op {
        let p = MomentParams {
            nx: 3,
            ny: 3,
            hx: 1,
            hy: 1,
            border: 1,
            _pad0: 0,
            _pad1: 0,
            _pad2: 0,
        };
        Op::moments(p, Slot::B, 2)
    }

    #[test]
    fn merge_keeps_each_lists_order_shares_stages_and_chunks() {
        // 1100 lists at the same stage (sum, reduce, moments) and 3 that start with
        // an extra moments pass: the longest lists go first, so the extra pass runs
        // alone and the rest is shared: 4 stages, the 1100-item ones in chunks of
        // MAX_ITEMS.
        let same = vec![sum(9), reduce(5), moments()];
        let extra = vec![moments(), sum(9), reduce(5), moments()];
        let mut lists: Vec<(usize, Vec<Op>)> = (0..1100).map(|m| (m, same.clone())).collect();
        lists.extend((1100..1103).map(|m| (m, extra.clone())));
        let work: Vec<(usize, &[Op])> = lists.iter().map(|(m, o)| (*m, o.as_slice())).collect();
        let d = merge(&work);
        let chunks = 1103usize.div_ceil(MAX_ITEMS);
        assert_eq!(
            d.len(),
            1 + 3 * chunks,
            "{:?}",
            d.iter().map(|x| (x.0, x.1.len())).collect::<Vec<_>>()
        );
        assert_eq!((d[0].0, d[0].1.len()), (Shader::Moments, 3));
        assert!(d.iter().all(|(_, items)| items.len() <= MAX_ITEMS));
        // Every op once, each list's ops in order.
        let mut seen: Vec<Vec<Shader>> = vec![Vec::new(); work.len()];
        for (sh, items) in &d {
            for &(w, op) in items {
                assert_eq!(op.shader(), *sh);
                seen[w].push(*sh);
            }
        }
        for (w, (_, ops)) in work.iter().enumerate() {
            let want: Vec<Shader> = ops.iter().map(|o| o.shader()).collect();
            assert_eq!(seen[w], want, "list {w}");
        }
    }
}
