//! The CPU reference backend: f64 on nalgebra storage, rayon over grid rows.
//!
//! The density is a `DMatrix<f64>` of shape `nx × ny` (column j = grid row j, so the
//! flat index is `k = j·nx + i` as in [`Grid`]). Every reduction is computed per row in
//! parallel and the per-row partial results are then combined **sequentially in row
//! order**, so results are bit-identical whatever the number of threads.

use super::{Backend, DiffusionMethod, Measurement, Moments, UpdateOutcome};
use super::{BORDER_CELLS, MAX_DIRECT_CELLS, MAX_SEPARABLE_RADIUS};
use crate::error::{Error, Result};
use crate::pmf::grid::Grid;
use crate::pmf::kernel::{self, Kernel2d};
use crate::terrain::Dem;
use nalgebra::DMatrix;
use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::FftPlanner;
use std::sync::Arc;

/// The f64 CPU backend (see the module docs).
pub struct CpuBackend {
    grid: Grid,
    density: DMatrix<f64>,
    scratch: DMatrix<f64>,
    dem: Option<Arc<Dem>>,
    planner: FftPlanner<f64>,
}

impl Default for CpuBackend {
    fn default() -> Self {
        Self::new()
    }
}

impl CpuBackend {
    /// An empty backend; call [`Backend::set_terrain`] and [`Backend::set_density`].
    pub fn new() -> Self {
        let grid = Grid::new(3, 3, 1.0, 1.0, [0.0, 0.0], 0.0).expect("valid 3×3 grid");
        CpuBackend {
            grid,
            density: DMatrix::from_element(3, 3, 1.0 / 9.0),
            scratch: DMatrix::zeros(3, 3),
            dem: None,
            planner: FftPlanner::new(),
        }
    }

    fn nx(&self) -> usize {
        self.grid.nx
    }

    /// Per-cell affine map into DEM grid coordinates: (col, row) of cell (i, j) is
    /// `(c0 + i·ci + j·cj, r0 + i·ri + j·rj)`.
    fn dem_affine(&self, dem: &Dem) -> [f64; 6] {
        dem_affine(&self.grid, dem)
    }

    /// Sum of the density (deterministic order).
    fn total(&self) -> f64 {
        row_sums(self.density.as_slice(), self.nx()).iter().sum()
    }

    fn scale(&mut self, f: f64) {
        let nx = self.nx();
        self.density
            .as_mut_slice()
            .par_chunks_mut(nx)
            .for_each(|row| row.iter_mut().for_each(|v| *v *= f));
    }

    fn separable(&mut self, kx: &[f64], ky: &[f64]) {
        let (nx, ny) = (self.grid.nx, self.grid.ny);
        let (rx, ry) = (kx.len() / 2, ky.len() / 2);
        // Pass 1 along grid x: density → scratch.
        {
            let src = self.density.as_slice();
            self.scratch
                .as_mut_slice()
                .par_chunks_mut(nx)
                .enumerate()
                .for_each(|(j, out)| {
                    let row = &src[j * nx..(j + 1) * nx];
                    for (i, o) in out.iter_mut().enumerate() {
                        let lo = i.saturating_sub(rx);
                        let hi = (i + rx).min(nx - 1);
                        let mut acc = 0.0;
                        for s in lo..=hi {
                            acc += kx[s + rx - i] * row[s];
                        }
                        *o = acc;
                    }
                });
        }
        // Pass 2 along grid y: scratch → density, one output row at a time (axpy).
        {
            let src = self.scratch.as_slice();
            self.density
                .as_mut_slice()
                .par_chunks_mut(nx)
                .enumerate()
                .for_each(|(j, out)| {
                    out.iter_mut().for_each(|v| *v = 0.0);
                    let lo = j.saturating_sub(ry);
                    let hi = (j + ry).min(ny - 1);
                    for s in lo..=hi {
                        let w = ky[s + ry - j];
                        let row = &src[s * nx..(s + 1) * nx];
                        for (o, &v) in out.iter_mut().zip(row) {
                            *o += w * v;
                        }
                    }
                });
        }
    }

