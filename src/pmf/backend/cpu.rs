//! The CPU reference backend: f64 on nalgebra storage, rayon over grid rows.
//!
//! The density is a `DMatrix<f64>` of shape `nx × ny` (column j = grid row j, so the
//! flat index is `k = j·nx + i` as in [`Grid`]). Every reduction is computed per row in
//! parallel and the per-row partial results are then combined **sequentially in row
//! order**, so results are bit-identical whatever the number of threads.

use super::{Backend, DeviceClass, DiffusionMethod, Measurement, Moments, UpdateOutcome};
use super::{AUTO_SEPARABLE_MAX_RADIUS, BORDER_CELLS, MAX_DIRECT_CELLS};
use crate::error::{Error, Result};
use crate::pmf::grid::{dem_affine, Grid};
use crate::pmf::kernel::{self, Kernel2d};
use crate::terrain::Dem;
use nalgebra::DMatrix;
use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::FftPlannerScalar as FftPlanner;
use std::sync::Arc;

/// The carried mass is renormalised to 1 when it leaves this range: many decades from
/// f64's under- and overflow (1e∓308), so the extra pass is rarely taken.
const MASS_RANGE: std::ops::RangeInclusive<f64> = 1e-30..=1e30;

/// The update pass is redone shifted by the maximum log-likelihood when that maximum
/// is below this (an innovation of about 9σ): then the unshifted weights p·e^ℓ are at
/// most 4e-18·p and start to lose bits for cells of small mass; above it the first,
/// unshifted pass is kept (one pass instead of two).
const UNSHIFTED_MIN_LOG_LIKELIHOOD: f64 = -40.0;

/// Below this sum of weights relative to the carried mass the likely cells carry almost
/// no mass and the weights are near f64's subnormals (2e-308): the update is redone
/// with the exact shift max(ℓ + ln p), which cannot underflow.
const MIN_RELATIVE_UPDATE_SUM: f64 = 1e-250;

/// FFT round-off leaves about ±1e-16 × the peak in every cell; values below this
/// fraction of the peak (four decades above the round-off) are set to zero.
const FFT_ZERO_FLOOR: f64 = 1e-12;

/// The f64 CPU backend (see the module docs).
pub struct CpuBackend {
    grid: Grid,
    density: DMatrix<f64>,
    scratch: DMatrix<f64>,
    dem: Option<Arc<Dem>>,
    planner: FftPlanner<f64>,
    /// Total of `density`: the density is kept unnormalised between stages and this
    /// factor carried instead (saves a full pass per stage); renormalised when it
    /// drifts far from 1.
    mass: f64,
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
            mass: 1.0,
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

    /// Two 1-D passes with zero padding, each written as one `axpy` per tap so the
    /// inner loops vectorise. Returns the total of the result.
    fn separable(&mut self, kx: &[f64], ky: &[f64]) -> f64 {
        let (nx, ny) = (self.grid.nx, self.grid.ny);
        let ry = ky.len() / 2;
        // Pass 1 along grid x: density → scratch.
        {
            let src = self.density.as_slice();
            self.scratch
                .as_mut_slice()
                .par_chunks_mut(nx)
                .zip(src.par_chunks(nx))
                .for_each_init(Vec::new, |pad, (out, row)| {
                    simd::convolve_row(out, row, kx, pad)
                });
        }
        // Pass 2 along grid y: scratch → density, one output row at a time (axpy).
        let src = self.scratch.as_slice();
        let sums: Vec<f64> = self
            .density
            .as_mut_slice()
            .par_chunks_mut(nx)
            .enumerate()
            .map(|(j, out)| {
                // Symmetric taps: rows j−t and j+t share k[ry+t]; a missing row is zero.
                let row = |s: usize| &src[s * nx..(s + 1) * nx];
                for (o, &v) in out.iter_mut().zip(row(j)) {
                    *o = ky[ry] * v;
                }
                for t in 1..=ry {
                    let w = ky[ry + t];
                    match (j.checked_sub(t), j + t < ny) {
                        (Some(a), true) => simd::axpy2(out, w, row(a), row(j + t)),
                        (Some(a), false) => simd::axpy(out, w, row(a)),
                        (None, true) => simd::axpy(out, w, row(j + t)),
                        (None, false) => {}
                    }
                }
                out.iter().sum::<f64>()
            })
            .collect();
        sums.iter().sum()
    }

