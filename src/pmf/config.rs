//! Filter configuration: the filter's tuning ([`FilterConfig`]: `[grid]`, `[noise]`),
//! the per-flight prior ([`Prior`]), and the replay file that holds both plus the
//! local frame ([`FilterFile`]).
//!
//! ```toml
//! [prior]              # Gaussian prior at the first log row, map frame
//! x = 503060.0         # m (or lat/lon in degrees for geographic DEMs, not both)
//! y = 4101960.0
//! sigma_x = 100.0      # m, (0, 100000], default 100
//! sigma_y = 100.0      # m, (0, 100000], default 100
//! [grid]
//! spacing = 5.0        # m between grid points, (0, 10000], default 5: the prior's
//!                      # spacing, and the coarsest an adaptive grid uses (max_cells permitting)
//! span_sigma = 5.0     # the grid covers ±span_sigma sigmas, [2, 10], default 5
//! max_cells = 4194304  # cap on grid cells, [9, 16777216], default 2048²
//! min_cells = 21       # fewest points per axis after re-gridding (odd), [7, 4097], default 21;
//!                      # min_cells² ≤ max_cells
//! regrid_border_mass = 0.001  # re-grid when this much mass is in the outer 2 rings, (0, 0.5]
//! diffusion = "auto"   # auto | separable | fft | direct
//! rotate = false       # re-grid along the covariance's principal axes
//! reacquire = true     # on a 5σ innovation for every cell, reset to twice the prior's spread
//!                      # around the estimate (recovers from locking onto a wrong mode)
//! adaptive = true      # the spacing follows the posterior: σ/sigma_cells per grid axis,
//!                      # within [min_spacing, spacing]; false keeps `spacing` throughout
//! sigma_cells = 8.0    # grid points per posterior σ when adaptive, [1, 50], default 8
//! min_spacing = 0.5    # finest adaptive spacing (m), [0.01, 10000] and ≤ spacing, default 0.5
//! [noise]
//! odometry_sigma = 3.0   # 1σ per axis of each step's dx, dy (m), [0, 1000], default 3
//!                        # (the cell-integrated kernel adds spacing²/12 per axis on top);
//!                        # added in quadrature to the log's q_xx, q_xy, q_yy when present
//! altimeter_sigma = 5.0  # 1σ of agl (m), [0.001, 1000], default 5
//! altimeter_bias = 0.7   # known agl bias (m), [−1000, 1000], default 0.7
//! map_sigma = 0.0        # DEM vertical error, added in quadrature (m), [0, 1000], default 0
//! [altimeter]            # faults beyond Gaussian noise (crate::pmf::altimetry)
//! offset_sigma = 50.0    # prior σ of the unknown offset between the altitude and the
//!                        # DEM datum (m), [0, 1000], default 0 = known (today's filter)
//! offset_walk = 0.1      # its random walk (m/√s), [0, 100], default 0
//! outlier_probability = 0.05  # share of readings that are not ground returns, [0, 0.5],
//!                        # default 0 = none
//! outlier_range = 60.0   # the broad component's width W (m), [1, 10000], default 60
//! outlier_one_sided = true  # broad component on [0, W] (short readings: canopy, roofs;
//!                        # default) or, false, on [−W, W]
//! [frame]                # optional, geographic DEMs only
//! origin_lat = 47.25     # origin of the local east/north frame (default: DEM centre)
//! origin_lon = 9.34
//! ```
//!
//! Every table and key is optional except the prior position. Unknown keys and values
//! out of range are errors naming the key (and the line, for syntax errors). Each range
//! is stated once, as a `Range` constant beside its field.

use crate::error::{Error, FormatKind, Location, Result};
use crate::pmf::backend::DiffusionMethod;
use crate::terrain::Dem;
use crate::toml_input::{parse_toml, prefix_key, Range};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The filter's tuning: grid geometry and re-gridding, and the noise model. The same
/// for every flight of a scenario; the per-flight part is the [`Prior`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    pub grid: GridConfig,
    pub noise: NoiseConfig,
    /// `[altimeter]`: offset and outliers (left out of serialisations at its default,
    /// so that every output of a default configuration is unchanged).
    #[serde(skip_serializing_if = "AltimeterConfig::is_default")]
    pub altimeter: AltimeterConfig,
}

