//! Filter configuration (TOML).
//!
//! ```toml
//! [prior]              # Gaussian prior at the first log row, map frame
//! x = 503060.0         # m (or lat/lon in degrees for geographic DEMs, not both)
//! y = 4101960.0
//! sigma_x = 100.0      # m, (0, 100000], default 100
//! sigma_y = 100.0      # m, (0, 100000], default 100
//! [grid]
//! spacing = 5.0        # m between grid points, (0, 10000], default 5
//! span_sigma = 5.0     # the grid covers ±span_sigma sigmas, [2, 10], default 5
//! max_cells = 4194304  # cap on grid cells, [9, 268435456], default 2048²
//! min_cells = 21       # fewest points per axis after re-gridding (odd), [7, 4097], default 21
//! regrid_border_mass = 0.001  # re-grid when this much mass is in the outer 2 rings, (0, 0.5]
//! diffusion = "auto"   # auto | separable | fft | direct
//! rotate = false       # re-grid along the covariance's principal axes
//! reacquire = true     # on a 5σ innovation for every cell, reset to twice the prior's spread
//!                      # around the estimate (recovers from locking onto a wrong mode)
//! [noise]
//! odometry_sigma = 3.0   # 1σ per axis of each step's dx, dy (m), [0, 1000], default 3
//!                        # (the cell-integrated kernel adds spacing²/12 per axis on top);
//!                        # added in quadrature to the log's q_xx, q_xy, q_yy when present
//! altimeter_sigma = 5.0  # 1σ of agl (m), [0.001, 1000], default 5
//! altimeter_bias = 0.7   # known agl bias (m), [−1000, 1000], default 0.7
//! map_sigma = 0.0        # DEM vertical error, added in quadrature (m), [0, 1000], default 0
//! [frame]                # optional, geographic DEMs only
//! origin_lat = 47.25     # origin of the local east/north frame (default: DEM centre)
//! origin_lon = 9.34
//! ```
//!
//! Every table and key is optional except the prior position. Unknown keys and values
//! out of range are errors naming the key (and the line, for syntax errors).

use crate::error::{Error, FormatKind, Location, Result};
use crate::pmf::backend::DiffusionMethod;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The whole filter configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    pub prior: PriorConfig,
    pub grid: GridConfig,
    pub noise: NoiseConfig,
    /// `[frame]`: the local east/north frame of a geographic DEM (optional).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<FrameConfig>,
}

/// `[frame]`: origin of the local east/north frame for geographic DEMs (default: the
/// DEM's centre). Positions in the log, the prior and the output are in this frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameConfig {
    /// Origin latitude (degrees), [−89.9, 89.9].
    pub origin_lat: f64,
    /// Origin longitude (degrees), [−360, 360].
    pub origin_lon: f64,
}

/// `[prior]`: the Gaussian prior at the first row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PriorConfig {
    /// Map-frame x of the prior mean (m).
    pub x: Option<f64>,
    /// Map-frame y of the prior mean (m).
    pub y: Option<f64>,
    /// Latitude of the prior mean (degrees; geographic DEMs, instead of x/y).
    pub lat: Option<f64>,
    /// Longitude of the prior mean (degrees).
    pub lon: Option<f64>,
    /// 1σ east (m).
    pub sigma_x: f64,
    /// 1σ north (m).
    pub sigma_y: f64,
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
    pub spacing: f64,
    pub span_sigma: f64,
    pub max_cells: u64,
    pub min_cells: usize,
    pub regrid_border_mass: f64,
    pub diffusion: DiffusionMethod,
    pub rotate: bool,
    pub reacquire: bool,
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
        }
    }
}

/// `[noise]`: sensor and process noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    pub odometry_sigma: f64,
    pub altimeter_sigma: f64,
    pub altimeter_bias: f64,
    pub map_sigma: f64,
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

impl NoiseConfig {
    /// σ of the terrain-height residual, `√(σ_alt² + σ_map²)` (m).
    pub fn measurement_sigma(&self) -> f64 {
        self.altimeter_sigma.hypot(self.map_sigma)
    }
}

/// 1-based line of a byte offset in `text`.
pub fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// Parses TOML into `T`, mapping syntax and type errors to a line of `path`.
pub fn parse_toml<T: serde::de::DeserializeOwned>(text: &str, path: &Path) -> Result<T> {
    toml::from_str(text).map_err(|e| {
        let at = e
            .span()
            .map(|s| Location::Line(line_of(text, s.start)))
            .unwrap_or(Location::Whole);
        Error::format(
            path,
            at,
            FormatKind::BadValue,
            e.message().trim().to_string(),
        )
    })
}

/// Checks `lo ≤ v ≤ hi` (or `lo < v` when `open_lo`), naming `key` in the error.
pub fn check_range(
    path: &Path,
    key: &str,
    v: f64,
    lo: f64,
    hi: f64,
    open_lo: bool,
    unit: &str,
) -> Result<()> {
    let ok = v.is_finite() && (if open_lo { v > lo } else { v >= lo }) && v <= hi;
    if ok {
        return Ok(());
    }
    let lb = if open_lo { "(" } else { "[" };
    Err(Error::format(
        path,
        Location::Key(key.into()),
        FormatKind::BadValue,
        format!("{v} is outside {lb}{lo}, {hi}] {unit}"),
    ))
}

