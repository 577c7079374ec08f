//! Many filters on one GPU, stepped together: each stage is one dispatch for all of
//! them (for up to [`MAX_ITEMS`](super::params::MAX_ITEMS) = 512; a larger batch takes
//! one dispatch per 512), each step one submission and one read-back for all of them.
//!
//! A [`GpuBatch`] holds the buffers of up to `capacity` independent filters in one
//! [`Arena`] (grids of different sizes, centres, rotations and noise; one DEM). Each
//! filter is an ordinary [`Backend`](crate::pmf::Backend) ([`BatchedGpuBackend`] = a
//! [`ShaderBackend`] over a [`BatchEngine`]), driven by its own thread exactly as a
//! filter alone would be: the filter driver, its re-grid decisions and its error
//! handling are those of a filter alone.
//!
//! # How the filters meet (a rendezvous per round)
//!
//! A filter's [`Engine::run`] does not submit: it posts its op list and waits. When
//! every filter of the batch has posted one (the round is full), the thread that posted
//! last runs all of them as one [`Arena::run`] — one dispatch per stage for every
//! filter at that stage, one submission, one read-back — and wakes the others with
//! their results. Filters need not be at the same step or stage: one may be
//! re-gridding while the others update; the merge in [`Arena::run`] gives each its own
//! dispatches where they differ. A filter joins when its backend is made and leaves
//! when it is dropped (a leaving filter may complete the round the others wait on), so
//! runs that finish early, or start late, are handled.
//!
//! A filter whose thread is busy elsewhere, or blocked on something else while it
//! holds its backend, would hold up the others; a posted filter therefore waits at
//! most [`GpuBatch::round_wait`] ([`DEFAULT_ROUND_WAIT`]) before running the round
//! with the filters that have posted, so a straggler costs one wait and an extra
//! submission, never a hang. For the most sharing, a thread should make its batched
//! backend just before stepping it and drop it right after (a Monte Carlo run does).
//! Writes (densities, taps) and read-backs of whole buffers (`read_density`) go
//! straight to the arena and never wait for a round.
//!
//! # Determinism
//!
//! A filter's results do not depend on which others share its dispatches: each op
//! carries its own workgroup count (the batch's per-filter target), and every
//! reduction runs over that filter's cells only. A filter in a batch equals, bit for
//! bit, the same filter alone on a [`WgpuEngine`](super::WgpuEngine) with the same
//! target (`WgpuEngine::with_target_groups`), which the tests check.

use super::arena::{Arena, Transfers};
use super::context::GpuContext;
use super::engine::{Engine, EngineLimits, Op, Readback, Resource, Slot};
use super::error::GpuError;
use super::shader_backend::ShaderBackend;
use crate::error::{Error, Result};
use crate::pmf::backend::DeviceClass;
use crate::terrain::Dem;
use std::collections::HashMap;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

/// Per-filter workgroup target of a batch on a software adapter: lavapipe pays ~7 µs
/// per workgroup, so a batch of 64 filters fills a dispatch with the
/// [`SOFTWARE_TARGET_GROUPS`](super::workgroups::SOFTWARE_TARGET_GROUPS) a single
/// filter gets (a 201² grid then has about 40 cells per invocation, well within the
/// parity tolerances).
pub const SOFTWARE_BATCH_GROUPS: u32 = 4;
/// Per-filter workgroup target of a batch on a hardware GPU: a 201² grid gets one
/// invocation per 2.5 cells, and a dispatch of 512 such filters (its most,
/// [`MAX_ITEMS`](super::params::MAX_ITEMS)) 32 768 workgroups, several waves of a
/// large GPU; a single 1024² filter alone would get 4096 (see
/// [`HARDWARE_TARGET_GROUPS`](super::workgroups::HARDWARE_TARGET_GROUPS)).
pub const HARDWARE_BATCH_GROUPS: u32 = 64;

/// How long a filter that posted waits for the others before running the round with
/// those that have posted ([`GpuBatch::set_round_wait`]). A round that is not full is
/// as correct as a full one (every filter's arithmetic is its own); it only costs an
/// extra submission. The wait keeps a filter whose thread is busy elsewhere (or
/// blocked on something else while it holds its backend) from stalling the others:
/// it misses rounds instead. Far longer than the host work between two rounds
/// (microseconds), of the order of a lavapipe round (tens of milliseconds).
pub const DEFAULT_ROUND_WAIT: std::time::Duration = std::time::Duration::from_millis(50);