    fn fft(&mut self, k: &Kernel2d) {
        let (nx, ny) = (self.grid.nx, self.grid.ny);
        let (mx, my) = (nx + k.rx, ny + k.ry);
        let mut a = vec![Complex::new(0.0, 0.0); mx * my];
        let mut b = vec![Complex::new(0.0, 0.0); mx * my];
        let d = self.density.as_slice();
        for j in 0..ny {
            for i in 0..nx {
                a[j * mx + i].re = d[j * nx + i];
            }
        }
        for dj in -(k.ry as i64)..=k.ry as i64 {
            for di in -(k.rx as i64)..=k.rx as i64 {
                let i = di.rem_euclid(mx as i64) as usize;
                let j = dj.rem_euclid(my as i64) as usize;
                b[j * mx + i].re = k.at(di, dj);
            }
        }
        fft2d(&mut self.planner, &mut a, mx, my, false);
        fft2d(&mut self.planner, &mut b, mx, my, false);
        a.iter_mut().zip(&b).for_each(|(x, y)| *x *= y);
        fft2d(&mut self.planner, &mut a, mx, my, true);
        let norm = 1.0 / (mx * my) as f64;
        let out = self.density.as_mut_slice();
        for j in 0..ny {
            for i in 0..nx {
                // Round-off can leave tiny negatives where the density is ~0.
                out[j * nx + i] = (a[j * mx + i].re * norm).max(0.0);
            }
        }
    }

    fn direct(&mut self, k: &Kernel2d) -> Result<()> {
        let (nx, ny) = (self.grid.nx, self.grid.ny);
        if nx * ny > MAX_DIRECT_CELLS {
            return Err(Error::invalid(
                "diffusion method `direct`",
                format!(
                    "the O(N²) oracle accepts at most {MAX_DIRECT_CELLS} cells, the grid has {}",
                    nx * ny
                ),
            ));
        }
        let src = self.density.as_slice();
        // The literal double sum over every (target, source) pair of eq. 11.
        self.scratch
            .as_mut_slice()
            .par_chunks_mut(nx)
            .enumerate()
            .for_each(|(j, out)| {
                for (i, o) in out.iter_mut().enumerate() {
                    let mut acc = 0.0;
                    for l in 0..ny {
                        for m in 0..nx {
                            acc += k.at(i as i64 - m as i64, j as i64 - l as i64) * src[l * nx + m];
                        }
                    }
                    *o = acc;
                }
            });
        std::mem::swap(&mut self.density, &mut self.scratch);
        Ok(())
    }
}

/// Per-cell affine map of `grid` into `dem` grid coordinates (see
/// [`CpuBackend::dem_affine`]): `[c0, ci, cj, r0, ri, rj]`.
pub fn dem_affine(grid: &Grid, dem: &Dem) -> [f64; 6] {
    let mg = dem.map_grid();
    let (ex, ey) = grid.axes();
    let p00 = grid.cell_to_map(0, 0);
    [
        (p00[0] - mg.x0) / mg.dx,
        ex[0] * grid.dx / mg.dx,
        ey[0] * grid.dy / mg.dx,
        (mg.y0 - p00[1]) / mg.dy,
        -ex[1] * grid.dx / mg.dy,
        -ey[1] * grid.dy / mg.dy,
    ]
}

/// Per-row sums of a row-major buffer of row length `nx`, in row order.
fn row_sums(v: &[f64], nx: usize) -> Vec<f64> {
    v.par_chunks(nx).map(|r| r.iter().sum::<f64>()).collect()
}

/// In-place 2-D FFT of a row-major `w × h` complex buffer (unnormalised inverse).
fn fft2d(planner: &mut FftPlanner<f64>, a: &mut [Complex<f64>], w: usize, h: usize, inverse: bool) {
    let (fw, fh) = if inverse {
        (planner.plan_fft_inverse(w), planner.plan_fft_inverse(h))
    } else {
        (planner.plan_fft_forward(w), planner.plan_fft_forward(h))
    };
    a.par_chunks_mut(w).for_each(|row| fw.process(row));
    // Columns: transpose, transform rows, transpose back.
    let mut t = vec![Complex::new(0.0, 0.0); w * h];
    for j in 0..h {
        for i in 0..w {
            t[i * h + j] = a[j * w + i];
        }
    }
    t.par_chunks_mut(h).for_each(|col| fh.process(col));
    for i in 0..w {
        for j in 0..h {
            a[j * w + i] = t[i * h + j];
        }
    }
}

