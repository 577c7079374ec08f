//! The compute backends of the point-mass filter.
//!
//! # Design
//!
//! A [`Backend`] owns the density on its grid and the terrain, and performs one filter
//! stage per method; the driver ([`crate::pmf::filter`]) owns the recursion and the
//! decisions (when to re-grid, what to flag) and never sees how a backend stores its
//! data. Results come back as f64 whatever the backend computes in. The CPU backend
//! ([`cpu::CpuBackend`]) is the f64 reference; a GPU backend must match it within the
//! parity tolerances of the test suite. The same test bodies run on every backend.
//!
//! Stage contract (all positions in the map frame, metres):
//! - [`Backend::update`]: `p_k ← p_k · exp(ℓ_k − m) / S` with
//!   `ℓ_k = −½ (y − h(x_k))² / σ²`, h the bilinear DEM height, `m = max ℓ` over cells
//!   with mass, S the sum. Cells outside the DEM or touching a void have ℓ = −∞ (zero
//!   likelihood). When no cell with mass has finite likelihood (or S underflows) the
//!   density is left unchanged and [`UpdateOutcome::applied`] is false.
//!   `log_evidence = m + ln S − ½ ln(2πσ²)` is `ln p(y | Y_{t−1})`.
//! - [`Backend::predict`]: translates the grid centre by `shift` and convolves the
//!   density with the cell-integrated Gaussian of covariance `Q` (zero padding), then
//!   renormalises; returns the mass that left the grid.
//! - [`Backend::estimate`]: the [`Moments`] of the current density.
//! - [`Backend::regrid`]: bilinear resampling onto a new grid, zero outside the old one,
//!   negatives clamped, renormalised.

pub mod cpu;
pub mod gpu;
mod select;

pub use select::{select, BackendKind};

use crate::error::Result;
use crate::pmf::grid::Grid;
use crate::terrain::Dem;
use serde::Serialize;
use std::sync::Arc;

/// One terrain-height measurement: `y = alt − (agl − bias)` and its standard deviation
/// `σ = √(σ_alt² + σ_map²)` (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Measured terrain height below the vehicle (m, DEM vertical datum).
    pub terrain_height_m: f64,
    /// Standard deviation of the terrain-height residual (m, > 0).
    pub sigma_m: f64,
}

/// What an update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateOutcome {
    /// False when the evidence collapsed and the density was left unchanged.
    pub applied: bool,
    /// `ln p(y | Y_{t−1})` (natural log of a density in 1/m); −∞ when not applied.
    pub log_evidence: f64,
    /// The largest log-likelihood over cells with mass, `m` above (≤ 0). Below about
    /// −12.5 (5σ) no cell explains the measurement well.
    pub max_log_likelihood: f64,
}

/// How the prediction's diffusion is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum DiffusionMethod {
    /// Separable passes for diagonal (in grid axes) covariances with kernels of at
    /// most [`AUTO_SEPARABLE_MAX_RADIUS`] taps per side; the FFT otherwise.
    #[default]
    Auto,
    /// Two 1-D passes (grid x then y). Errors for a correlated covariance.
    Separable,
    /// Zero-padded 2-D FFT convolution (any covariance).
    Fft,
    /// The literal O(N²) double sum of the paper's eq. 11; a test oracle for small
    /// grids (refused above [`MAX_DIRECT_CELLS`]).
    Direct,
}

/// The largest half-width (taps per side) for which `Auto` uses separable passes on
/// the CPU: the passes cost 2·(2r + 1) multiply-adds per cell against the FFT's
/// O(log N), so they win for short kernels only (DESIGN §3.2: up to about 20 taps).
pub const AUTO_SEPARABLE_MAX_RADIUS: usize = 20;
/// The largest grid the direct O(N²) prediction accepts.
pub const MAX_DIRECT_CELLS: usize = 20_000;

/// The moments of the density.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Moments {
    /// MMSE estimate (posterior mean), map frame (m).
    pub mean: [f64; 2],
    /// Covariance in the map frame (m²), `[[var_x, cov_xy], [cov_xy, var_y]]`.
    pub cov: [[f64; 2]; 2],
    /// Centre of the most probable cell, the maximum a posteriori (MAP) estimate on the
    /// grid (m, map frame). Named `mode`: "map" means the map frame everywhere else.
    pub mode: [f64; 2],
    /// Probability mass in the outer [`BORDER_CELLS`] rings of the grid.
    pub border_mass: f64,
    /// Backend-specific total of the unnormalised density (the CPU backend carries a
    /// scale factor instead of normalising; the GPU's f32 sum): diagnostic only, the
    /// other moments are normalised by it.
    pub mass: f64,
}

/// Width (cells) of the border ring whose mass [`Moments::border_mass`] reports.
pub const BORDER_CELLS: usize = 2;

