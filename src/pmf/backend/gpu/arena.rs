//! The [`Arena`]: the device buffers of one or many filters (density regions,
//! partials, scalars, moments, taps, item tables, the shared DEM) and the execution of
//! their [`Op`] lists, several filters per dispatch and all of them in one submission
//! with one read-back; and [`Transfers`], what that has cost in round trips.

use super::context::GpuContext;
use super::engine::{check_in_range, Capacities, EngineLimits, Op, Readback, Resource, Slot};
use super::error::GpuError;
use super::merge::{merge, Dispatch};
use super::params::{Bases, MomentPartial, BASES_BYTES, MAX_ITEMS, N_SCALARS};
use super::shaders::{Buffer, Shader, MAX_ITEM_BYTES};
use crate::error::Result;
use crate::pmf::backend::DeviceClass;
use crate::terrain::Dem;
use std::sync::Arc;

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

/// Bytes of one dispatch's item-table window: [`MAX_ITEMS`] of the largest items.
const WINDOW_BYTES: u64 = (MAX_ITEMS * MAX_ITEM_BYTES) as u64;

/// Refuses a batch of `capacity` filters (whose partials are `partial_stride` bytes
/// apart) that `ctx`'s device cannot hold: more filters than a dispatch's y count, an
/// item-table window beyond one uniform binding, or per-filter buffers beyond one
/// storage binding.
fn check_batch_fits(ctx: &GpuContext, capacity: usize, partial_stride: u64) -> Result<()> {
    let max_y = ctx.limits.max_compute_workgroups_per_dimension as usize;
    if capacity == 0 || capacity > max_y {
        return Err(GpuError::LimitExceeded {
            what: "filters in one batch (max_compute_workgroups_per_dimension; at least 1)".into(),
            needed: capacity as u64,
            limit: max_y as u64,
        }
        .into());
    }
    let max_uniform = ctx.limits.max_uniform_buffer_binding_size;
    if WINDOW_BYTES > max_uniform {
        return Err(GpuError::LimitExceeded {
            what: "bytes of an item table in one uniform binding (max_uniform_buffer_binding_size)"
                .into(),
            needed: WINDOW_BYTES,
            limit: max_uniform,
        }
        .into());
    }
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
    Ok(())
}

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
        let groups = target_groups.max(1);
        let partial_stride = (groups as u64 * MOMENT_BYTES).next_multiple_of(PARTIAL_ALIGN);
        check_batch_fits(&ctx, capacity, partial_stride)?;
        let item_align = (ctx.limits.min_uniform_buffer_offset_alignment as u64)
            .max(1)
            .next_power_of_two()
            .max(256);
        let cap = capacity as u64;
        let c = ctx.clone();
        c.scoped("allocating the vtrn buffers", move || {
            let items_bytes = 16 * item_align + WINDOW_BYTES;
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
    fn region(&self, m: usize, res: Resource) -> Result<(&wgpu::Buffer, u64, u64)> {
        let mem = self.member(m)?;
        let m = m as u64;
        Ok(match res {
            Resource::Slot(s) => {
                let (b, c) = mem.slots[s.index()];
                (&self.cells, b as u64 * 4, c as u64 * 4)
            }
            Resource::Dem => (&self.dem, 0, self.dem.size()),
            Resource::Partials => (&self.partials, m * self.partial_stride, self.partial_stride),
            Resource::Scalars => (&self.scalars, m * SCALAR_BYTES, SCALAR_BYTES),
            Resource::Moments => (&self.moments, m * MOMENT_BYTES, MOMENT_BYTES),
            Resource::Taps => {
                let t = TAPS_PER_FILTER as u64 * 4;
                (&self.taps, m * t, t)
            }
        })
    }

    /// The first `n` 32-bit words of filter `m`'s `res` (tests and `read_density`).
    pub fn read_words(&mut self, m: usize, res: Resource, n: usize) -> Result<Vec<u32>> {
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
        self.check_ops(work)?;
        let dispatches = merge(work);
        let (tables, offsets) = self.item_tables(work, &dispatches)?;
        self.prepare_bindings(&dispatches, &offsets)?;
        let rb_bytes = self.capacity() as u64 * READBACK_BYTES_PER_FILTER;
        let bytes = self.submit(&tables, &offsets, &dispatches, rb_bytes)?;
        self.transfers.submissions += 1;
        self.transfers.waits += 1;
        self.transfers.bytes_read += rb_bytes;
        self.transfers.dispatches += dispatches.len() as u64;
        Ok(self.unpack(work, &bytes))
    }

    /// Grows the partials to the largest first pass of `work`, then refuses any op
    /// beyond the workgroup limit or out of its filter's buffers ([`check_in_range`]).
    fn check_ops(&mut self, work: &[(usize, &[Op])]) -> Result<()> {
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
        Ok(())
    }

    /// The item tables of `dispatches`, packed into one byte vector (so that one
    /// `write_buffer` writes them all: each call stages its own copy, and one per
    /// dispatch costs ~1 ms a dispatch on lavapipe), and each dispatch's offset into
    /// it (a multiple of the uniform offset alignment).
    fn item_tables(
        &self,
        work: &[(usize, &[Op])],
        dispatches: &[Dispatch],
    ) -> Result<(Vec<u8>, Vec<u64>)> {
        let mut tables: Vec<u8> = Vec::new();
        let mut offsets = Vec::with_capacity(dispatches.len());
        for (_, items) in dispatches {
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
        Ok((tables, offsets))
    }

    /// Grows the item buffer to hold the tables at `offsets` and builds the bind
    /// groups `dispatches` still lack.
    fn prepare_bindings(&mut self, dispatches: &[Dispatch], offsets: &[u64]) -> Result<()> {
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
        for (sh, _) in dispatches {
            if self.bind_groups[sh.index()].is_none() {
                let bg = self.create_bind_group(*sh);
                self.bind_groups[sh.index()] = Some(bg);
                self.bind_groups_built += 1;
            }
        }
        Ok(())
    }

    /// One submission: writes the item `tables`, records `dispatches` in one compute
    /// pass, copies every filter's scalars and moments to the staging buffer, and
    /// returns its first `rb_bytes` bytes once the device is done.
    fn submit(
        &self,
        tables: &[u8],
        offsets: &[u64],
        dispatches: &[Dispatch],
        rb_bytes: u64,
    ) -> Result<Vec<u8>> {
        let ctx = self.ctx.clone();
        let cap = self.capacity() as u64;
        ctx.scoped("running the vtrn shaders", || {
            if !tables.is_empty() {
                ctx.queue.write_buffer(&self.items, 0, tables);
            }
            let mut enc = ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("vtrn.stage"),
                });
            self.record_dispatches(&mut enc, offsets, dispatches)?;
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
        })
    }

    /// Records `dispatches` in one compute pass of `enc`, each with its item table at
    /// `offsets[d]`: x is its largest item's workgroups, y its items (filters).
    fn record_dispatches(
        &self,
        enc: &mut wgpu::CommandEncoder,
        offsets: &[u64],
        dispatches: &[Dispatch],
    ) -> Result<()> {
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("vtrn.stage"),
            timestamp_writes: None,
        });
        for (d, (sh, items)) in dispatches.iter().enumerate() {
            let offset = u32::try_from(offsets[d]).map_err(|_| {
                GpuError::Misuse(format!("{} dispatches in one submission", dispatches.len()))
            })?;
            let groups = items.iter().map(|(_, o)| o.groups()).max().unwrap_or(1);
            let bg = self.bind_groups[sh.index()]
                .as_ref()
                .ok_or_else(|| GpuError::Misuse("a bind group is missing".into()))?;
            pass.set_pipeline(&self.ctx.pipelines[sh.index()]);
            pass.set_bind_group(0, bg, &[offset]);
            pass.dispatch_workgroups(groups, items.len() as u32, 1);
        }
        Ok(())
    }

    /// Each filter of `work`'s scalars and moments from the read-back `bytes` (all
    /// filters' scalars, then all their moments).
    fn unpack(&self, work: &[(usize, &[Op])], bytes: &[u8]) -> Vec<Readback> {
        let sc = SCALAR_BYTES as usize;
        let mo = MOMENT_BYTES as usize;
        let moments_at = self.capacity() * sc;
        work.iter()
            .map(|&(m, _)| {
                let mut scalars = [0.0f32; N_SCALARS];
                scalars.copy_from_slice(bytemuck::cast_slice(&bytes[m * sc..(m + 1) * sc]));
                let at = moments_at + m * mo;
                let moments: MomentPartial = bytemuck::pod_read_unaligned(&bytes[at..at + mo]);
                Readback { scalars, moments }
            })
            .collect()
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
