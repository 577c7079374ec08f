//! The CPU backend's state ([`CpuBackend`]: the grid, the unnormalised density and its
//! carried mass, a scratch buffer, the terrain, the FFT planner) and the helpers every
//! stage uses on it: totals in row order, rescaling, keeping the carried mass in range.

use super::vectorised;
use crate::pmf::grid::{dem_affine, Grid};
use crate::terrain::Dem;
use nalgebra::DMatrix;
use rayon::prelude::*;
use rustfft::FftPlannerScalar as FftPlanner;
use std::sync::Arc;

/// The carried mass is renormalised to 1 when it leaves this range: many decades from
/// f64's under- and overflow (1e∓308), so the extra pass is rarely taken.
const MASS_RANGE: std::ops::RangeInclusive<f64> = 1e-30..=1e30;

/// The f64 CPU backend (see the module docs).
pub struct CpuBackend {
    pub(super) grid: Grid,
    pub(super) density: DMatrix<f64>,
    pub(super) scratch: DMatrix<f64>,
    pub(super) dem: Option<Arc<Dem>>,
    pub(super) planner: FftPlanner<f64>,
    /// Total of `density`: the density is kept unnormalised between stages and this
    /// factor carried instead (saves a full pass per stage); renormalised when it
    /// drifts far from 1.
    pub(super) mass: f64,
    /// The stencil's zero-padded copy of the density, kept between predictions
    /// (`padded_width` × rows; its padding stays zero, only the interior is rewritten),
    /// so that a Monte Carlo's many small stencil steps do not allocate and zero it each
    /// time. Empty until the first stencil prediction.
    pub(super) padded: Vec<f64>,
    pub(super) padded_width: usize,
    /// The offset plane and outlier component of the updates (default: none).
    pub(super) terms: crate::pmf::altimetry::LikelihoodTerms,
}

impl Default for CpuBackend {
    fn default() -> Self {
        Self::new()
    }
}

impl CpuBackend {
    /// An empty backend; call [`Backend::set_terrain`](crate::pmf::Backend::set_terrain)
    /// and [`Backend::set_density`](crate::pmf::Backend::set_density).
    pub fn new() -> Self {
        let grid = Grid::new(3, 3, 1.0, 1.0, [0.0, 0.0], 0.0).expect("valid 3×3 grid");
        CpuBackend {
            grid,
            density: DMatrix::from_element(3, 3, 1.0 / 9.0),
            scratch: DMatrix::zeros(3, 3),
            dem: None,
            planner: FftPlanner::new(),
            mass: 1.0,
            padded: Vec::new(),
            padded_width: 0,
            terms: Default::default(),
        }
    }

    pub(super) fn nx(&self) -> usize {
        self.grid.nx
    }

    /// Per-cell affine map into DEM grid coordinates: (col, row) of cell (i, j) is
    /// `(c0 + i·ci + j·cj, r0 + i·ri + j·rj)`.
    pub(super) fn dem_affine(&self, dem: &Dem) -> [f64; 6] {
        dem_affine(&self.grid, dem)
    }

    /// Sum of the density (deterministic order).
    pub(super) fn total(&self) -> f64 {
        row_sums(self.density.as_slice(), self.nx()).iter().sum()
    }

    pub(super) fn scale(&mut self, f: f64) {
        let nx = self.nx();
        self.density
            .as_mut_slice()
            .par_chunks_mut(nx)
            .for_each(|row| row.iter_mut().for_each(|v| *v *= f));
    }

    /// Rescales the density to total 1 when its carried mass has drifted out of
    /// [`MASS_RANGE`].
    pub(super) fn keep_in_range(&mut self) {
        if !MASS_RANGE.contains(&self.mass) {
            let m = self.mass;
            let nx = self.nx();
            self.density
                .as_mut_slice()
                .par_chunks_mut(nx)
                .for_each(|row| row.iter_mut().for_each(|v| *v /= m));
            self.mass = 1.0;
        }
    }
}

/// Per-row sums of a row-major buffer of row length `nx`, in row order.
pub(super) fn row_sums(v: &[f64], nx: usize) -> Vec<f64> {
    v.par_chunks(nx).map(vectorised::sum).collect()
}
