//! [`Backend`] for [`CpuBackend`]: setting the terrain and the density, the prediction
//! (checks, then the diffusion path for the method and kernel), the moments and the
//! re-grid; the update is in `update.rs`.

use super::diffusion::STENCIL_MAX_TAPS;
use super::state::{row_sums, CpuBackend};
use super::vectorised;
use crate::error::{Error, Result};
use crate::pmf::altimetry::LikelihoodTerms;
use crate::pmf::backend::{noise_in_cells, validate_density, MAX_DIRECT_CELLS};
use crate::pmf::backend::{Backend, DeviceClass, DiffusionMethod, Measurement, Moments};
use crate::pmf::backend::{UpdateOutcome, AUTO_SEPARABLE_MAX_RADIUS, BORDER_CELLS};
use crate::pmf::grid::Grid;
use crate::pmf::kernel;
use crate::terrain::Dem;
use nalgebra::DMatrix;
use rayon::prelude::*;
use std::sync::Arc;

impl Backend for CpuBackend {
    fn name(&self) -> String {
        format!("cpu (f64, {} threads)", rayon::current_num_threads())
    }

    fn kind(&self) -> DeviceClass {
        DeviceClass::Cpu
    }

    fn set_terrain(&mut self, dem: Arc<Dem>) -> Result<()> {
        self.dem = Some(dem);
        Ok(())
    }

    fn set_density(&mut self, grid: Grid, density: &[f64]) -> Result<()> {
        validate_density(&grid, density)?;
        self.grid = grid;
        self.density = DMatrix::from_column_slice(grid.nx, grid.ny, density);
        self.scratch = DMatrix::zeros(grid.nx, grid.ny);
        let s = self.total();
        if !(s > 0.0 && s.is_finite()) {
            return Err(Error::invalid("density", "total mass must be > 0"));
        }
        self.scale(1.0 / s);
        self.mass = 1.0;
        Ok(())
    }

    fn grid(&self) -> &Grid {
        &self.grid
    }
    fn update(&mut self, m: &Measurement) -> Result<UpdateOutcome> {
        self.log_domain_update(m)
    }

    fn set_likelihood(&mut self, terms: &LikelihoodTerms) -> Result<()> {
        self.terms = *terms;
        Ok(())
    }

    fn predict(
        &mut self,
        shift: [f64; 2],
        q: [[f64; 2]; 2],
        method: DiffusionMethod,
    ) -> Result<f64> {
        let c = noise_in_cells(&self.grid, shift, q)?;
        let diagonal = kernel::is_diagonal(c);
        let (sx, sy) = (c[0][0].sqrt(), c[1][1].sqrt());
        // Refuse before touching the state, so a failed call changes nothing.
        if method == DiffusionMethod::Separable && !diagonal {
            return Err(Error::invalid(
                "diffusion method `separable`",
                "the process noise is correlated in grid axes; use `fft` or `auto`",
            ));
        }
        if method == DiffusionMethod::Direct && self.grid.len() > MAX_DIRECT_CELLS {
            return Err(Error::invalid(
                "diffusion method `direct`",
                format!(
                    "the O(N²) oracle accepts at most {MAX_DIRECT_CELLS} cells, the grid has {}",
                    self.grid.len()
                ),
            ));
        }
        self.grid = self.grid.translated(shift);
        let before = self.mass;
        if c[0][0] == 0.0 && c[1][1] == 0.0 {
            return Ok(0.0); // zero noise: the translation alone, exactly
        }
        // Taps beyond the grid's extent never land on it (zero padding).
        let (mrx, mry) = (self.grid.nx - 1, self.grid.ny - 1);
        let separable = diagonal
            && kernel::radius(sx).min(mrx) <= AUTO_SEPARABLE_MAX_RADIUS
            && kernel::radius(sy).min(mry) <= AUTO_SEPARABLE_MAX_RADIUS;
        if method == DiffusionMethod::Separable || (method == DiffusionMethod::Auto && separable) {
            self.separable(
                &kernel::gaussian_1d_within(sx, mrx),
                &kernel::gaussian_1d_within(sy, mry),
            );
        } else if method == DiffusionMethod::Direct {
            self.direct(&kernel::gaussian_2d_within(c, mrx, mry));
        } else {
            let k = kernel::gaussian_2d_within(c, mrx, mry);
            if method == DiffusionMethod::Auto && k.taps.len() <= STENCIL_MAX_TAPS {
                self.stencil(&k);
            } else {
                self.fft(&k);
            }
        }
        let after = self.total();
        if !(after > 0.0 && after.is_finite()) {
            return Err(Error::Numerical {
                stage: "predict".into(),
                why: "all probability mass left the grid".into(),
            });
        }
        self.mass = after;
        self.keep_in_range();
        Ok(((before - after) / before).max(0.0))
    }