/// Log-likelihoods of one grid row j into `out` (−∞ where the DEM has no height), and
/// the largest finite one among cells with mass (−∞ if none).
#[inline]
#[allow(clippy::too_many_arguments)]
fn row_log_likelihood(
    dem: &Dem,
    aff: &[f64; 6],
    j: usize,
    y: f64,
    inv_2s2: f64,
    p: &[f64],
    out: &mut [f64],
) -> f64 {
    let mut best = f64::NEG_INFINITY;
    let cj = aff[0] + j as f64 * aff[2];
    let rj = aff[3] + j as f64 * aff[5];
    for (i, (o, &pi)) in out.iter_mut().zip(p).enumerate() {
        let h = dem.bilinear(cj + i as f64 * aff[1], rj + i as f64 * aff[4]);
        let l = if h.is_nan() {
            f64::NEG_INFINITY
        } else {
            -(y - h) * (y - h) * inv_2s2
        };
        *o = l;
        if pi > 0.0 && l > best {
            best = l;
        }
    }
    best
}

impl Backend for CpuBackend {
    fn name(&self) -> String {
        format!("cpu (f64, {} threads)", rayon::current_num_threads())
    }

    fn set_terrain(&mut self, dem: Arc<Dem>) -> Result<()> {
        self.dem = Some(dem);
        Ok(())
    }