/// The Gaussian prior of one flight: mean and per-axis 1σ, map frame (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Prior {
    /// Mean (m, map frame).
    pub mean: [f64; 2],
    /// 1σ east and north (m), each in [`PriorConfig::SIGMA`].
    pub sigma: [f64; 2],
}

/// The filter file of `vtrn replay` (`[prior]`, `[grid]`, `[noise]`, `[frame]`), and the
/// `[filter]` table of a scenario (which gives only the prior's sigmas: its mean is
/// drawn per run, and its frame is the terrain's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct FilterFile {
    pub prior: PriorConfig,
    pub grid: GridConfig,
    pub noise: NoiseConfig,
    /// `[altimeter]` (see [`FilterConfig::altimeter`]).
    #[serde(skip_serializing_if = "AltimeterConfig::is_default")]
    pub altimeter: AltimeterConfig,
    /// `[frame]`: the local east/north frame of a geographic DEM (optional).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<FrameConfig>,
}

/// `[frame]`: origin of the local east/north frame for geographic DEMs (default: the
/// DEM's centre). Positions in the log, the prior and the output are in this frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameConfig {
    /// Origin latitude (degrees), [`FrameConfig::LAT`].
    pub origin_lat: f64,
    /// Origin longitude (degrees), [`FrameConfig::LON`].
    pub origin_lon: f64,
}

impl FrameConfig {
    /// Latitudes of a local frame: the east/north tangent frame degenerates at the poles.
    pub const LAT: Range = Range::closed(-89.9, 89.9, "degrees");
    /// Longitudes: one turn either way of the meridian.
    pub const LON: Range = Range::closed(-360.0, 360.0, "degrees");
}

/// `[prior]`: the Gaussian prior at the first row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PriorConfig {
    /// Map-frame x of the prior mean (m), [`PriorConfig::XY`].
    pub x: Option<f64>,
    /// Map-frame y of the prior mean (m), [`PriorConfig::XY`].
    pub y: Option<f64>,
    /// Latitude of the prior mean (degrees; geographic DEMs, instead of x/y),
    /// [`FrameConfig::LAT`].
    pub lat: Option<f64>,
    /// Longitude of the prior mean (degrees), [`FrameConfig::LON`].
    pub lon: Option<f64>,
    /// 1σ east (m), [`PriorConfig::SIGMA`], default 100.
    pub sigma_x: f64,
    /// 1σ north (m), [`PriorConfig::SIGMA`], default 100.
    pub sigma_y: f64,
}

impl PriorConfig {
    /// Prior sigmas: at least 1 mm (below, 1/σ² overflows the PCRB; no fix is that
    /// good), at most 100 km (a fix worse than that is no fix).
    pub const SIGMA: Range = Range::closed(1e-3, 1e5, "m");
    /// Map coordinates of the prior mean: ±1e8 m holds any projected coordinate on Earth.
    pub const XY: Range = Range::closed(-1e8, 1e8, "m");
}

impl Default for PriorConfig {
    fn default() -> Self {
        PriorConfig {
            x: None,
            y: None,
            lat: None,
            lon: None,
            sigma_x: 100.0,
            sigma_y: 100.0,
        }
    }
}

/// `[grid]`: grid geometry and re-gridding.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GridConfig {
    /// Distance between grid points (m), [`GridConfig::SPACING`], default 5.
    pub spacing: f64,
    /// The grid covers ±`span_sigma` standard deviations, [`GridConfig::SPAN_SIGMA`],
    /// default 5.
    pub span_sigma: f64,
    /// Cap on grid cells, [`GridConfig::MAX_CELLS`], default 2048².
    pub max_cells: u64,
    /// Fewest points per axis after re-gridding (odd), [`GridConfig::MIN_CELLS`],
    /// default 21.
    pub min_cells: usize,
    /// Re-grid when this much mass is in the outer 2 rings,
    /// [`GridConfig::REGRID_BORDER_MASS`], default 1e-3.
    pub regrid_border_mass: f64,
    /// How the prediction diffuses (default `auto`).
    pub diffusion: DiffusionMethod,
    /// Re-grid along the covariance's principal axes (default false).
    pub rotate: bool,
    /// Re-acquire after a 5σ innovation for every cell (default true).
    pub reacquire: bool,
    /// Let the spacing follow the posterior (default true): at each re-grid the spacing
    /// along each grid axis becomes that axis's posterior σ divided by `sigma_cells`,
    /// clamped to [`min_spacing`, `spacing`] (see [`crate::pmf::filter`]).
    ///
    /// [`min_spacing`]: GridConfig::min_spacing
    /// [`spacing`]: GridConfig::spacing
    pub adaptive: bool,
    /// Grid points per posterior σ when `adaptive`, [`GridConfig::SIGMA_CELLS`],
    /// default 8.
    pub sigma_cells: f64,
    /// Finest spacing an adaptive grid refines to (m), [`GridConfig::MIN_SPACING`],
    /// default 0.5; at most `spacing`.
    pub min_spacing: f64,
}

