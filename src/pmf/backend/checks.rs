//! The input checks every backend runs before a stage: a density's cells, a
//! measurement, and a prediction's shift and process noise (returned in cell units).

use super::stages::Measurement;
use crate::error::Result;
use crate::pmf::grid::Grid;

/// Checks a density for [`Backend::set_density`](super::Backend::set_density): one
/// value per cell, each finite and ≥ 0 (the total is checked by the backend, which
/// computes it anyway).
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

/// Checks [`Backend::predict`](super::Backend::predict)'s inputs and returns the
/// process noise in grid-cell units (`Rᵀ Q R` divided by the spacings): a finite
/// shift, and a finite, positive semi-definite `q` (determinant ≥ −1e-9 · q_xx q_yy,
/// the sensor log's tolerance).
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

/// Checks a measurement for [`Backend::update`](super::Backend::update): a finite
/// height and a finite σ > 0.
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