    /// Rescales the density to total 1 when its carried mass has drifted out of
    /// [`MASS_RANGE`].
    fn keep_in_range(&mut self) {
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

    fn fft(&mut self, k: &Kernel2d) {
        let (nx, ny) = (self.grid.nx, self.grid.ny);
        // Any length ≥ n + r keeps the circular convolution free of wrap-around on the
        // grid; the next 7-smooth one keeps rustfft on its small-prime butterflies
        // (a prime length such as 211 falls to Rader's algorithm, several times slower).
        let (mx, my) = (next_smooth(nx + k.rx), next_smooth(ny + k.ry));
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
        let peak = a.iter().map(|z| z.re).fold(0.0f64, f64::max) * norm;
        // FFT round-off leaves ±1e-16 × peak everywhere: zero it rather than let it act
        // as probability mass in every cell.
        let floor = FFT_ZERO_FLOOR * peak;
        let out = self.density.as_mut_slice();
        for j in 0..ny {
            for i in 0..nx {
                let v = a[j * mx + i].re * norm;
                out[j * nx + i] = if v > floor { v } else { 0.0 };
            }
        }
    }

    /// The 2-D convolution with a small (possibly correlated) kernel as a direct
    /// stencil: `out[j][i] = Σ_{dj,di} k(di, dj) · p[j−dj][i−di]` with zero padding, one
    /// vectorised `axpy` per tap and output row, summed in a fixed order (the same
    /// linear convolution the FFT path computes, without its round-off floor).
    /// Cost: cells × taps multiply-adds.
    fn stencil(&mut self, k: &Kernel2d) {
        let (nx, ny) = (self.grid.nx, self.grid.ny);
        let (rx, ry) = (k.rx as i64, k.ry as i64);
        let src = self.density.as_slice();
        self.scratch
            .as_mut_slice()
            .par_chunks_mut(nx)
            .enumerate()
            .for_each(|(j, out)| {
                out.fill(0.0);
                for dj in -ry..=ry {
                    let s = j as i64 - dj;
                    if s < 0 || s >= ny as i64 {
                        continue;
                    }
                    let row = &src[s as usize * nx..(s as usize + 1) * nx];
                    for di in -rx..=rx {
                        let w = k.at(di, dj);
                        if w == 0.0 || di.unsigned_abs() as usize >= nx {
                            continue;
                        }
                        // out[i] += w · row[i − di] for 0 ≤ i, i − di < nx.
                        let d = di.unsigned_abs() as usize;
                        if di >= 0 {
                            simd::axpy(&mut out[d..], w, &row[..nx - d]);
                        } else {
                            simd::axpy(&mut out[..nx - d], w, &row[d..]);
                        }
                    }
                }
            });
        std::mem::swap(&mut self.density, &mut self.scratch);
    }

    /// The literal O(N²) sum (`predict` refuses grids above [`MAX_DIRECT_CELLS`]).
    fn direct(&mut self, k: &Kernel2d) {
        let (nx, ny) = (self.grid.nx, self.grid.ny);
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
    }
}

/// Vectorised inner loops. Each has a portable body and, on x86-64 CPUs with AVX2, the
/// same body compiled for AVX2 and chosen at run time. Only element-wise additions and
/// multiplications are vectorised (Rust never contracts them into FMA), so both
/// versions give bit-identical results.
mod simd {
    #[inline(always)]
    fn axpy_body(out: &mut [f64], w: f64, src: &[f64]) {
        for (o, &v) in out.iter_mut().zip(src) {
            *o += w * v;
        }
    }

    #[inline(always)]
    fn axpy2_body(out: &mut [f64], w: f64, a: &[f64], b: &[f64]) {
        for ((o, &u), &v) in out.iter_mut().zip(a).zip(b) {
            *o += w * (u + v);
        }
    }

