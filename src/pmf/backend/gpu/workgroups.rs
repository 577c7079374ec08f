//! How many workgroups a grid-stride dispatch of one filter aims at, by device class
//! (a batch's per-filter targets are in [`super::batch`]).

use crate::pmf::backend::DeviceClass;

/// Workgroups a grid-stride dispatch aims at on a hardware GPU: 4096 × 256 = 1 Mi
/// invocations, several waves of what a large GPU keeps resident (an H100 holds about
/// 270 K threads), so that every core has work and memory latency is hidden; capped by
/// the adapter's `max_compute_workgroups_per_dimension` (65 535 in WebGPU).
pub const HARDWARE_TARGET_GROUPS: u32 = 4096;

/// Workgroups a dispatch aims at on a software adapter: lavapipe runs a workgroup as
/// one coroutine per invocation on a host thread with a fixed cost of ~7 µs, so a few
/// hundred keep that cost small. Fewer would not do: with 8-64 groups each
/// invocation's sequential f32 sum runs over hundreds of cells at 2049², which moves
/// the mean by 2e-5 cell (beyond the parity tolerance), and with 8-16 groups lavapipe
/// returns wrong `conv2d` results at 2049² (> 1000 tiles per workgroup; the cause is
/// not known, and it is not seen with 64 or more).
pub const SOFTWARE_TARGET_GROUPS: u32 = 256;

/// The workgroup count a grid-stride dispatch aims at on a device of class `class`
/// whose adapter allows `max_per_dimension` groups per dimension:
/// [`HARDWARE_TARGET_GROUPS`] on a GPU, [`SOFTWARE_TARGET_GROUPS`] on a software
/// adapter, never more than `max_per_dimension`. No dispatch dimension can exceed the
/// limit: every kernel is a grid-stride loop over its items (or tiles), so fewer
/// groups than items only means more iterations each. `VTRN_GPU_GROUPS` overrides it
/// (for measurements; still capped by the adapter).
pub fn target_groups(class: DeviceClass, max_per_dimension: u32) -> u32 {
    let t = match class {
        DeviceClass::HardwareGpu => HARDWARE_TARGET_GROUPS,
        _ => SOFTWARE_TARGET_GROUPS,
    };
    t.min(max_per_dimension.max(1))
}