    fn set_density(&mut self, grid: Grid, density: &[f64]) -> Result<()> {
        if density.len() != grid.len() {
            return Err(Error::invalid(
                "density",
                format!(
                    "{} values for a {}×{} grid",
                    density.len(),
                    grid.nx,
                    grid.ny
                ),
            ));
        }
        if let Some(k) = density.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(Error::invalid(
                "density",
                format!("cell {k} is {}: masses must be finite and ≥ 0", density[k]),
            ));
        }
        self.grid = grid;
        self.density = DMatrix::from_column_slice(grid.nx, grid.ny, density);
        self.scratch = DMatrix::zeros(grid.nx, grid.ny);
        let s = self.total();
        if !(s > 0.0 && s.is_finite()) {
            return Err(Error::invalid("density", "total mass must be > 0"));
        }
        self.scale(1.0 / s);
        Ok(())
    }

    fn grid(&self) -> &Grid {
        &self.grid
    }

    fn update(&mut self, m: &Measurement) -> Result<UpdateOutcome> {
        let dem = self
            .dem
            .clone()
            .ok_or_else(|| Error::invalid("update", "no terrain set"))?;
        if !(m.sigma_m > 0.0 && m.sigma_m.is_finite() && m.terrain_height_m.is_finite()) {
            return Err(Error::invalid(
                "measurement",
                format!(
                    "height {} m, sigma {} m: must be finite, sigma > 0",
                    m.terrain_height_m, m.sigma_m
                ),
            ));
        }
        let nx = self.nx();
        let aff = self.dem_affine(&dem);
        let inv_2s2 = 0.5 / (m.sigma_m * m.sigma_m);
        let y = m.terrain_height_m;
        let p = self.density.as_slice();
        let maxes: Vec<f64> = self
            .scratch
            .as_mut_slice()
            .par_chunks_mut(nx)
            .enumerate()
            .map(|(j, out)| {
                row_log_likelihood(&dem, &aff, j, y, inv_2s2, &p[j * nx..(j + 1) * nx], out)
            })
            .collect();
        let mx = maxes.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let not_applied = UpdateOutcome {
            applied: false,
            log_evidence: f64::NEG_INFINITY,
            max_log_likelihood: mx,
        };
        if !mx.is_finite() {
            return Ok(not_applied);
        }
        // w_k = p_k · exp(ℓ_k − m), written over ℓ in the scratch buffer.
        let sums: Vec<f64> = self
            .scratch
            .as_mut_slice()
            .par_chunks_mut(nx)
            .zip(p.par_chunks(nx))
            .map(|(l, p)| {
                let mut s = 0.0;
                for (lv, &pv) in l.iter_mut().zip(p) {
                    let w = if pv > 0.0 { pv * (*lv - mx).exp() } else { 0.0 };
                    *lv = w;
                    s += w;
                }
                s
            })
            .collect();
        let mut shift = mx;
        let mut sum: f64 = sums.iter().sum();
        if sum < 1e-250 {
            // The most likely cells carry almost no mass: redo the shift exactly with
            // m = max(ln p_k + ℓ_k) so that the sum cannot underflow.
            let ll: Vec<f64> = (0..self.grid.ny)
                .into_par_iter()
                .flat_map_iter(|j| {
                    let mut out = vec![0.0; nx];
                    row_log_likelihood(
                        &dem,
                        &aff,
                        j,
                        y,
                        inv_2s2,
                        &p[j * nx..(j + 1) * nx],
                        &mut out,
                    );
                    out.into_iter()
                        .zip(&p[j * nx..(j + 1) * nx])
                        .map(|(l, &pv)| {
                            if pv > 0.0 {
                                l + pv.ln()
                            } else {
                                f64::NEG_INFINITY
                            }
                        })
                        .collect::<Vec<_>>()
                })
                .collect();
            let m2 = ll.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if !m2.is_finite() {
                return Ok(not_applied);
            }
            let s = self.scratch.as_mut_slice();
            s.par_iter_mut()
                .zip(&ll)
                .for_each(|(w, &l)| *w = (l - m2).exp());
            sum = row_sums(s, nx).iter().sum();
            shift = m2; // now relative to ln p included: evidence = m2 + ln S
        }
        if !(sum > 0.0 && sum.is_finite()) {
            return Ok(not_applied);
        }
        std::mem::swap(&mut self.density, &mut self.scratch);
        self.scale(1.0 / sum);
        let log_evidence =
            shift + sum.ln() - 0.5 * (2.0 * std::f64::consts::PI * m.sigma_m * m.sigma_m).ln();
        Ok(UpdateOutcome {
            applied: true,
            log_evidence,
            max_log_likelihood: mx,
        })
    }

    fn predict(
        &mut self,
        shift: [f64; 2],
        q: [[f64; 2]; 2],
        method: DiffusionMethod,
    ) -> Result<f64> {
        if !(shift[0].is_finite() && shift[1].is_finite()) {
            return Err(Error::invalid("prediction shift", format!("{shift:?}")));
        }
        let qg = self.grid.cov_to_grid(q);
        let (dx, dy) = (self.grid.dx, self.grid.dy);
        let c = [
            [qg[0][0] / (dx * dx), qg[0][1] / (dx * dy)],
            [qg[1][0] / (dx * dy), qg[1][1] / (dy * dy)],
        ];
        let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
        if !(c[0][0] >= 0.0 && c[1][1] >= 0.0 && det >= -1e-12 * (c[0][0] * c[1][1]).max(1e-300))
            || !c.iter().flatten().all(|v| v.is_finite())
        {
            return Err(Error::invalid(
                "process noise",
                format!("{q:?} m² is not a finite positive semi-definite covariance"),
            ));
        }
        self.grid = self.grid.translated(shift);
        let before = self.total();
        let diagonal = kernel::is_diagonal(c);
        let (sx, sy) = (c[0][0].sqrt(), c[1][1].sqrt());
        match method {
            DiffusionMethod::Auto
                if diagonal
                    && kernel::radius(sx) <= MAX_SEPARABLE_RADIUS
                    && kernel::radius(sy) <= MAX_SEPARABLE_RADIUS =>
            {
                self.separable(&kernel::gaussian_1d(sx), &kernel::gaussian_1d(sy))
            }
            DiffusionMethod::Separable => {
                if !diagonal {
                    return Err(Error::invalid(
                        "diffusion method `separable`",
                        "the process noise is correlated in grid axes; use `fft` or `auto`",
                    ));
                }
                self.separable(&kernel::gaussian_1d(sx), &kernel::gaussian_1d(sy))
            }
            DiffusionMethod::Auto | DiffusionMethod::Fft => self.fft(&kernel::gaussian_2d(c)),
            DiffusionMethod::Direct => self.direct(&kernel::gaussian_2d(c))?,
        }
        let after = self.total();
        if !(after > 0.0 && after.is_finite()) {
            return Err(Error::Numerical {
                stage: "predict".into(),
                why: "all probability mass left the grid".into(),
            });
        }
        self.scale(1.0 / after);
        Ok(((before - after) / before).max(0.0))
    }

    fn estimate(&mut self) -> Result<Moments> {
        let g = self.grid;
        let (nx, ny) = (g.nx, g.ny);
        let d = self.density.as_slice();
        // Per row: [s0, su, sv, suu, suv, svv, border, max, argmax]
        let rows: Vec<[f64; 9]> = d
            .par_chunks(nx)
            .enumerate()
            .map(|(j, row)| {
                let (_, v) = g.offset(0, j);
                let edge_row = j < BORDER_CELLS || j + BORDER_CELLS >= ny;
                let mut a = [0.0; 9];
                a[7] = f64::NEG_INFINITY;
                for (i, &p) in row.iter().enumerate() {
                    let u = (i as f64 - ((nx - 1) / 2) as f64) * g.dx;
                    a[0] += p;
                    a[1] += p * u;
                    a[2] += p * v;
                    a[3] += p * u * u;
                    a[4] += p * u * v;
                    a[5] += p * v * v;
                    if edge_row || i < BORDER_CELLS || i + BORDER_CELLS >= nx {
                        a[6] += p;
                    }
                    if p > a[7] {
                        a[7] = p;
                        a[8] = i as f64;
                    }
                }
                a
            })
            .collect();
        let mut s = [0.0; 7];
        let (mut best, mut best_k) = (f64::NEG_INFINITY, (0usize, 0usize));
        for (j, a) in rows.iter().enumerate() {
            for q in 0..7 {
                s[q] += a[q];
            }
            if a[7] > best {
                best = a[7];
                best_k = (a[8] as usize, j);
            }
        }
        let m = s[0];
        if !(m > 0.0 && m.is_finite()) {
            return Err(Error::Numerical {
                stage: "estimate".into(),
                why: format!("density mass is {m}"),
            });
        }
        let (mu, mv) = (s[1] / m, s[2] / m);
        let c = [
            [s[3] / m - mu * mu, s[4] / m - mu * mv],
            [s[4] / m - mu * mv, s[5] / m - mv * mv],
        ];
        Ok(Moments {
            mean: g.offset_to_map(mu, mv),
            cov: g.cov_to_map(c),
            map: g.cell_to_map(best_k.0, best_k.1),
            border_mass: s[6] / m,
            mass: m,
        })
    }

    fn regrid(&mut self, grid: Grid) -> Result<()> {
        let old = self.grid;
        let src = self.density.as_slice();
        let (onx, ony) = (old.nx as i64, old.ny as i64);
        let at = |i: i64, j: i64| -> f64 {
            if i < 0 || j < 0 || i >= onx || j >= ony {
                0.0
            } else {
                src[(j * onx + i) as usize]
            }
        };
        let mut out = vec![0.0; grid.len()];
        out.par_chunks_mut(grid.nx)
            .enumerate()
            .for_each(|(j, row)| {
                for (i, o) in row.iter_mut().enumerate() {
                    let p = grid.cell_to_map(i, j);
                    let (fi, fj) = old.map_to_cell(p[0], p[1]);
                    if !(fi > -1.0 && fj > -1.0 && fi < onx as f64 && fj < ony as f64) {
                        *o = 0.0;
                        continue;
                    }
                    let (i0, j0) = (fi.floor() as i64, fj.floor() as i64);
                    let (a, b) = (fi - i0 as f64, fj - j0 as f64);
                    let v = (1.0 - a) * (1.0 - b) * at(i0, j0)
                        + a * (1.0 - b) * at(i0 + 1, j0)
                        + (1.0 - a) * b * at(i0, j0 + 1)
                        + a * b * at(i0 + 1, j0 + 1);
                    *o = v.max(0.0);
                }
            });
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
        Ok(self.density.as_slice().to_vec())
    }
}