/// A backend of one filter in a [`GpuBatch`].
pub type BatchedGpuBackend = ShaderBackend<BatchEngine>;

/// The shared state of a batch (see the module docs).
pub struct GpuBatch {
    state: Mutex<State>,
    round_done: Condvar,
}

struct State {
    arena: Arena,
    /// Filters that joined and have not left.
    live: usize,
    /// Op lists posted for the next round.
    pending: Vec<(usize, Vec<Op>)>,
    /// Results of the last rounds not yet collected, by filter.
    done: HashMap<usize, std::result::Result<Readback, GpuError>>,
    rounds: u64,
    /// Rounds run before every live filter had posted (after [`GpuBatch::round_wait`]).
    partial_rounds: u64,
    round_wait: std::time::Duration,
}

impl State {
    /// Runs the round when every live filter has posted.
    fn maybe_run(&mut self) -> bool {
        if self.pending.is_empty() || self.pending.len() < self.live {
            return false;
        }
        self.run_round();
        true
    }

    /// Runs the posted op lists as one round, full or not.
    fn run_round(&mut self) {
        if self.pending.is_empty() {
            return;
        }
        let pending = std::mem::take(&mut self.pending);
        let work: Vec<(usize, &[Op])> = pending.iter().map(|(m, o)| (*m, o.as_slice())).collect();
        match self.arena.run(&work) {
            Ok(rbs) => {
                for ((m, _), rb) in pending.iter().zip(rbs) {
                    self.done.insert(*m, Ok(rb));
                }
            }
            Err(e) => {
                // Every filter of the round gets the error (as a GPU error: the
                // crate's error is not Clone).
                let g = match e {
                    Error::Gpu(g) => g,
                    other => GpuError::Misuse(other.to_string()),
                };
                for (m, _) in &pending {
                    self.done.insert(*m, Err(g.clone()));
                }
            }
        }
        self.rounds += 1;
        if pending.len() < self.live {
            self.partial_rounds += 1;
        }
    }
}

impl GpuBatch {
    /// A batch of at most `capacity` filters on `ctx`'s device whose ops aim at
    /// `groups_per_filter` workgroups each ([`GpuBatch::groups_per_filter`] is the
    /// usual choice).
    pub fn new(ctx: Arc<GpuContext>, capacity: usize, groups_per_filter: u32) -> Result<Arc<Self>> {
        let arena = Arena::new(ctx, capacity, groups_per_filter)?;
        Ok(Arc::new(GpuBatch {
            state: Mutex::new(State {
                arena,
                live: 0,
                pending: Vec::new(),
                done: HashMap::new(),
                rounds: 0,
                partial_rounds: 0,
                round_wait: DEFAULT_ROUND_WAIT,
            }),
            round_done: Condvar::new(),
        }))
    }

    /// The per-filter workgroup target of a batch on `ctx`'s device:
    /// [`SOFTWARE_BATCH_GROUPS`] or [`HARDWARE_BATCH_GROUPS`] (`VTRN_GPU_GROUPS`
    /// overrides it, as for a single filter). It does not depend on the batch's size,
    /// so neither do a filter's results.
    pub fn groups_per_filter(ctx: &GpuContext) -> u32 {
        if std::env::var("VTRN_GPU_GROUPS").is_ok() {
            return ctx.engine_limits().target_groups;
        }
        match ctx.device_class() {
            DeviceClass::HardwareGpu => HARDWARE_BATCH_GROUPS,
            _ => SOFTWARE_BATCH_GROUPS,
        }
    }