/// What a backend computes on ([`Backend::kind`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum DeviceClass {
    /// The host's CPU: the f64 backend, or the f32 CPU ports of the shaders.
    Cpu,
    /// A GPU adapter other than a software one (discrete, integrated, virtual).
    HardwareGpu,
    /// A software GPU adapter that runs on the CPU (wgpu device type `Cpu`, e.g.
    /// lavapipe): correct, but slower than the CPU backend.
    SoftwareGpu,
}

impl std::fmt::Display for DeviceClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DeviceClass::Cpu => "cpu",
            DeviceClass::HardwareGpu => "hardware gpu",
            DeviceClass::SoftwareGpu => "software gpu",
        })
    }
}

/// The inputs of one [`Backend::predict`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Translation (m, map frame).
    pub shift: [f64; 2],
    /// Diffusion covariance (m², map frame).
    pub q: [[f64; 2]; 2],
    /// How the diffusion is computed.
    pub method: DiffusionMethod,
}

/// What [`Backend::run_step`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// The prediction's lost mass ([`Backend::predict`]), when one was run.
    pub lost: Option<f64>,
    /// The update's outcome ([`Backend::update`]), when a measurement was given.
    pub update: Option<UpdateOutcome>,
    /// The moments after both ([`Backend::estimate`]).
    pub moments: Moments,
}

/// A point-mass filter compute backend (see the module docs for the contract).
pub trait Backend: Send {
    /// Human-readable name, e.g. `cpu (f64, 2 threads)` or the GPU adapter's name.
    fn name(&self) -> String;
    /// What it computes on (typed; [`Backend::name`] is for people).
    fn kind(&self) -> DeviceClass;
    /// Sets the terrain (the DEM in its map frame). Called once per flight.
    fn set_terrain(&mut self, dem: Arc<Dem>) -> Result<()>;
    /// Replaces the grid and the density (cell masses, `grid.len()` values ≥ 0).
    fn set_density(&mut self, grid: Grid, density: &[f64]) -> Result<()>;
    /// The current grid.
    fn grid(&self) -> &Grid;
    /// Measurement update (log domain, max shift, normalised).
    fn update(&mut self, m: &Measurement) -> Result<UpdateOutcome>;
    /// Prediction: translate by `shift` (m, map frame), diffuse by `q` (m², map frame).
    /// Returns the mass lost over the border before renormalisation.
    fn predict(
        &mut self,
        shift: [f64; 2],
        q: [[f64; 2]; 2],
        method: DiffusionMethod,
    ) -> Result<f64>;
    /// Moments of the current density.
    fn estimate(&mut self) -> Result<Moments>;
    /// Resamples the density onto `grid`.
    fn regrid(&mut self, grid: Grid) -> Result<()>;
    /// The density as cell masses in flat-index order (tests and plots only).
    fn read_density(&mut self) -> Result<Vec<f64>>;

    /// One filter step's stages in order: `predict` (when given), `update` (when
    /// given), then `estimate`; the same results as calling the three methods, which
    /// is what the default does. A backend whose stages cost a round trip each (the
    /// GPU) runs them as one submission with one read-back.
    fn run_step(
        &mut self,
        prediction: Option<&Prediction>,
        measurement: Option<&Measurement>,
    ) -> Result<StepOutcome> {
        let lost = match prediction {
            Some(p) => Some(self.predict(p.shift, p.q, p.method)?),
            None => None,
        };
        let update = match measurement {
            Some(m) => Some(self.update(m)?),
            None => None,
        };
        Ok(StepOutcome {
            lost,
            update,
            moments: self.estimate()?,
        })
    }

    /// Share of the density's mass in cells whose centres lie outside ±`half_x` ×
    /// ±`half_y` (m) along the axes of `keep` around its centre, with half a cell
    /// (of the current grid) of slack: what a re-grid to that extent would drop. The
    /// default reads the density ([`mass_outside_of`]); the GPU reduces it on the
    /// device and reads back two floats.
    fn mass_outside(&mut self, keep: &Grid, half_x: f64, half_y: f64) -> Result<f64> {
        let g = *self.grid();
        let d = self.read_density()?;
        Ok(mass_outside_of(&g, &d, keep, half_x, half_y))
    }
}

/// [`Backend::mass_outside`] of density `d` on grid `g` (in f64): `out / total` with
/// `out` the mass of the cells whose centre's offset `(u, w)` from `keep`'s centre
/// along its axes has `|u| > half_x + ½ g.dx` or `|w| > half_y + ½ g.dy`; 0 for an
/// empty density.
pub fn mass_outside_of(g: &Grid, d: &[f64], keep: &Grid, half_x: f64, half_y: f64) -> f64 {
    let (sx, sy) = (half_x + 0.5 * g.dx, half_y + 0.5 * g.dy);
    let (mut total, mut out) = (0.0, 0.0);
    for (k, &v) in d.iter().enumerate() {
        total += v;
        let p = g.cell_to_map(k % g.nx, k / g.nx);
        let (u, w) = keep.map_to_offset(p[0], p[1]);
        if u.abs() > sx || w.abs() > sy {
            out += v;
        }
    }
    if total > 0.0 {
        out / total
    } else {
        0.0
    }
}