impl FilterConfig {
    /// Reads and validates a configuration file.
    pub fn load(path: &Path) -> Result<FilterConfig> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let cfg: FilterConfig = parse_toml(&text, path)?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// Checks every range with keys prefixed by `prefix` in errors (e.g. `filter.` when
    /// the configuration is a scenario's `[filter]` table).
    pub fn validate_prefixed(&self, path: &Path, prefix: &str) -> Result<()> {
        self.validate(path).map_err(|e| match e {
            Error::Format {
                path,
                at: Location::Key(k),
                kind,
                detail,
            } => Error::Format {
                path,
                at: Location::Key(format!("{prefix}{k}")),
                kind,
                detail,
            },
            e => e,
        })
    }

    /// Checks every range; `path` is only used to name the source in errors.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let p = &self.prior;
        check_range(path, "prior.sigma_x", p.sigma_x, 0.0, 1e5, true, "m")?;
        check_range(path, "prior.sigma_y", p.sigma_y, 0.0, 1e5, true, "m")?;
        match (p.x, p.y, p.lat, p.lon) {
            (Some(x), Some(y), None, None) => {
                check_range(path, "prior.x", x, -1e8, 1e8, false, "m")?;
                check_range(path, "prior.y", y, -1e8, 1e8, false, "m")?;
            }
            (None, None, Some(lat), Some(lon)) => {
                check_range(path, "prior.lat", lat, -89.9, 89.9, false, "degrees")?;
                check_range(path, "prior.lon", lon, -360.0, 360.0, false, "degrees")?;
            }
            _ => {
                return Err(Error::format(
                    path,
                    Location::Key("prior".into()),
                    FormatKind::Missing,
                    "give the prior mean as x and y (map frame, m) or as lat and lon (degrees), not both",
                ))
            }
        }
        let g = &self.grid;
        check_range(path, "grid.spacing", g.spacing, 0.0, 1e4, true, "m")?;
        check_range(path, "grid.span_sigma", g.span_sigma, 2.0, 10.0, false, "")?;
        check_range(
            path,
            "grid.max_cells",
            g.max_cells as f64,
            9.0,
            268_435_456.0,
            false,
            "cells",
        )?;
        check_range(
            path,
            "grid.min_cells",
            g.min_cells as f64,
            7.0,
            4097.0,
            false,
            "points",
        )?;
        if g.min_cells.is_multiple_of(2) {
            return Err(Error::format(
                path,
                Location::Key("grid.min_cells".into()),
                FormatKind::BadValue,
                format!("{} must be odd", g.min_cells),
            ));
        }
        check_range(
            path,
            "grid.regrid_border_mass",
            g.regrid_border_mass,
            0.0,
            0.5,
            true,
            "",
        )?;
        if let Some(f) = &self.frame {
            check_range(
                path,
                "frame.origin_lat",
                f.origin_lat,
                -89.9,
                89.9,
                false,
                "degrees",
            )?;
            check_range(
                path,
                "frame.origin_lon",
                f.origin_lon,
                -360.0,
                360.0,
                false,
                "degrees",
            )?;
        }
        let n = &self.noise;
        check_range(
            path,
            "noise.odometry_sigma",
            n.odometry_sigma,
            0.0,
            1e3,
            false,
            "m",
        )?;
        check_range(
            path,
            "noise.altimeter_sigma",
            n.altimeter_sigma,
            1e-3,
            1e3,
            false,
            "m",
        )?;
        check_range(
            path,
            "noise.altimeter_bias",
            n.altimeter_bias,
            -1e3,
            1e3,
            false,
            "m",
        )?;
        check_range(path, "noise.map_sigma", n.map_sigma, 0.0, 1e3, false, "m")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_unknown_keys_and_ranges() {
        let p = Path::new("f.toml");
        let c: FilterConfig = parse_toml("[prior]\nx = 1.0\ny = 2.0\n", p).unwrap();
        c.validate(p).unwrap();
        assert_eq!(c.noise.altimeter_sigma, 5.0);
        assert_eq!(c.grid.spacing, 5.0);
        let e =
            parse_toml::<FilterConfig>("[prior]\nx = 1.0\n\n[noise]\nbogus = 1\n", p).unwrap_err();
        assert!(e.to_string().contains("line 5"), "{e}");
        assert!(e.to_string().contains("bogus"), "{e}");
        let c: FilterConfig = parse_toml(
            "[prior]\nx = 1.0\ny = 2.0\n[noise]\naltimeter_sigma = -1\n",
            p,
        )
        .unwrap();
        let e = c.validate(p).unwrap_err();
        assert!(e.to_string().contains("noise.altimeter_sigma"), "{e}");
        let c: FilterConfig = parse_toml("[prior]\nx = 1.0\n", p).unwrap();
        assert_eq!(
            c.validate(p).unwrap_err().format_kind(),
            Some(FormatKind::Missing)
        );
    }
}
