//! The memory bound of a filter step on the CPU backend: the bytes each stage moves,
//! divided by the bandwidth [`super::bandwidth`] measured, and the measured time's
//! ratio to it.
//!
//! # How the bytes are counted
//!
//! Per pass over the density (N cells of 8 bytes), the bytes read plus the bytes
//! written of the buffers that do not stay in cache: the density and the scratch
//! buffer, each touched once per pass (the separable predict's ring of x-filtered rows,
//! the stencil's rows of taps and the update's DEM posts, ~1/36 of the density at 5 m
//! cells on 30 m posts, stay in cache and are not counted), without the write-allocate
//! reads, as the probe counts its own. The CPU backend's passes:
//!
//! | stage | passes | bytes per cell |
//! |---|---|---:|
//! | update | weights `w = p·exp(ℓ)` (read density, write scratch; swapped in) | 16 |
//! | predict, separable | x then y taps, fused per band (read density, write scratch); the mass (read) | 24 |
//! | predict, correlated stencil | zero-padded copy (read, write); stencil (read padded, write scratch); the mass (read) | 40 |
//! | estimate | five moments, MAP and border mass (read) | 8 |
//! | re-grid | bilinear resample (read old, write new); the mass (read); set as the density (read, write) and the scratch zeroed (write) | 48 |
//!
//! A pass that reads and writes is bounded by the probe's copy/scale bandwidth, a
//! read-only pass by its read bandwidth. Grids whose two buffers fit in the last-level
//! cache (16·N bytes below it) can run faster than this DRAM bound (ratio below 1).

use super::bandwidth::Bandwidth;
use serde::Serialize;

/// Bytes of one density cell.
const CELL: f64 = 8.0;

/// One stage's traffic per cell: bytes in read–write passes and in read-only passes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Traffic {
    pub read_write_bytes_per_cell: f64,
    pub read_only_bytes_per_cell: f64,
}

impl Traffic {
    const fn new(read_write_cells: f64, read_only_cells: f64) -> Traffic {
        Traffic {
            read_write_bytes_per_cell: read_write_cells * CELL,
            read_only_bytes_per_cell: read_only_cells * CELL,
        }
    }
    /// Bytes per cell.
    pub fn bytes_per_cell(&self) -> f64 {
        self.read_write_bytes_per_cell + self.read_only_bytes_per_cell
    }
    /// The time this traffic takes over `cells` cells at bandwidth `bw` (ms).
    pub fn bound_ms(&self, cells: f64, bw: &Bandwidth) -> f64 {
        let s = cells * self.read_write_bytes_per_cell / (bw.read_write_gbs() * 1e9)
            + cells * self.read_only_bytes_per_cell / (bw.read_gbs * 1e9);
        s * 1e3
    }
}

/// The update's weights pass.
pub const UPDATE: Traffic = Traffic::new(2.0, 0.0);
/// The separable predict (the fused x–y pass and the mass).
pub const PREDICT_SEPARABLE: Traffic = Traffic::new(2.0, 1.0);
/// The correlated-kernel stencil predict (padded copy, stencil, mass).
pub const PREDICT_STENCIL: Traffic = Traffic::new(4.0, 1.0);
/// The estimate's moments pass.
pub const ESTIMATE: Traffic = Traffic::new(0.0, 1.0);
/// One re-grid (resample, mass, set density, zeroed scratch).
pub const REGRID: Traffic = Traffic::new(4.0, 1.0).with_write_only(1.0);

impl Traffic {
    /// Adds `cells` cells of writes only (a zero fill), counted as read–write traffic
    /// (the probe has no write-only kernel; a fill streams at about the copy rate).
    const fn with_write_only(mut self, cells: f64) -> Traffic {
        self.read_write_bytes_per_cell += cells * CELL;
        self
    }
}

