//! Grid geometry of the point-mass filter.
//!
//! A [`Grid`] is a centre, two spacings, two **odd** point counts and an optional
//! rotation. Cell (i, j) (i along the grid's x axis, j along its y axis, both 0-based)
//! has grid-axis offsets from the centre
//!
//! ```text
//! u = (i − (nx−1)/2)·dx,   v = (j − (ny−1)/2)·dy            (metres)
//! map = centre + R(θ)·[u, v],   R(θ) = [[cos θ, −sin θ], [sin θ, cos θ]]
//! ```
//!
//! with θ the angle of the grid's x axis from east, counter-clockwise. The centre cell
//! sits exactly on `centre`. The flat index is `k = j·nx + i` (row j contiguous); j = 0
//! is the southern row of an unrotated grid. Translating the grid (the prediction's
//! `x + u_t`) only moves `centre`: exact and free.

use crate::error::{Error, Result};
use crate::terrain::Dem;
use serde::Serialize;

/// The geometry of a point-mass grid (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Grid {
    /// Points along the grid x axis (odd, ≥ 3).
    pub nx: usize,
    /// Points along the grid y axis (odd, ≥ 3).
    pub ny: usize,
    /// Spacing along the grid x axis (m, > 0).
    pub dx: f64,
    /// Spacing along the grid y axis (m, > 0).
    pub dy: f64,
    /// Map coordinates of the centre cell (m).
    pub center: [f64; 2],
    /// Angle of the grid x axis from east, counter-clockwise (radians).
    pub rotation_rad: f64,
}

impl Grid {
    /// A validated grid. Errors when a count is even or < 3, a spacing is not finite
    /// and positive, or the centre or rotation is not finite.
    pub fn new(
        nx: usize,
        ny: usize,
        dx: f64,
        dy: f64,
        center: [f64; 2],
        rotation_rad: f64,
    ) -> Result<Grid> {
        if nx < 3 || ny < 3 || nx.is_multiple_of(2) || ny.is_multiple_of(2) {
            return Err(Error::invalid(
                "grid shape",
                format!("{nx}×{ny}: point counts must be odd and ≥ 3"),
            ));
        }
        if !(dx > 0.0 && dy > 0.0 && dx.is_finite() && dy.is_finite()) {
            return Err(Error::invalid(
                "grid spacing",
                format!("{dx} × {dy} m: must be finite and > 0"),
            ));
        }
        if !(center[0].is_finite() && center[1].is_finite() && rotation_rad.is_finite()) {
            return Err(Error::invalid(
                "grid centre",
                format!("{center:?}, rotation {rotation_rad}: must be finite"),
            ));
        }
        Ok(Grid {
            nx,
            ny,
            dx,
            dy,
            center,
            rotation_rad,
        })
    }

    /// The smallest odd point count covering ±`half_span` at `spacing` (at least 3).
    pub fn odd_count(half_span: f64, spacing: f64) -> u64 {
        let h = (half_span / spacing).ceil().max(1.0);
        if h.is_finite() && h < 1e12 {
            2 * h as u64 + 1
        } else {
            u64::MAX
        }
    }

