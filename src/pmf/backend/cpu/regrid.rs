//! The re-grid's bilinear resample on the CPU: every cell of the new grid takes the
//! old density at its map point, interpolated between the four surrounding old cells
//! (zero outside the old grid), clamped at 0.
//!
//! The two grids' axes (a `sin_cos` each) and centre offsets are taken once per
//! re-grid instead of per cell; the arithmetic per cell is that of
//! `Grid::cell_to_map` then `Grid::map_to_cell`, in the same order (bit-identical), and
//! the floor of the old-grid index, which is > −1, is a cast corrected by one below 0
//! (no libm `floor` call on baseline x86_64).

use crate::pmf::grid::Grid;
use rayon::prelude::*;

/// A grid's cell ↔ map transform with its axes and half-sizes evaluated.
#[derive(Clone, Copy)]
struct Affine {
    g: Grid,
    ex: [f64; 2],
    ey: [f64; 2],
    hx: f64,
    hy: f64,
}

impl Affine {
    fn new(g: &Grid) -> Affine {
        let (ex, ey) = g.axes();
        let (hx, hy) = g.half();
        Affine {
            g: *g,
            ex,
            ey,
            hx: hx as f64,
            hy: hy as f64,
        }
    }

    /// `Grid::cell_to_map(i, j)`.
    #[inline]
    fn cell_to_map(&self, i: usize, j: usize) -> [f64; 2] {
        let (u, v) = (
            (i as f64 - self.hx) * self.g.dx,
            (j as f64 - self.hy) * self.g.dy,
        );
        let c = self.g.center;
        [
            c[0] + u * self.ex[0] + v * self.ey[0],
            c[1] + u * self.ex[1] + v * self.ey[1],
        ]
    }

    /// `Grid::map_to_cell(x, y)`.
    #[inline]
    fn map_to_cell(&self, x: f64, y: f64) -> (f64, f64) {
        let c = self.g.center;
        let (rx, ry) = (x - c[0], y - c[1]);
        let (u, v) = (
            rx * self.ex[0] + ry * self.ex[1],
            rx * self.ey[0] + ry * self.ey[1],
        );
        (u / self.g.dx + self.hx, v / self.g.dy + self.hy)
    }
}

/// `⌊x⌋` for finite `x > −1` (as an i64).
#[inline]
fn floor_above_minus_one(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x {
        t - 1
    } else {
        t
    }
}

/// The density `src` on grid `old` resampled onto `grid` (row-major, `grid.len()`
/// cells).
pub(super) fn resample(old: &Grid, src: &[f64], grid: &Grid) -> Vec<f64> {
    let (to, from) = (Affine::new(grid), Affine::new(old));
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
                let p = to.cell_to_map(i, j);
                let (fi, fj) = from.map_to_cell(p[0], p[1]);
                if !(fi > -1.0 && fj > -1.0 && fi < onx as f64 && fj < ony as f64) {
                    *o = 0.0;
                    continue;
                }
                let (i0, j0) = (floor_above_minus_one(fi), floor_above_minus_one(fj));
                let (a, b) = (fi - i0 as f64, fj - j0 as f64);
                let v = (1.0 - a) * (1.0 - b) * at(i0, j0)
                    + a * (1.0 - b) * at(i0 + 1, j0)
                    + (1.0 - a) * b * at(i0, j0 + 1)
                    + a * b * at(i0 + 1, j0 + 1);
                *o = v.max(0.0);
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hoisted_transforms_equal_the_grids_own_bit_for_bit() {
        let g = Grid::new(41, 31, 5.0, 7.5, [1234.5, -987.25], 0.37).unwrap();
        let a = Affine::new(&g);
        for (i, j) in [(0, 0), (40, 30), (17, 3), (5, 29)] {
            assert_eq!(a.cell_to_map(i, j), g.cell_to_map(i, j));
            let p = g.cell_to_map(i, j);
            let q = [p[0] + 1.3, p[1] - 2.7];
            assert_eq!(a.map_to_cell(q[0], q[1]), g.map_to_cell(q[0], q[1]));
        }
        for x in [-0.999, -0.5, -0.0, 0.0, 0.3, 1.0, 7.9999, 41.5] {
            assert_eq!(floor_above_minus_one(x), x.floor() as i64, "{x}");
        }
    }
}