impl GridConfig {
    /// Grid spacing: positive, at most 10 km (coarser than any DEM worth filtering on).
    pub const SPACING: Range = Range::above(0.0, 1e4, "m");
    /// Span in sigmas: below 2σ the grid cuts off real mass, above 10σ it only costs.
    pub const SPAN_SIGMA: Range = Range::closed(2.0, 10.0, "");
    /// Grid cells: at least 3 × 3; at most 2²⁴ = 4096² (the CPU backend holds about
    /// [`crate::pmf::filter::BYTES_PER_CELL`] bytes per cell, 1 GiB at the maximum; a
    /// GPU's f32 density, 64 MiB, fits the WebGPU default 128 MiB storage binding).
    pub const MAX_CELLS: Range = Range::closed(9.0, 16_777_216.0, "cells");
    /// Points per axis after a re-grid: at least 7 (the 2 border rings and a core),
    /// at most 4097.
    pub const MIN_CELLS: Range = Range::closed(7.0, 4097.0, "points");
    /// Border mass that triggers a re-grid: positive, at most half the mass.
    pub const REGRID_BORDER_MASS: Range = Range::above(0.0, 0.5, "");
    /// Points per σ of an adaptive grid: at least 1 (coarser blurs the posterior by
    /// more than its own width), at most 50 (beyond, only the cost grows).
    pub const SIGMA_CELLS: Range = Range::closed(1.0, 50.0, "");
    /// Finest adaptive spacing: 1 cm up to 10 km (and never above `spacing`).
    pub const MIN_SPACING: Range = Range::closed(0.01, 1e4, "m");
}

impl Default for GridConfig {
    fn default() -> Self {
        GridConfig {
            spacing: 5.0,
            span_sigma: 5.0,
            max_cells: 2048 * 2048,
            min_cells: 21,
            regrid_border_mass: 1e-3,
            diffusion: DiffusionMethod::Auto,
            rotate: false,
            reacquire: true,
            adaptive: true,
            sigma_cells: 8.0,
            min_spacing: 0.5,
        }
    }
}

/// `[noise]`: sensor and process noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    /// 1σ per axis of each step's odometry (m), [`NoiseConfig::ODOMETRY_SIGMA`],
    /// default 3; added in quadrature to the log's covariance.
    pub odometry_sigma: f64,
    /// 1σ of the radar altimeter (m), [`NoiseConfig::ALTIMETER_SIGMA`], default 5.
    pub altimeter_sigma: f64,
    /// Known altimeter bias (m), [`NoiseConfig::ALTIMETER_BIAS`], default 0.7.
    pub altimeter_bias: f64,
    /// DEM vertical error, added in quadrature (m), [`NoiseConfig::MAP_SIGMA`],
    /// default 0.
    pub map_sigma: f64,
}

impl NoiseConfig {
    /// Odometry σ per step: none up to 1 km.
    pub const ODOMETRY_SIGMA: Range = Range::closed(0.0, 1e3, "m");
    /// Altimeter σ: at least 1 mm (the log-likelihood divides by σ²), at most 1 km.
    pub const ALTIMETER_SIGMA: Range = Range::closed(1e-3, 1e3, "m");
    /// Altimeter bias: ±1 km.
    pub const ALTIMETER_BIAS: Range = Range::closed(-1e3, 1e3, "m");
    /// Map σ: none up to 1 km.
    pub const MAP_SIGMA: Range = Range::closed(0.0, 1e3, "m");