    /// `out = row ∗ k` for a symmetric kernel (`k[r−t] = k[r+t]`, as every Gaussian
    /// here): the row is zero-padded into `pad`, then `out[i] = k[r]·row[i] +
    /// Σ_t k[r+t]·(row[i−t] + row[i+t])`, half the multiplications of the plain sum.
    #[inline(always)]
    fn convolve_body(out: &mut [f64], row: &[f64], k: &[f64], pad: &mut Vec<f64>) {
        let (n, r) = (row.len(), k.len() / 2);
        pad.clear();
        pad.resize(n + 2 * r, 0.0);
        pad[r..r + n].copy_from_slice(row);
        for (o, &v) in out.iter_mut().zip(row) {
            *o = k[r] * v;
        }
        for t in 1..=r {
            axpy2_body(
                out,
                k[r + t],
                &pad[r - t..r - t + n],
                &pad[r + t..r + t + n],
            );
        }
    }

    #[inline(always)]
    fn weights_body(l: &mut [f64], p: &[f64], shift: f64) {
        // p ≥ 0 and finite, so p · e is 0 where p is; e ∈ [0, 1].
        for (w, &pv) in l.iter_mut().zip(p) {
            *w = pv * crate::pmf::kernel::exp_nonpositive(*w - shift);
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn weights_avx2(l: &mut [f64], p: &[f64], shift: f64) {
        weights_body(l, p, shift)
    }

    /// `l[i] ← p[i] · exp(l[i] − shift)` (the update's weights; ℓ = −∞ gives 0).
    pub fn weights(l: &mut [f64], p: &[f64], shift: f64) {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: AVX2 support was checked at run time just above.
            return unsafe { weights_avx2(l, p, shift) };
        }
        weights_body(l, p, shift)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn axpy_avx2(out: &mut [f64], w: f64, src: &[f64]) {
        axpy_body(out, w, src)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn convolve_avx2(out: &mut [f64], row: &[f64], k: &[f64], pad: &mut Vec<f64>) {
        convolve_body(out, row, k, pad)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn axpy2_avx2(out: &mut [f64], w: f64, a: &[f64], b: &[f64]) {
        axpy2_body(out, w, a, b)
    }

    /// `out[i] += w · (a[i] + b[i])`.
    pub fn axpy2(out: &mut [f64], w: f64, a: &[f64], b: &[f64]) {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: AVX2 support was checked at run time just above.
            return unsafe { axpy2_avx2(out, w, a, b) };
        }
        axpy2_body(out, w, a, b)
    }

    #[cfg(target_arch = "x86_64")]
    use crate::simd::has_avx2;

    /// `out[i] += w · src[i]`.
    pub fn axpy(out: &mut [f64], w: f64, src: &[f64]) {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: AVX2 support was checked at run time just above.
            return unsafe { axpy_avx2(out, w, src) };
        }
        axpy_body(out, w, src)
    }

    /// `out = row ∗ k` (centred symmetric kernel, zero padding; `pad` is scratch).
    pub fn convolve_row(out: &mut [f64], row: &[f64], k: &[f64], pad: &mut Vec<f64>) {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: AVX2 support was checked at run time just above.
            return unsafe { convolve_avx2(out, row, k, pad) };
        }
        convolve_body(out, row, k, pad)
    }
}

/// Per-row sums of a row-major buffer of row length `nx`, in row order.
/// Largest kernel (taps) that `auto` applies as a direct 2-D stencil rather than by
/// FFT: 17 × 17 (radius 8 cells, σ ≈ 2 cells). Below it the stencil's cells × taps
/// vectorised multiply-adds beat three padded complex FFTs of the grid on this class of
/// machine (measured: `vtrn montecarlo --profile` over paper-rough, whose VO
/// covariances give correlated kernels of radius 2–5).
pub const STENCIL_MAX_TAPS: usize = 17 * 17;

/// The smallest `m ≥ n` whose prime factors are all 2, 3, 5 or 7 (a length rustfft
/// transforms with its fast small-prime butterflies). At most ~1.3·n for n ≥ 8.
pub fn next_smooth(n: usize) -> usize {
    let smooth = |mut m: usize| {
        for p in [2, 3, 5, 7] {
            while m.is_multiple_of(p) {
                m /= p;
            }
        }
        m == 1
    };
    (n.max(1)..)
        .find(|&m| smooth(m))
        .expect("7-smooth numbers are unbounded")
}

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
///
/// The DEM lookup is [`Dem::bilinear`] inlined for the row, with the same support rule
/// (no height outside `[0, cols−1] × [0, rows−1]` or next to a void, the last cell
/// closed). For an unrotated grid the DEM row coordinate is constant along a grid
/// row, so the two DEM rows are blended once per DEM column (`buf`) and each cell
/// interpolates between two blended values: equal to `Dem::bilinear` up to rounding
/// (~1e-13 m).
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
    buf: &mut Vec<f64>,
) -> f64 {
    let h = dem.heights();
    let (cols, rows) = (dem.cols(), dem.rows());
    let (cmax, rmax) = ((cols - 1) as f64, (rows - 1) as f64);
    let mut best = f64::NEG_INFINITY;
    let cj = aff[0] + j as f64 * aff[2];
    let rj = aff[3] + j as f64 * aff[5];
    if aff[4] == 0.0 {
        let r = rj;
        if !(r >= 0.0 && r <= rmax) {
            out.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
            return best;
        }
        let r0 = (r as usize).min(rows - 2);
        let fr = r - r0 as f64;
        let c_end = cj + (out.len() - 1) as f64 * aff[1];
        let (c_lo, c_hi) = (cj.min(c_end).max(0.0), cj.max(c_end).min(cmax));
        if c_lo > c_hi || c_lo.is_nan() || c_hi.is_nan() {
            out.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
            return best;
        }
        let lo = (c_lo as usize).min(cols - 2);
        let hi = (c_hi as usize + 1).min(cols - 1);
        buf.clear();
        buf.extend((lo..=hi).map(|c| {
            let (a, b) = (h[r0 * cols + c] as f64, h[(r0 + 1) * cols + c] as f64);
            a + (b - a) * fr
        }));
        for (i, (o, &pi)) in out.iter_mut().zip(p).enumerate() {
            let c = cj + i as f64 * aff[1];
            let mut l = f64::NEG_INFINITY;
            if c >= 0.0 && c <= cmax {
                let c0 = (c as usize).min(cols - 2);
                let fc = c - c0 as f64;
                let (b0, b1) = (buf[c0 - lo], buf[c0 + 1 - lo]);
                let z = b0 + (b1 - b0) * fc;
                if !z.is_nan() {
                    l = -(y - z) * (y - z) * inv_2s2;
                }
            }
            *o = l;
            if pi > 0.0 && l > best {
                best = l;
            }
        }
        return best;
    }
    for (i, (o, &pi)) in out.iter_mut().zip(p).enumerate() {
        let c = cj + i as f64 * aff[1];
        let r = rj + i as f64 * aff[4];
        let mut l = f64::NEG_INFINITY;
        // `!(a >= b)` is also true for NaN.
        if c >= 0.0 && c <= cmax && r >= 0.0 && r <= rmax {
            // Non-negative, so `as usize` is the floor.
            let c0 = (c as usize).min(cols - 2);
            let r0 = (r as usize).min(rows - 2);
            let (fc, fr) = (c - c0 as f64, r - r0 as f64);
            let k = r0 * cols + c0;
            let (h00, h01) = (h[k] as f64, h[k + 1] as f64);
            let (h10, h11) = (h[k + cols] as f64, h[k + cols + 1] as f64);
            let top = h00 + (h01 - h00) * fc;
            let bot = h10 + (h11 - h10) * fc;
            let z = top + (bot - top) * fr;
            // A void among the four posts makes z NaN.
            if !z.is_nan() {
                l = -(y - z) * (y - z) * inv_2s2;
            }
        }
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

    fn kind(&self) -> DeviceClass {
        DeviceClass::Cpu
    }

    fn set_terrain(&mut self, dem: Arc<Dem>) -> Result<()> {
        self.dem = Some(dem);
        Ok(())
    }

    fn set_density(&mut self, grid: Grid, density: &[f64]) -> Result<()> {
        super::validate_density(&grid, density)?;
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
        let dem = self
            .dem
            .clone()
            .ok_or_else(|| Error::invalid("update", "no terrain set"))?;
        super::validate_measurement(m)?;
        let nx = self.nx();
        let aff = self.dem_affine(&dem);
        let inv_2s2 = 0.5 / (m.sigma_m * m.sigma_m);
        let y = m.terrain_height_m;
        let half_log_2pi_s2 = 0.5 * (2.0 * std::f64::consts::PI * m.sigma_m * m.sigma_m).ln();
        // One fused pass with shift `shift`: w_k = p_k · exp(ℓ_k − shift) into the
        // scratch buffer; per row the sum and the largest ℓ over cells with mass.
        let pass = |density: &DMatrix<f64>, scratch: &mut DMatrix<f64>, shift: f64| -> (f64, f64) {
            let p = density.as_slice();
            let rows: Vec<(f64, f64)> = scratch
                .as_mut_slice()
                .par_chunks_mut(nx)
                .enumerate()
                .map_init(Vec::new, |buf, (j, out)| {
                    let row = &p[j * nx..(j + 1) * nx];
                    let best = row_log_likelihood(&dem, &aff, j, y, inv_2s2, row, out, buf);
                    simd::weights(out, row, shift);
                    (best, out.iter().sum::<f64>())
                })
                .collect();
            let mx = rows.iter().map(|r| r.0).fold(f64::NEG_INFINITY, f64::max);
            (mx, rows.iter().map(|r| r.1).sum())
        };
        // ℓ ≤ 0, so exp(ℓ) cannot overflow: try without a shift and redo the pass
        // shifted by the maximum only when the likelihoods are small enough to lose
        // precision (see `UNSHIFTED_MIN_LOG_LIKELIHOOD`).
        let (mx, mut sum) = pass(&self.density, &mut self.scratch, 0.0);
        let not_applied = UpdateOutcome {
            applied: false,
            log_evidence: f64::NEG_INFINITY,
            max_log_likelihood: mx,
        };
        if !mx.is_finite() {
            return Ok(not_applied);
        }
        let mut shift = 0.0;
        if mx < UNSHIFTED_MIN_LOG_LIKELIHOOD {
            shift = mx;
            sum = pass(&self.density, &mut self.scratch, shift).1;
        }
        if sum / self.mass < MIN_RELATIVE_UPDATE_SUM {
            // The most likely cells carry almost no mass: shift exactly by
            // m = max(ln p_k + ℓ_k) so that the sum cannot underflow.
            let p = self.density.as_slice();
            let ll: Vec<f64> = (0..self.grid.ny)
                .into_par_iter()
                .flat_map_iter(|j| {
                    let row = &p[j * nx..(j + 1) * nx];
                    let mut out = vec![0.0; nx];
                    row_log_likelihood(&dem, &aff, j, y, inv_2s2, row, &mut out, &mut Vec::new());
                    out.into_iter()
                        .zip(row)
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
                .for_each(|(w, &l)| *w = kernel::exp_nonpositive(l - m2));
            let sum2: f64 = row_sums(s, nx).iter().sum();
            if !(sum2 > 0.0 && sum2.is_finite()) {
                return Ok(not_applied);
            }
            // Σ p ℓ-weights = exp(m2)·sum2, relative to the carried mass.
            std::mem::swap(&mut self.density, &mut self.scratch);
            let log_evidence = m2 + sum2.ln() - self.mass.ln() - half_log_2pi_s2;
            self.mass = sum2;
            self.keep_in_range();
            return Ok(UpdateOutcome {
                applied: true,
                log_evidence,
                max_log_likelihood: mx,
            });
        }
        if !(sum > 0.0 && sum.is_finite()) {
            return Ok(not_applied);
        }
        std::mem::swap(&mut self.density, &mut self.scratch);
        // log p(y | Y) = ln Σ_k (p_k / mass) · exp(ℓ_k) − ½ ln(2πσ²).
        let log_evidence = shift + sum.ln() - self.mass.ln() - half_log_2pi_s2;
        self.mass = sum;
        self.keep_in_range();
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
        let c = super::noise_in_cells(&self.grid, shift, q)?;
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
            mode: g.cell_to_map(best_k.0, best_k.1),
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
        let m = self.mass;
        Ok(self.density.as_slice().iter().map(|v| v / m).collect())
    }
}
