//! [`WgpuEngine`]: the wgpu [`Engine`] of one filter, an [`Arena`] that holds one.

use super::arena::{Arena, Transfers};
use super::context::GpuContext;
use super::engine::{Engine, EngineLimits, Op, Readback, Resource, Slot};
use super::error::GpuError;
use crate::error::Result;
use crate::pmf::backend::DeviceClass;
use crate::terrain::Dem;
use std::sync::Arc;

/// The wgpu [`Engine`] of one filter: an [`Arena`] of capacity 1, whose every op list
/// runs as one submission with one read-back of
/// [`READBACK_BYTES_PER_FILTER`](super::arena::READBACK_BYTES_PER_FILTER) bytes.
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

    fn read_words(&mut self, res: Resource, n: usize) -> Result<Vec<u32>> {
        self.arena.read_words(0, res, n)
    }

    fn run(&mut self, ops: &[Op]) -> Result<Readback> {
        let mut r = self.arena.run(&[(0, ops)])?;
        r.pop()
            .ok_or_else(|| GpuError::Misuse("no read-back".into()).into())
    }
}