    /// σ of the terrain-height residual, `√(σ_alt² + σ_map²)` (m).
    pub fn measurement_sigma(&self) -> f64 {
        self.altimeter_sigma.hypot(self.map_sigma)
    }
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig {
            odometry_sigma: 3.0,
            altimeter_sigma: 5.0,
            altimeter_bias: 0.7,
            map_sigma: 0.0,
        }
    }
}

/// `[altimeter]`: the altimeter's faults beyond Gaussian noise
/// ([`crate::pmf::altimetry`]). The defaults are today's filter, byte for byte.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AltimeterConfig {
    /// Prior σ of the offset between the altitude and the DEM datum (m),
    /// [`AltimeterConfig::OFFSET_SIGMA`], default 0 (known: no offset state).
    pub offset_sigma: f64,
    /// The offset's random walk (m/√s), [`AltimeterConfig::OFFSET_WALK`], default 0;
    /// only with `offset_sigma > 0`.
    pub offset_walk: f64,
    /// Share of readings that are not ground returns, [`AltimeterConfig::OUTLIER`],
    /// default 0 (Gaussian likelihood).
    pub outlier_probability: f64,
    /// Width `W` of the broad component (m), [`AltimeterConfig::OUTLIER_RANGE`],
    /// default 60.
    pub outlier_range: f64,
    /// Broad component on `[0, W]` (short readings only; default true) or `[−W, W]`.
    pub outlier_one_sided: bool,
}

impl AltimeterConfig {
    /// Offset prior σ: none (known) up to 1 km.
    pub const OFFSET_SIGMA: Range = Range::closed(0.0, 1e3, "m");
    /// Offset random walk: none up to 100 m/√s.
    pub const OFFSET_WALK: Range = Range::closed(0.0, 100.0, "m/√s");
    /// Outlier share: none up to half the readings (beyond, the outliers are the signal).
    pub const OUTLIER: Range = Range::closed(0.0, 0.5, "");
    /// Broad component's width: 1 m up to 10 km.
    pub const OUTLIER_RANGE: Range = Range::closed(1.0, 1e4, "m");

    /// Whether this is the default (today's filter).
    pub fn is_default(&self) -> bool {
        *self == AltimeterConfig::default()
    }

    /// Whether the offset is estimated.
    pub fn estimates_offset(&self) -> bool {
        self.offset_sigma > 0.0
    }

    fn validate(&self, path: &Path) -> Result<()> {
        Self::OFFSET_SIGMA.check(path, "altimeter.offset_sigma", self.offset_sigma)?;
        Self::OFFSET_WALK.check(path, "altimeter.offset_walk", self.offset_walk)?;
        Self::OUTLIER.check(
            path,
            "altimeter.outlier_probability",
            self.outlier_probability,
        )?;
        Self::OUTLIER_RANGE.check(path, "altimeter.outlier_range", self.outlier_range)?;
        if self.offset_walk > 0.0 && self.offset_sigma == 0.0 {
            return Err(Error::format(
                path,
                Location::Key("altimeter.offset_walk".into()),
                FormatKind::BadValue,
                "a random walk needs an estimated offset: give altimeter.offset_sigma > 0",
            ));
        }
        Ok(())
    }
}

impl Default for AltimeterConfig {
    fn default() -> Self {
        AltimeterConfig {
            offset_sigma: 0.0,
            offset_walk: 0.0,
            outlier_probability: 0.0,
            outlier_range: 60.0,
            outlier_one_sided: true,
        }
    }
}

