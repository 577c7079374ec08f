//! Altimetry faults of a simulated flight (`[faults]` of a scenario), applied to its
//! sensor log after the sensors are simulated:
//!
//! ```toml
//! [faults]
//! offset_m = 30.0             # altitude − DEM-datum offset at t = 0 (m), [−1000, 1000], default 0
//! offset_drift_mps = 0.05     # its drift (m/s), [−10, 10], default 0
//! outlier_rate = 0.05         # share of altimeter readings that are short returns
//!                             # (canopy, roofs), [0, 0.5], default 0
//! outlier_short_m = [10.0, 40.0]  # how short: uniform in [lo, hi] (m), 0 ≤ lo ≤ hi ≤ 1000
//! dem_error_sigma_m = 0.0     # σ of a spatially correlated DEM error field (m), [0, 100],
//!                             # default 0
//! dem_error_corr_m = 500.0    # its correlation length (m), [1, 100000], default 500
//! dem_error_seed = 1          # the field's seed (the same map error in every run)
//! ```
//!
//! - **Offset**: the log's altitude is `alt + offset_m + offset_drift_mps·t` (a
//!   barometric altitude against the DEM's datum: QNH, temperature, geoid), so the
//!   filter's measured terrain height is off by the same amount.
//! - **Outliers**: each reading is, with probability `outlier_rate`, short by a uniform
//!   draw from `outlier_short_m` (`agl` too small: a return from the canopy). Drawn from
//!   a stream of their own (seeded from the run's seed), so the other sensors' draws are
//!   those of the fault-free run.
//! - **DEM error**: the terrain the altimeter sees is the DEM plus a stationary Gaussian
//!   field `e(x)` of standard deviation `dem_error_sigma_m` and Gaussian correlation
//!   `exp(−d²/2L²)` with `L = dem_error_corr_m`: white noise on a grid of spacing `L/4`
//!   covering the DEM, filtered by the FFT with the Gaussian kernel of standard
//!   deviation `L/√2` (whose autocorrelation is that Gaussian), scaled to unit variance
//!   by the kernel's norm, and sampled bilinearly along the truth. The readings see
//!   `h + e`; the filter's map stays `h`.
//!
//! The VO's scale, where it uses the altimeter, sees the fault-free range (the faults
//! are what the filter is told, not the camera's geometry).

use crate::error::{Error, Result};
use crate::sensor_log::LogRow;
use crate::terrain::Dem;
use crate::toml_input::Range;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rustfft::num_complex::Complex;
use rustfft::FftPlanner;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// `[faults]` (module docs). The default is no fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultsConfig {
    pub offset_m: f64,
    pub offset_drift_mps: f64,
    pub outlier_rate: f64,
    pub outlier_short_m: [f64; 2],
    pub dem_error_sigma_m: f64,
    pub dem_error_corr_m: f64,
    pub dem_error_seed: u64,
}

impl Default for FaultsConfig {
    fn default() -> Self {
        FaultsConfig {
            offset_m: 0.0,
            offset_drift_mps: 0.0,
            outlier_rate: 0.0,
            outlier_short_m: [10.0, 40.0],
            dem_error_sigma_m: 0.0,
            dem_error_corr_m: 500.0,
            dem_error_seed: 1,
        }
    }
}

/// Mixed into the run's seed for the outliers' own stream.
const OUTLIER_STREAM: u64 = 0x6f75_746c_6965_7273;
/// Most grid points per axis of the DEM error field (coarser spacing beyond).
const FIELD_MAX_POINTS: usize = 1024;

impl FaultsConfig {
    pub const OFFSET: Range = Range::closed(-1e3, 1e3, "m");
    pub const DRIFT: Range = Range::closed(-10.0, 10.0, "m/s");
    pub const RATE: Range = Range::closed(0.0, 0.5, "");
    pub const SHORT: Range = Range::closed(0.0, 1e3, "m");
    pub const DEM_SIGMA: Range = Range::closed(0.0, 100.0, "m");
    pub const DEM_CORR: Range = Range::closed(1.0, 1e5, "m");

    /// Whether there is no fault (the flight is the fault-free one).
    pub fn is_default(&self) -> bool {
        *self == FaultsConfig::default()
    }