    /// An unrotated grid centred on `center` covering ±`half_x` × ±`half_y` metres at
    /// `spacing`, refusing before any allocation when it would exceed `max_cells`.
    pub fn covering(
        center: [f64; 2],
        half_x: f64,
        half_y: f64,
        spacing: f64,
        max_cells: u64,
    ) -> Result<Grid> {
        if !(spacing > 0.0 && spacing.is_finite()) {
            return Err(Error::invalid(
                "grid spacing",
                format!("{spacing}: must be > 0"),
            ));
        }
        let nx = Self::odd_count(half_x, spacing);
        let ny = Self::odd_count(half_y, spacing);
        let cells = nx.saturating_mul(ny);
        if cells > max_cells {
            return Err(Error::TooLarge {
                what: format!(
                    "a grid of ±{half_x:.1} m × ±{half_y:.1} m at {spacing} m spacing ({nx}×{ny})"
                ),
                needed: cells,
                limit: max_cells,
                hint: "increase grid.spacing, reduce grid.span_sigma or the prior sigmas, or raise grid.max_cells".into(),
            });
        }
        Grid::new(nx as usize, ny as usize, spacing, spacing, center, 0.0)
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    /// Always false (a grid has at least 9 cells); for clippy's sake.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Half counts ((nx−1)/2, (ny−1)/2).
    pub fn half(&self) -> (usize, usize) {
        ((self.nx - 1) / 2, (self.ny - 1) / 2)
    }

    /// Area of one cell (m²).
    pub fn cell_area(&self) -> f64 {
        self.dx * self.dy
    }

    /// Unit vectors of the grid x and y axes in the map frame.
    pub fn axes(&self) -> ([f64; 2], [f64; 2]) {
        let (s, c) = self.rotation_rad.sin_cos();
        ([c, s], [-s, c])
    }

    /// Grid-axis offset (u, v) of cell (i, j) from the centre (m).
    #[inline]
    pub fn offset(&self, i: usize, j: usize) -> (f64, f64) {
        let (hx, hy) = self.half();
        (
            (i as f64 - hx as f64) * self.dx,
            (j as f64 - hy as f64) * self.dy,
        )
    }

    /// Map point of a grid-axis offset (u, v).
    #[inline]
    pub fn offset_to_map(&self, u: f64, v: f64) -> [f64; 2] {
        let (ex, ey) = self.axes();
        [
            self.center[0] + u * ex[0] + v * ey[0],
            self.center[1] + u * ex[1] + v * ey[1],
        ]
    }

    /// Grid-axis offset (u, v) of a map point.
    #[inline]
    pub fn map_to_offset(&self, x: f64, y: f64) -> (f64, f64) {
        let (ex, ey) = self.axes();
        let (rx, ry) = (x - self.center[0], y - self.center[1]);
        (rx * ex[0] + ry * ex[1], rx * ey[0] + ry * ey[1])
    }

    /// Map point of cell (i, j).
    #[inline]
    pub fn cell_to_map(&self, i: usize, j: usize) -> [f64; 2] {
        let (u, v) = self.offset(i, j);
        self.offset_to_map(u, v)
    }

    /// Fractional cell index (i, j) of a map point (may be outside the grid).
    #[inline]
    pub fn map_to_cell(&self, x: f64, y: f64) -> (f64, f64) {
        let (u, v) = self.map_to_offset(x, y);
        let (hx, hy) = self.half();
        (u / self.dx + hx as f64, v / self.dy + hy as f64)
    }

    /// The same grid moved by `shift` (m, map frame).
    pub fn translated(&self, shift: [f64; 2]) -> Grid {
        Grid {
            center: [self.center[0] + shift[0], self.center[1] + shift[1]],
            ..*self
        }
    }

    /// Rotates a map-frame covariance into grid axes: `Rᵀ Q R`.
    pub fn cov_to_grid(&self, q: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
        rotate_cov(q, -self.rotation_rad)
    }

    /// Rotates a grid-axis covariance into the map frame: `R C Rᵀ`.
    pub fn cov_to_map(&self, c: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
        rotate_cov(c, self.rotation_rad)
    }
}

/// `R(θ) C R(θ)ᵀ` for a symmetric 2×2 `C`.
pub fn rotate_cov(c: [[f64; 2]; 2], theta: f64) -> [[f64; 2]; 2] {
    let (s, co) = theta.sin_cos();
    let r = [[co, -s], [s, co]];
    let mut rc = [[0.0; 2]; 2];
    for a in 0..2 {
        for b in 0..2 {
            rc[a][b] = r[a][0] * c[0][b] + r[a][1] * c[1][b];
        }
    }
    let mut out = [[0.0; 2]; 2];
    for a in 0..2 {
        for b in 0..2 {
            out[a][b] = rc[a][0] * r[b][0] + rc[a][1] * r[b][1];
        }
    }
    out
}

/// Per-cell affine map of `grid` into `dem` grid coordinates, `[c0, ci, cj, r0, ri, rj]`:
/// cell (i, j) lies at DEM column `c0 + i·ci + j·cj` and row `r0 + i·ri + j·rj`.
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_cells_and_rotation() {
        let g = Grid::new(5, 7, 2.0, 3.0, [100.0, 200.0], 0.3).unwrap();
        let p = g.cell_to_map(2, 3);
        assert!((p[0] - 100.0).abs() < 1e-12 && (p[1] - 200.0).abs() < 1e-12);
        let q = g.cell_to_map(4, 1);
        let (fi, fj) = g.map_to_cell(q[0], q[1]);
        assert!((fi - 4.0).abs() < 1e-12 && (fj - 1.0).abs() < 1e-12);
        let c = [[4.0, 1.0], [1.0, 9.0]];
        let back = g.cov_to_map(g.cov_to_grid(c));
        for a in 0..2 {
            for b in 0..2 {
                assert!((back[a][b] - c[a][b]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn rejects_bad_shapes_and_oversized() {
        assert!(Grid::new(4, 5, 1.0, 1.0, [0.0, 0.0], 0.0).is_err());
        assert!(Grid::new(5, 5, 0.0, 1.0, [0.0, 0.0], 0.0).is_err());
        let e = Grid::covering([0.0, 0.0], 1e5, 1e5, 0.1, 1 << 24).unwrap_err();
        assert!(matches!(e, Error::TooLarge { .. }), "{e}");
        let g = Grid::covering([0.0, 0.0], 500.0, 250.0, 5.0, 1 << 24).unwrap();
        assert_eq!((g.nx, g.ny), (201, 101));
    }
}