impl FilterConfig {
    /// Checks every range of `[grid]`, `[noise]` and `[altimeter]`; `path` only names the source in
    /// errors.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let g = &self.grid;
        GridConfig::SPACING.check(path, "grid.spacing", g.spacing)?;
        GridConfig::SPAN_SIGMA.check(path, "grid.span_sigma", g.span_sigma)?;
        GridConfig::MAX_CELLS.check(path, "grid.max_cells", g.max_cells as f64)?;
        GridConfig::MIN_CELLS.check(path, "grid.min_cells", g.min_cells as f64)?;
        if g.min_cells.is_multiple_of(2) {
            return Err(Error::format(
                path,
                Location::Key("grid.min_cells".into()),
                FormatKind::BadValue,
                format!("{} must be odd", g.min_cells),
            ));
        }
        if (g.min_cells as u64).saturating_mul(g.min_cells as u64) > g.max_cells {
            return Err(Error::format(
                path,
                Location::Key("grid.min_cells".into()),
                FormatKind::BadValue,
                format!(
                    "{} points per axis need {} cells per grid, more than grid.max_cells = {}",
                    g.min_cells,
                    (g.min_cells as u64).pow(2),
                    g.max_cells
                ),
            ));
        }
        GridConfig::REGRID_BORDER_MASS.check(
            path,
            "grid.regrid_border_mass",
            g.regrid_border_mass,
        )?;
        GridConfig::SIGMA_CELLS.check(path, "grid.sigma_cells", g.sigma_cells)?;
        GridConfig::MIN_SPACING.check(path, "grid.min_spacing", g.min_spacing)?;
        if g.min_spacing > g.spacing {
            return Err(Error::format(
                path,
                Location::Key("grid.min_spacing".into()),
                FormatKind::BadValue,
                format!(
                    "{} m is coarser than grid.spacing = {} m: the finest spacing must not exceed the coarsest",
                    g.min_spacing, g.spacing
                ),
            ));
        }
        let n = &self.noise;
        NoiseConfig::ODOMETRY_SIGMA.check(path, "noise.odometry_sigma", n.odometry_sigma)?;
        NoiseConfig::ALTIMETER_SIGMA.check(path, "noise.altimeter_sigma", n.altimeter_sigma)?;
        NoiseConfig::ALTIMETER_BIAS.check(path, "noise.altimeter_bias", n.altimeter_bias)?;
        NoiseConfig::MAP_SIGMA.check(path, "noise.map_sigma", n.map_sigma)?;
        self.altimeter.validate(path)
    }
}

/// Rough CPU cost of one filter step per grid cell (s) on a 2-core AVX2 machine
/// (`vtrn bench --grid 4096`: 127 ms for 16.8 M cells; 7.5 ms at 1024²), for the
/// warnings below.
const STEP_SECONDS_PER_CELL: f64 = 7.5e-9;
/// Steps slower than this (s) are warned about before a run starts (a 1000-step
/// flight then takes more than 100 s).
const SLOW_STEP_S: f64 = 0.1;

impl FilterConfig {
    /// Warnings for legal but slow configurations, each with the expected cost per
    /// step: a `grid.min_cells` that keeps every grid huge, or process noise so wide
    /// (against the grid spacing) that the grid must grow to `grid.max_cells`.
    /// `prior_sigma` (m) sizes the first grid. Empty when nothing is slow.
    pub fn slow_warnings(&self, prior_sigma: [f64; 2]) -> Vec<String> {
        let g = &self.grid;
        let cost = |cells: f64| cells * STEP_SECONDS_PER_CELL;
        let mut w = Vec::new();
        let floor = (g.min_cells as f64).powi(2).min(g.max_cells as f64);
        if cost(floor) > SLOW_STEP_S {
            w.push(format!(
                "grid.min_cells = {} keeps every grid at {:.1} M cells or more: about {:.1} s per filter step on the CPU",
                g.min_cells,
                floor / 1e6,
                cost(floor)
            ));
        }
        let odo = self.noise.odometry_sigma;
        w.extend(self.noise_warning(prior_sigma, odo, &format!("noise.odometry_sigma = {odo} m")));
        w
    }

    /// The warning of [`FilterConfig::slow_warnings`] for a sensor log whose per-step
    /// covariances reach `step_sigma_m` (m, the largest axis of its `q_xx, q_xy, q_yy`):
    /// the filter diffuses by `√(step_sigma² + odometry_sigma²)` and its grid grows with
    /// it. Empty when that is not slow, or when `noise.odometry_sigma` alone already is
    /// (then [`FilterConfig::slow_warnings`] says so).
    pub fn step_noise_warnings(&self, prior_sigma: [f64; 2], step_sigma_m: f64) -> Vec<String> {
        let odo = self.noise.odometry_sigma;
        if self.noise_warning(prior_sigma, odo, "").is_some()
            || step_sigma_m.is_nan()
            || step_sigma_m <= 0.0
        {
            return Vec::new();
        }
        let what = format!(
            "the log's step covariance (σ up to {step_sigma_m:.0} m from q_xx, q_xy, q_yy) and noise.odometry_sigma = {odo} m"
        );
        self.noise_warning(prior_sigma, step_sigma_m.hypot(odo), &what)
            .into_iter()
            .collect()
    }