    fn lock(&self) -> Result<MutexGuard<'_, State>> {
        self.state
            .lock()
            .map_err(|_| GpuError::Poisoned { lock: "GPU batch" }.into())
    }

    /// A new filter of the batch (it holds a uniform 3 × 3 density until
    /// `set_density`), or an error when `capacity` filters are live.
    pub fn backend(self: &Arc<Self>) -> Result<BatchedGpuBackend> {
        let (member, limits, kind, name) = {
            let mut st = self.lock()?;
            let m = st.arena.add_member()?;
            st.live += 1;
            let a = &st.arena;
            let name = format!("{}, batch of {}", a.name(), a.capacity());
            (m, a.limits(), a.kind(), name)
        };
        ShaderBackend::with_engine(BatchEngine {
            batch: self.clone(),
            member,
            limits,
            kind,
            name,
        })
    }

    /// The round trips and dispatches of the whole batch so far.
    pub fn transfers(&self) -> Result<Transfers> {
        Ok(self.lock()?.arena.transfers())
    }

    /// Rounds run so far (each one submission and one read-back).
    pub fn rounds(&self) -> Result<u64> {
        Ok(self.lock()?.rounds)
    }

    /// Rounds run before every live filter had posted (see [`DEFAULT_ROUND_WAIT`]).
    pub fn partial_rounds(&self) -> Result<u64> {
        Ok(self.lock()?.partial_rounds)
    }

    /// How long a posted filter waits for the others ([`DEFAULT_ROUND_WAIT`]).
    pub fn round_wait(&self) -> Result<std::time::Duration> {
        Ok(self.lock()?.round_wait)
    }

    /// Sets the wait of [`GpuBatch::round_wait`] (at least 1 µs).
    pub fn set_round_wait(&self, wait: std::time::Duration) -> Result<()> {
        self.lock()?.round_wait = wait.max(std::time::Duration::from_micros(1));
        Ok(())
    }

    /// Filters that can join at most.
    pub fn capacity(&self) -> usize {
        self.lock().map_or(0, |s| s.arena.capacity())
    }
}

/// One filter's [`Engine`] in a [`GpuBatch`].
pub struct BatchEngine {
    batch: Arc<GpuBatch>,
    member: usize,
    /// The arena's limits, kind and name, fixed when the batch is made (the host
    /// logic asks for the limits once per op; reading them here takes no lock).
    limits: EngineLimits,
    kind: DeviceClass,
    name: String,
}

impl BatchEngine {
    fn with_arena<T>(&self, f: impl FnOnce(&mut Arena, usize) -> Result<T>) -> Result<T> {
        let mut st = self.batch.lock()?;
        f(&mut st.arena, self.member)
    }
}

impl Engine for BatchEngine {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn kind(&self) -> DeviceClass {
        self.kind
    }

    fn limits(&self) -> EngineLimits {
        self.limits
    }

    fn ensure_slot(&mut self, slot: Slot, cells: usize) -> Result<()> {
        self.with_arena(|a, m| a.ensure_slot(m, slot, cells))
    }

    fn write_slot(&mut self, slot: Slot, data: &[f32]) -> Result<()> {
        self.with_arena(|a, m| a.write_slot(m, slot, data))
    }

    fn set_dem(&mut self, dem: &Arc<Dem>) -> Result<f64> {
        self.with_arena(|a, m| a.set_dem(m, dem))
    }

    fn write_taps(&mut self, taps: &[f32]) -> Result<()> {
        self.with_arena(|a, m| a.write_taps(m, taps))
    }

    fn read_words(&mut self, res: Resource, n: usize) -> Result<Vec<u32>> {
        self.with_arena(|a, m| a.read_words(m, res, n))
    }

    /// Posts `ops` for the next round and waits for its result (see the module docs):
    /// the round runs when every live filter has posted, or when this filter has
    /// waited [`GpuBatch::round_wait`] without one running.
    fn run(&mut self, ops: &[Op]) -> Result<Readback> {
        let me = self.member;
        let mut st = self.batch.lock()?;
        if st.pending.iter().any(|(m, _)| *m == me) {
            return Err(GpuError::Misuse(format!("filter {me} posted twice in one round")).into());
        }
        st.pending.push((me, ops.to_vec()));
        if st.maybe_run() {
            self.batch.round_done.notify_all();
        }
        loop {
            if let Some(r) = st.done.remove(&me) {
                return r.map_err(Error::from);
            }
            let wait = st.round_wait;
            let (g, timeout) = self
                .batch
                .round_done
                .wait_timeout(st, wait)
                .map_err(|_| GpuError::Poisoned { lock: "GPU batch" })?;
            st = g;
            if timeout.timed_out() && st.pending.iter().any(|(m, _)| *m == me) {
                st.run_round();
                self.batch.round_done.notify_all();
            }
        }
    }
}

impl Drop for BatchEngine {
    /// Leaves the batch; completes the round the others wait on if this filter was
    /// the last to post.
    fn drop(&mut self) {
        if let Ok(mut st) = self.batch.state.lock() {
            st.live -= 1;
            st.arena.remove_member(self.member);
            st.done.remove(&self.member);
            if st.maybe_run() {
                self.batch.round_done.notify_all();
            }
        }
    }
}