    /// Checks every range (keys named `faults.…`).
    pub fn validate(&self, path: &Path) -> Result<()> {
        Self::OFFSET.check(path, "faults.offset_m", self.offset_m)?;
        Self::DRIFT.check(path, "faults.offset_drift_mps", self.offset_drift_mps)?;
        Self::RATE.check(path, "faults.outlier_rate", self.outlier_rate)?;
        let [lo, hi] = self.outlier_short_m;
        Self::SHORT.check(path, "faults.outlier_short_m", lo)?;
        Self::SHORT.check(path, "faults.outlier_short_m", hi)?;
        if lo > hi {
            return Err(Error::invalid(
                "faults.outlier_short_m",
                format!("[{lo}, {hi}]: the lower end must not exceed the upper"),
            ));
        }
        Self::DEM_SIGMA.check(path, "faults.dem_error_sigma_m", self.dem_error_sigma_m)?;
        Self::DEM_CORR.check(path, "faults.dem_error_corr_m", self.dem_error_corr_m)
    }

    /// Applies the faults to `log` (rows in time order, with truth) of run `seed` over
    /// `dem` (module docs). Nothing changes when there is no fault.
    pub fn apply(&self, dem: &Dem, log: &mut [LogRow], seed: u64) {
        if self.is_default() {
            return;
        }
        let field = (self.dem_error_sigma_m > 0.0).then(|| ErrorField::new(self, dem));
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ OUTLIER_STREAM);
        for r in log.iter_mut() {
            r.alt += self.offset_m + self.offset_drift_mps * r.t;
            let Some(agl) = r.agl.as_mut() else { continue };
            if let (Some(f), Some(p)) = (&field, r.truth) {
                *agl -= f.at(p);
            }
            if self.outlier_rate > 0.0 {
                let u: f64 = rng.random();
                let s: f64 = rng.random();
                if u < self.outlier_rate {
                    let [lo, hi] = self.outlier_short_m;
                    *agl -= lo + (hi - lo) * s;
                }
            }
        }
    }
}

/// The DEM error field on a regular grid over the DEM's extent (module docs).
pub struct ErrorField {
    x0: f64,
    y0: f64,
    step: f64,
    nx: usize,
    ny: usize,
    v: Vec<f64>,
}

impl ErrorField {
    /// The field of `f` over `dem`'s extent.
    pub fn new(f: &FaultsConfig, dem: &Dem) -> ErrorField {
        let (xa, xb, ya, yb) = dem.map_extent();
        let (x0, x1, y0, y1) = (xa.min(xb), xa.max(xb), ya.min(yb), ya.max(yb));
        let l = f.dem_error_corr_m;
        let span = (x1 - x0).max(y1 - y0).max(l);
        let step = (l / 4.0).max(span / FIELD_MAX_POINTS as f64);
        // Pad by 3 kernel σ each side so the circular convolution does not wrap.
        let pad = (3.0 * l / std::f64::consts::SQRT_2 / step).ceil() as usize;
        let nx = ((x1 - x0) / step).ceil() as usize + 1 + 2 * pad;
        let ny = ((y1 - y0) / step).ceil() as usize + 1 + 2 * pad;
        let mut rng = ChaCha8Rng::seed_from_u64(f.dem_error_seed);
        let noise: Vec<f64> = (0..nx * ny)
            .map(|_| StandardNormal.sample(&mut rng))
            .collect();
        let ks = l / std::f64::consts::SQRT_2 / step;
        let v = gaussian_filter(&noise, nx, ny, ks, f.dem_error_sigma_m);
        ErrorField {
            x0: x0 - pad as f64 * step,
            y0: y0 - pad as f64 * step,
            step,
            nx,
            ny,
            v,
        }
    }

    /// The field at map point `p` (m), bilinear; 0 off the grid.
    pub fn at(&self, p: [f64; 2]) -> f64 {
        let (u, w) = ((p[0] - self.x0) / self.step, (p[1] - self.y0) / self.step);
        if !(u >= 0.0 && w >= 0.0) || u >= (self.nx - 1) as f64 || w >= (self.ny - 1) as f64 {
            return 0.0;
        }
        let (i, j) = (u as usize, w as usize);
        let (fu, fw) = (u - i as f64, w - j as f64);
        let g = |i: usize, j: usize| self.v[j * self.nx + i];
        let top = g(i, j) + (g(i + 1, j) - g(i, j)) * fu;
        let bot = g(i, j + 1) + (g(i + 1, j + 1) - g(i, j + 1)) * fu;
        top + (bot - top) * fw
    }
}

