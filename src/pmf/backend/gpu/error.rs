//! The GPU backend's typed errors ([`GpuError`], carried by [`crate::Error::Gpu`]).
//!
//! Every message names what was being done and, for limits, the wgpu limit by name, so
//! that the one-line error the binary prints says what to change.

use std::fmt;

/// An adapter as the error messages name it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AdapterId {
    /// The adapter's name, e.g. `llvmpipe (LLVM 15.0.6, 256 bits)`.
    pub name: String,
    /// Its graphics API backend, e.g. `vulkan`.
    pub backend: String,
}

impl fmt::Display for AdapterId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "`{}` ({})", self.name, self.backend)
    }
}

/// `a, b, c`.
fn comma_list(v: &[AdapterId]) -> String {
    v.iter()
        .map(|a| a.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Why the GPU backend is unavailable or failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GpuError {
    /// The process's wgpu instance found no adapter at all.
    #[error(
        "no GPU adapter found (WGPU_BACKEND={wgpu_backend}); install a Vulkan driver (e.g. Mesa's lavapipe: mesa-vulkan-drivers) or use --backend cpu"
    )]
    NoAdapter {
        /// The `WGPU_BACKEND` environment variable, or `unset`.
        wgpu_backend: String,
    },
    /// No adapter's name contains the requested one (case-insensitive).
    #[error("no GPU adapter matches `{wanted}`; available: {}", comma_list(.available))]
    AdapterNotFound {
        /// The requested name (`--adapter` or `WGPU_ADAPTER_NAME`).
        wanted: String,
        /// The adapters that exist, best first.
        available: Vec<AdapterId>,
    },
    /// A resource limit: an adapter offers less than vtrn's shaders need, or a request
    /// exceeds what the adapter (or an engine's buffer) allows.
    #[error("{what}: {needed} needed, the limit is {limit}")]
    LimitExceeded {
        /// The limited quantity, its unit and, where there is one, the wgpu limit's name.
        what: String,
        /// What was needed or requested.
        needed: u64,
        /// What the adapter or buffer allows.
        limit: u64,
    },
    /// The adapter refused to create a device.
    #[error("adapter `{adapter}`: cannot create a device: {message}")]
    DeviceCreation {
        /// The adapter's name.
        adapter: String,
        /// wgpu's reason.
        message: String,
    },
    /// A shader module or its compute pipeline failed validation.
    #[error("adapter `{adapter}`: building the {pipeline} pipeline failed: {message}")]
    ShaderValidation {
        /// The adapter's name.
        adapter: String,
        /// The pipeline's label, `vtrn.<shader>`.
        pipeline: String,
        /// The validation error.
        message: String,
    },
    /// wgpu's validation rejected an operation (an allocation, a submission, a copy).
    #[error("{what}: {message}")]
    Validation {
        /// What was being done.
        what: String,
        /// The validation error.
        message: String,
    },
    /// The device ran out of memory.
    #[error("{what}: out of GPU memory: {message}")]
    OutOfMemory {
        /// What was being done.
        what: String,
        /// wgpu's error.
        message: String,
    },
    /// A wait for the GPU ran past its bound (`VTRN_GPU_TIMEOUT_S`): the device hangs
    /// or is lost.
    #[error("the GPU did not finish within {seconds} s (a hung or lost device); set VTRN_GPU_TIMEOUT_S to wait longer")]
    Timeout {
        /// The bound (s).
        seconds: f64,
    },
    /// The device was lost (driver reset or crash); the process must create a new one.
    #[error("the GPU device was lost: {message}")]
    DeviceLost {
        /// wgpu's reason.
        message: String,
    },
    /// wgpu reported an error outside any error scope.
    #[error("uncaptured wgpu error: {message}")]
    Uncaptured {
        /// wgpu's error.
        message: String,
    },
    /// Waiting for the device or mapping a buffer to read results back failed.
    #[error("read-back failed: {why}")]
    ReadbackFailed {
        /// The failed step and wgpu's reason.
        why: String,
    },
    /// A lock of the shared device was poisoned by a panic in another thread.
    #[error("the {lock} was poisoned by a panic")]
    Poisoned {
        /// Which lock, e.g. `device registry`.
        lock: &'static str,
    },
    /// An engine was asked for something inconsistent with its buffers (a bug in the
    /// caller, never caused by input data), e.g. a slot bound both ways in one dispatch.
    #[error("{0}")]
    Misuse(String),
}