    /// The slow-noise warning for a step noise of `odo` (m, 1σ) that `what` names; `None`
    /// when not slow, or when the prior alone needs more than `grid.max_cells` (the prior
    /// grid is then refused with its own error, which a warning would contradict).
    fn noise_warning(&self, prior_sigma: [f64; 2], odo: f64, what: &str) -> Option<String> {
        let g = &self.grid;
        let cost = |cells: f64| cells * STEP_SECONDS_PER_CELL;
        // The grid must span the prior and, after each step, the process noise.
        let span = |s: f64| 2.0 * g.span_sigma * s.hypot(odo) / g.spacing + 1.0;
        let prior_only = |s: f64| 2.0 * g.span_sigma * s / g.spacing + 1.0;
        if prior_only(prior_sigma[0]) * prior_only(prior_sigma[1]) > g.max_cells as f64 {
            return None;
        }
        let cells = (span(prior_sigma[0]) * span(prior_sigma[1])).min(g.max_cells as f64);
        let kernel_cells = kernel_cells_per_sigma(odo / g.spacing);
        if !(cost(cells) > SLOW_STEP_S || kernel_cells > 1000.0) {
            return None;
        }
        Some(format!(
            "a prior of {:.0} × {:.0} m with {what} on a {} m grid needs about {:.1} M cells{}: about {:.1} s per filter step on the CPU (coarser grid.spacing or a smaller grid.max_cells is faster)",
            prior_sigma[0],
            prior_sigma[1],
            g.spacing,
            cells / 1e6,
            if kernel_cells > 1000.0 {
                format!(" and a diffusion kernel ±{kernel_cells:.0} cells wide")
            } else {
                String::new()
            },
            if kernel_cells > 1000.0 {
                fft_cost(cells, kernel_cells)
            } else {
                cost(cells)
            }
        ))
    }
}

/// Rough cost (s) of one FFT prediction of a grid of `cells` with a kernel `r` cells
/// wide each side: three complex transforms of the padded grid at ~7 ns per point and
/// log₂ level (measured: σ = 1000 m on 4 M cells took 10 s per step).
fn fft_cost(cells: f64, r: f64) -> f64 {
    let padded = (cells.sqrt() + r).powi(2);
    padded * 3.0 * padded.log2() * 7e-9
}

/// Half-width (cells) of the diffusion kernel of a standard deviation of `s` cells.
fn kernel_cells_per_sigma(s: f64) -> f64 {
    crate::pmf::kernel::KERNEL_SIGMAS * s
}

impl PriorConfig {
    /// Checks the sigmas; `path` only names the source in errors.
    pub fn validate_sigmas(&self, path: &Path) -> Result<()> {
        PriorConfig::SIGMA.check(path, "prior.sigma_x", self.sigma_x)?;
        PriorConfig::SIGMA.check(path, "prior.sigma_y", self.sigma_y)
    }

    /// Whether any part of the mean (x, y, lat, lon) is given.
    pub fn has_mean(&self) -> bool {
        self.x.is_some() || self.y.is_some() || self.lat.is_some() || self.lon.is_some()
    }

    /// Checks the sigmas and that the mean is given once, as x and y or as lat and
    /// lon, in range.
    pub fn validate(&self, path: &Path) -> Result<()> {
        self.validate_sigmas(path)?;
        match (self.x, self.y, self.lat, self.lon) {
            (Some(x), Some(y), None, None) => {
                PriorConfig::XY.check(path, "prior.x", x)?;
                PriorConfig::XY.check(path, "prior.y", y)
            }
            (None, None, Some(lat), Some(lon)) => {
                FrameConfig::LAT.check(path, "prior.lat", lat)?;
                FrameConfig::LON.check(path, "prior.lon", lon)
            }
            _ => Err(Error::format(
                path,
                Location::Key("prior".into()),
                FormatKind::Missing,
                "give the prior mean as x and y (map frame, m) or as lat and lon (degrees), not both",
            )),
        }
    }

