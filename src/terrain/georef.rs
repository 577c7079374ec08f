//! The georeference of a DEM: the coordinate reference of its native coordinates
//! ([`Crs`]) and its affine grid of posts in the map frame ([`MapGrid`]).

use serde::Serialize;

/// The coordinate reference of a DEM's native coordinates.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Crs {
    /// Longitude/latitude in degrees on WGS84 (EPSG:4326 or equivalent).
    Geographic,
    /// Projected map coordinates in metres; EPSG code when known, and a description.
    Projected {
        epsg: Option<u32>,
        description: String,
    },
}

/// The affine geometry of a DEM in the map frame (metres, x east, y north):
/// post (r, c) is at `x = x0 + c·dx`, `y = y0 − r·dy`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MapGrid {
    pub rows: usize,
    pub cols: usize,
    /// Map x of column 0 (m).
    pub x0: f64,
    /// Map y of row 0, the northern row (m).
    pub y0: f64,
    /// Post spacing east (m), > 0.
    pub dx: f64,
    /// Post spacing north (m), > 0.
    pub dy: f64,
}

impl MapGrid {
    /// Fractional (column, row) of a map point.
    #[inline]
    pub fn to_grid(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.x0) / self.dx, (self.y0 - y) / self.dy)
    }
    /// Map point of a fractional (column, row).
    #[inline]
    pub fn to_map(&self, c: f64, r: f64) -> (f64, f64) {
        (self.x0 + c * self.dx, self.y0 - r * self.dy)
    }
}
