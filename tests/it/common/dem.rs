//! Small projected test DEMs built in memory: the test CRS, heights sampled from a
//! function of position, and a rough analytic relief to sample.

use vtrn::terrain::{Crs, Dem};

/// The projected CRS of the in-memory test DEMs: local metres, no EPSG code.
pub fn projected() -> Crs {
    Crs::Projected {
        epsg: None,
        description: "test".into(),
    }
}

/// A projected DEM of `rows` × `cols` posts with heights `h` (row-major from the top
/// row), top-left post at (`x0`, `y0`) and spacing `dx` × `dy` m.
pub fn projected_dem(
    rows: usize,
    cols: usize,
    h: Vec<f32>,
    x0: f64,
    y0: f64,
    dx: f64,
    dy: f64,
) -> Dem {
    Dem::new(rows, cols, h, projected(), x0, y0, dx, dy).unwrap()
}

/// A DEM sampled from `f(x, y)` with posts every `cell` m, lower-left post at (x0, y0).
pub fn analytic_dem(
    f: impl Fn(f64, f64) -> f64,
    x0: f64,
    y0: f64,
    w: f64,
    h: f64,
    cell: f64,
) -> Dem {
    let cols = (w / cell).round() as usize + 1;
    let rows = (h / cell).round() as usize + 1;
    let ytop = y0 + (rows - 1) as f64 * cell;
    let mut v = Vec::with_capacity(rows * cols);
    for r in 0..rows {
        for c in 0..cols {
            v.push(f(x0 + c as f64 * cell, ytop - r as f64 * cell) as f32);
        }
    }
    projected_dem(rows, cols, v, x0, ytop, cell, cell)
}

/// Rough analytic terrain: a few hundred metres of relief at kilometre wavelengths.
pub fn rough(x: f64, y: f64) -> f64 {
    1000.0
        + 300.0 * (x / 400.0).sin() * (y / 530.0).cos()
        + 150.0 * ((x + 0.7 * y) / 210.0).sin()
        + 60.0 * (x / 97.0).cos() * (y / 131.0).sin()
}