/// One stage's measured time beside its bound.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct StageBound {
    /// Measured (ms).
    pub ms: f64,
    /// Bytes moved (MB, 10⁶ bytes).
    pub mbytes: f64,
    /// The memory bound (ms).
    pub bound_ms: f64,
    /// `ms / bound_ms`; `None` where nothing is moved (a stage that did not run).
    pub ratio: Option<f64>,
}

/// `ms / bound_ms`, `None` for a zero bound.
fn ratio(ms: f64, bound_ms: f64) -> Option<f64> {
    (bound_ms > 0.0).then(|| ms / bound_ms)
}

impl StageBound {
    /// A stage of traffic `t` over `cells` cells that took `ms`.
    pub fn of(t: &Traffic, cells: f64, ms: f64, bw: &Bandwidth) -> StageBound {
        let bound_ms = t.bound_ms(cells, bw);
        StageBound {
            ms,
            mbytes: cells * t.bytes_per_cell() / 1e6,
            bound_ms,
            ratio: ratio(ms, bound_ms),
        }
    }

    /// The sum of stages (the ratio recomputed).
    pub fn total(parts: &[StageBound]) -> StageBound {
        let ms: f64 = parts.iter().map(|p| p.ms).sum();
        let bound_ms: f64 = parts.iter().map(|p| p.bound_ms).sum();
        StageBound {
            ms,
            mbytes: parts.iter().map(|p| p.mbytes).sum(),
            bound_ms,
            ratio: ratio(ms, bound_ms),
        }
    }

    /// The same traffic and bound with another measured time.
    pub fn with_ms(&self, ms: f64) -> StageBound {
        StageBound {
            ms,
            ratio: ratio(ms, self.bound_ms),
            ..*self
        }
    }
}

/// The benchmark step's stages ([`super::step`]) beside their bounds.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct BenchBounds {
    pub update: StageBound,
    pub predict: StageBound,
    pub estimate: StageBound,
    /// The three stages called one by one.
    pub step: StageBound,
    /// The same stages as one `Backend::run_step` (the same traffic).
    pub fused: StageBound,
}

/// The bounds of the benchmark step (separable predict) on `cells` cells.
pub fn of_bench(t: &super::StepTimes, cells: f64, bw: &Bandwidth) -> BenchBounds {
    let update = StageBound::of(&UPDATE, cells, t.update, bw);
    let predict = StageBound::of(&PREDICT_SEPARABLE, cells, t.predict, bw);
    let estimate = StageBound::of(&ESTIMATE, cells, t.estimate, bw);
    let step = StageBound::total(&[update, predict, estimate]).with_ms(t.step);
    BenchBounds {
        update,
        predict,
        estimate,
        step,
        fused: step.with_ms(t.fused),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bw() -> Bandwidth {
        Bandwidth {
            threads: 2,
            llc_bytes: None,
            array_bytes: 0,
            copy_gbs: 16.0,
            scale_gbs: 20.0,
            read_gbs: 10.0,
        }
    }

    #[test]
    fn the_bound_divides_each_kind_of_traffic_by_its_bandwidth() {
        // 1e6 cells: predict 16 MB at 20 GB/s (0.8 ms) + 8 MB at 10 GB/s (0.8 ms).
        let b = StageBound::of(&PREDICT_SEPARABLE, 1e6, 3.2, &bw());
        assert!((b.bound_ms - 1.6).abs() < 1e-12, "{b:?}");
        assert!((b.ratio.unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(StageBound::of(&REGRID, 0.0, 1.0, &bw()).ratio, None);
        assert!((b.mbytes - 24.0).abs() < 1e-12);
        assert_eq!(REGRID.bytes_per_cell(), 48.0);
        assert_eq!(UPDATE.bytes_per_cell() + ESTIMATE.bytes_per_cell(), 24.0);
        let t = StageBound::total(&[b, StageBound::of(&ESTIMATE, 1e6, 0.8, &bw())]);
        assert!((t.bound_ms - 2.4).abs() < 1e-12 && (t.ratio.unwrap() - 4.0 / 2.4).abs() < 1e-12);
    }
}