/// Checks a density for [`Backend::set_density`]: one value per cell, each finite and
/// ≥ 0 (the total is checked by the backend, which computes it anyway).
pub fn validate_density(grid: &Grid, density: &[f64]) -> Result<()> {
    if density.len() != grid.len() {
        return Err(crate::error::Error::invalid(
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
        return Err(crate::error::Error::invalid(
            "density",
            format!("cell {k} is {}: masses must be finite and ≥ 0", density[k]),
        ));
    }
    Ok(())
}

/// Checks [`Backend::predict`]'s inputs and returns the process noise in grid-cell
/// units (`Rᵀ Q R` divided by the spacings): a finite shift, and a finite, positive
/// semi-definite `q` (determinant ≥ −1e-9 · q_xx q_yy, the sensor log's tolerance).
pub fn noise_in_cells(grid: &Grid, shift: [f64; 2], q: [[f64; 2]; 2]) -> Result<[[f64; 2]; 2]> {
    use crate::error::Error;
    if !(shift[0].is_finite() && shift[1].is_finite()) {
        return Err(Error::invalid("prediction shift", format!("{shift:?}")));
    }
    let qg = grid.cov_to_grid(q);
    let (dx, dy) = (grid.dx, grid.dy);
    let c = [
        [qg[0][0] / (dx * dx), qg[0][1] / (dx * dy)],
        [qg[1][0] / (dx * dy), qg[1][1] / (dy * dy)],
    ];
    let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
    let finite = c.iter().flatten().all(|v| v.is_finite());
    let psd = c[0][0] >= 0.0 && c[1][1] >= 0.0 && det >= -1e-9 * (c[0][0] * c[1][1]).max(1e-300);
    if !(finite && psd) {
        return Err(Error::invalid(
            "process noise",
            format!("{q:?} m² is not a finite positive semi-definite covariance"),
        ));
    }
    Ok(c)
}

/// Checks a measurement for [`Backend::update`]: a finite height and a finite σ > 0.
pub fn validate_measurement(m: &Measurement) -> Result<()> {
    if !(m.sigma_m > 0.0 && m.sigma_m.is_finite() && m.terrain_height_m.is_finite()) {
        return Err(crate::error::Error::invalid(
            "measurement",
            format!(
                "height {} m, sigma {} m: must be finite, sigma > 0",
                m.terrain_height_m, m.sigma_m
            ),
        ));
    }
    Ok(())
}

/// Forwards every [`Backend`] method through one dereference.
macro_rules! forward_backend {
    () => {
        fn name(&self) -> String {
            (**self).name()
        }
        fn kind(&self) -> DeviceClass {
            (**self).kind()
        }
        fn set_terrain(&mut self, dem: Arc<Dem>) -> Result<()> {
            (**self).set_terrain(dem)
        }
        fn set_density(&mut self, grid: Grid, density: &[f64]) -> Result<()> {
            (**self).set_density(grid, density)
        }
        fn grid(&self) -> &Grid {
            (**self).grid()
        }
        fn update(&mut self, m: &Measurement) -> Result<UpdateOutcome> {
            (**self).update(m)
        }
        fn predict(
            &mut self,
            shift: [f64; 2],
            q: [[f64; 2]; 2],
            method: DiffusionMethod,
        ) -> Result<f64> {
            (**self).predict(shift, q, method)
        }
        fn estimate(&mut self) -> Result<Moments> {
            (**self).estimate()
        }
        fn regrid(&mut self, grid: Grid) -> Result<()> {
            (**self).regrid(grid)
        }
        fn read_density(&mut self) -> Result<Vec<f64>> {
            (**self).read_density()
        }
        fn run_step(
            &mut self,
            prediction: Option<&Prediction>,
            measurement: Option<&Measurement>,
        ) -> Result<StepOutcome> {
            (**self).run_step(prediction, measurement)
        }
        fn mass_outside(&mut self, keep: &Grid, half_x: f64, half_y: f64) -> Result<f64> {
            (**self).mass_outside(keep, half_x, half_y)
        }
    };
}

/// A backend borrowed mutably is a backend (lets tests keep ownership).
impl<B: Backend + ?Sized> Backend for &mut B {
    forward_backend!();
}

/// A boxed backend (what [`select`] returns) is a backend.
impl Backend for Box<dyn Backend> {
    forward_backend!();
}