    /// The prior of a flight whose mean is `mean` (map frame, m), with these sigmas.
    pub fn at(&self, mean: [f64; 2]) -> Prior {
        Prior {
            mean,
            sigma: [self.sigma_x, self.sigma_y],
        }
    }

    /// The prior mean in the map frame: `x, y`, or `lat, lon` converted with the DEM's
    /// local frame (geographic DEMs only).
    pub fn mean_on(&self, dem: &Dem) -> Result<[f64; 2]> {
        match (self.x, self.y, self.lat, self.lon) {
            (Some(x), Some(y), _, _) => Ok([x, y]),
            (_, _, Some(lat), Some(lon)) => match dem.frame() {
                Some(f) => {
                    let (e, n) = f.to_local(lat, lon);
                    Ok([e, n])
                }
                None => Err(Error::invalid(
                    "prior",
                    "lat/lon needs a geographic DEM; give x and y in the DEM's map units",
                )),
            },
            _ => Err(Error::invalid(
                "prior",
                "no prior position (x, y or lat, lon)",
            )),
        }
    }
}

impl FilterFile {
    /// Reads and validates a filter file (the prior mean is required).
    pub fn load(path: &Path) -> Result<FilterFile> {
        let text = crate::fsio::read_text(path)?;
        let f: FilterFile = parse_toml(&text, path)?;
        f.validate(path)?;
        Ok(f)
    }

    /// Checks every range, the prior mean included.
    pub fn validate(&self, path: &Path) -> Result<()> {
        self.prior.validate(path)?;
        self.tuning().validate(path)?;
        if let Some(f) = &self.frame {
            FrameConfig::LAT.check(path, "frame.origin_lat", f.origin_lat)?;
            FrameConfig::LON.check(path, "frame.origin_lon", f.origin_lon)?;
        }
        Ok(())
    }

    /// Checks the tuning and the prior's sigmas with keys prefixed by `prefix` (a
    /// scenario's `filter.`); the mean and frame are the caller's to forbid or check.
    pub fn validate_tuning_prefixed(&self, path: &Path, prefix: &str) -> Result<()> {
        self.prior
            .validate_sigmas(path)
            .and_then(|()| self.tuning().validate(path))
            .map_err(|e| prefix_key(e, prefix))
    }

    /// The tuning part (`[grid]`, `[noise]`, `[altimeter]`).
    pub fn tuning(&self) -> FilterConfig {
        FilterConfig {
            grid: self.grid.clone(),
            noise: self.noise.clone(),
            altimeter: self.altimeter.clone(),
        }
    }

    /// [`FilterConfig::slow_warnings`] for this file's tuning and prior sigmas.
    pub fn slow_warnings(&self) -> Vec<String> {
        self.tuning()
            .slow_warnings([self.prior.sigma_x, self.prior.sigma_y])
    }

    /// The prior on `dem` (its mean converted from lat/lon when given so).
    pub fn prior_on(&self, dem: &Dem) -> Result<Prior> {
        Ok(self.prior.at(self.prior.mean_on(dem)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toml_input::parse_toml;

    #[test]
    fn defaults_unknown_keys_and_ranges() {
        let p = Path::new("f.toml");
        let c: FilterFile = parse_toml("[prior]\nx = 1.0\ny = 2.0\n", p).unwrap();
        c.validate(p).unwrap();
        assert_eq!(c.noise.altimeter_sigma, 5.0);
        assert_eq!(c.grid.spacing, 5.0);
        let e =
            parse_toml::<FilterFile>("[prior]\nx = 1.0\n\n[noise]\nbogus = 1\n", p).unwrap_err();
        assert!(e.to_string().contains("line 5"), "{e}");
        assert!(e.to_string().contains("bogus"), "{e}");
        let c: FilterFile = parse_toml(
            "[prior]\nx = 1.0\ny = 2.0\n[noise]\naltimeter_sigma = -1\n",
            p,
        )
        .unwrap();
        let e = c.validate(p).unwrap_err();
        assert!(e.to_string().contains("noise.altimeter_sigma"), "{e}");
        let c: FilterFile = parse_toml("[prior]\nx = 1.0\n", p).unwrap();
        assert_eq!(
            c.validate(p).unwrap_err().format_kind(),
            Some(FormatKind::Missing)
        );
    }
}