    fn estimate(&mut self) -> Result<Moments> {
        let g = self.grid;
        let d = self.density.as_slice();
        let rows: Vec<RowSums> = d
            .par_chunks(g.nx)
            .enumerate()
            .map(|(j, row)| RowSums::of_row(&g, j, row))
            .collect();
        let mut s = MomentSums::default();
        // The most probable cell (i, j): the first, in row order, of the largest value.
        let (mut best, mut best_i, mut best_j) = (f64::NEG_INFINITY, 0usize, 0usize);
        for (j, a) in rows.iter().enumerate() {
            s.add(&a.sums);
            if a.max > best {
                best = a.max;
                (best_i, best_j) = (a.argmax, j);
            }
        }
        let m = s.s0;
        if !(m > 0.0 && m.is_finite()) {
            return Err(Error::Numerical {
                stage: "estimate".into(),
                why: format!("density mass is {m}"),
            });
        }
        let (mu, mv) = (s.su / m, s.sv / m);
        let c = [
            [s.suu / m - mu * mu, s.suv / m - mu * mv],
            [s.suv / m - mu * mv, s.svv / m - mv * mv],
        ];
        Ok(Moments {
            mean: g.offset_to_map(mu, mv),
            cov: g.cov_to_map(c),
            mode: g.cell_to_map(best_i, best_j),
            border_mass: s.border / m,
            mass: m,
        })
    }

    fn regrid(&mut self, grid: Grid) -> Result<()> {
        let out = super::regrid::resample(&self.grid, self.density.as_slice(), &grid);
        let total: f64 = row_sums(&out, grid.nx).iter().sum();
        if !(total > 0.0 && total.is_finite()) {
            return Err(Error::Numerical {
                stage: "regrid".into(),
                why: "the new grid does not overlap the density's support".into(),
            });
        }
        self.set_density(grid, &out)
    }

    fn read_density(&mut self) -> Result<Vec<f64>> {
        let m = self.mass;
        Ok(self.density.as_slice().iter().map(|v| v / m).collect())
    }
}

/// Sums of the density over cells for its moments: `Σp`, `Σp·u`, `Σp·v`, `Σp·u²`,
/// `Σp·u·v`, `Σp·v²` with `(u, v)` the cell's offset from the grid centre (m, grid
/// axes), and `Σp` over the border rings ([`BORDER_CELLS`] wide).
#[derive(Default)]
struct MomentSums {
    s0: f64,
    su: f64,
    sv: f64,
    suu: f64,
    suv: f64,
    svv: f64,
    border: f64,
}

impl MomentSums {
    fn add(&mut self, o: &MomentSums) {
        self.s0 += o.s0;
        self.su += o.su;
        self.sv += o.sv;
        self.suu += o.suu;
        self.suv += o.suv;
        self.svv += o.svv;
        self.border += o.border;
    }
}

/// One grid row's [`MomentSums`] and its largest cell.
struct RowSums {
    sums: MomentSums,
    /// The row's largest value.
    max: f64,
    /// The first cell of the row holding it.
    argmax: usize,
}

impl RowSums {
    /// The sums of row `j` (`row`, its cells) of grid `g`.
    fn of_row(g: &Grid, j: usize, row: &[f64]) -> RowSums {
        let (nx, ny) = (g.nx, g.ny);
        // The row's offset v is constant: Σp·v = v·Σp and so on, so three lane
        // sums (Σp, Σp·u, Σp·u²) give the five moments of the row.
        let (_, v) = g.offset(0, j);
        let edge_row = j < BORDER_CELLS || j + BORDER_CELLS >= ny;
        let [s0, su, suu] = vectorised::row_moments(row, ((nx - 1) / 2) as f64, g.dx);
        let border = if edge_row || nx <= 2 * BORDER_CELLS {
            s0
        } else {
            vectorised::sum(&row[..BORDER_CELLS]) + vectorised::sum(&row[nx - BORDER_CELLS..])
        };
        // The first cell holding the row's largest value (densities are ≥ 0).
        let mx = vectorised::max(row);
        let arg = row.iter().position(|&p| p == mx).unwrap_or(0);
        RowSums {
            sums: MomentSums {
                s0,
                su,
                sv: v * s0,
                suu,
                suv: v * su,
                svv: v * v * s0,
                border,
            },
            max: mx,
            argmax: arg,
        }
    }
}