/// White noise `x` (nx × ny, row-major) convolved circularly with a Gaussian of
/// standard deviation `ks` grid steps, scaled so that the output's variance is
/// `sigma²` (the kernel's squared norm divides out).
fn gaussian_filter(x: &[f64], nx: usize, ny: usize, ks: f64, sigma: f64) -> Vec<f64> {
    let kern = |n: usize| -> Vec<f64> {
        (0..n)
            .map(|i| {
                let d = i.min(n - i) as f64;
                (-0.5 * d * d / (ks * ks)).exp()
            })
            .collect()
    };
    let (kx, ky) = (kern(nx), kern(ny));
    let norm2: f64 = kx.iter().map(|a| a * a).sum::<f64>() * ky.iter().map(|a| a * a).sum::<f64>();
    let mut a: Vec<Complex<f64>> = x.iter().map(|&v| Complex::new(v, 0.0)).collect();
    let mut planner = FftPlanner::<f64>::new();
    let (fx, fy) = (planner.plan_fft_forward(nx), planner.plan_fft_forward(ny));
    let kfx: Vec<Complex<f64>> = spectrum(&kx, &*fx);
    let kfy: Vec<Complex<f64>> = spectrum(&ky, &*fy);
    transform_2d(&mut a, nx, ny, &*fx, &*fy);
    for j in 0..ny {
        for i in 0..nx {
            a[j * nx + i] *= kfx[i] * kfy[j];
        }
    }
    let (ix, iy) = (planner.plan_fft_inverse(nx), planner.plan_fft_inverse(ny));
    transform_2d(&mut a, nx, ny, &*ix, &*iy);
    let scale = sigma / (norm2.sqrt() * (nx * ny) as f64);
    a.iter().map(|c| c.re * scale).collect()
}

fn spectrum(k: &[f64], f: &dyn rustfft::Fft<f64>) -> Vec<Complex<f64>> {
    let mut v: Vec<Complex<f64>> = k.iter().map(|&a| Complex::new(a, 0.0)).collect();
    f.process(&mut v);
    v
}

/// In-place 2-D transform: rows with `fx`, then columns with `fy`.
fn transform_2d(
    a: &mut [Complex<f64>],
    nx: usize,
    ny: usize,
    fx: &dyn rustfft::Fft<f64>,
    fy: &dyn rustfft::Fft<f64>,
) {
    for row in a.chunks_mut(nx) {
        fx.process(row);
    }
    let mut col = vec![Complex::new(0.0, 0.0); ny];
    for i in 0..nx {
        for j in 0..ny {
            col[j] = a[j * nx + i];
        }
        fy.process(&mut col);
        for j in 0..ny {
            a[j * nx + i] = col[j];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn field_has_the_stated_sigma_and_correlation() {
        let n = 256;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let x: Vec<f64> = (0..n * n)
            .map(|_| StandardNormal.sample(&mut rng))
            .collect();
        // L = 8 steps: kernel σ = L/√2.
        let l = 8.0;
        let v = gaussian_filter(&x, n, n, l / std::f64::consts::SQRT_2, 2.0);
        let var = v.iter().map(|a| a * a).sum::<f64>() / v.len() as f64;
        assert!((var.sqrt() - 2.0).abs() < 0.15, "σ {}", var.sqrt());
        // Correlation at lag L along x: exp(−½) ≈ 0.61.
        let lag = l as usize;
        let c: f64 = (0..n)
            .flat_map(|j| (0..n - lag).map(move |i| (i, j)))
            .map(|(i, j)| v[j * n + i] * v[j * n + i + lag])
            .sum::<f64>()
            / (n * (n - lag)) as f64;
        let rho = c / var;
        assert!((rho - (-0.5f64).exp()).abs() < 0.08, "ρ(L) {rho}");
    }
}
