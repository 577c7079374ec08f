//! The ray caster: the first point where a ray from the camera meets the DEM's
//! bilinear height surface (or, beyond the map and through voids, the plane at the
//! DEM's mean height).
//!
//! The DEM cells are walked along the ray between the heights of the highest and the
//! lowest post the ray can meet; a cell whose highest post is below the ray where it
//! leaves the cell is skipped, and in the others the ray meets the bilinear patch where
//! a quadratic in the ray parameter has its first root, exactly.

// `!(a > b)` is deliberate: it is also true when a value is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::terrain::{Dem, MapGrid};
use nalgebra::Vector3;

/// A ray's intersection with the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// The ground point (map, m).
    pub point: Vector3<f64>,
    /// Unit surface normal there (pointing up).
    pub normal: Vector3<f64>,
}

/// A ray `o + t d` with its grid coordinates `c = c0 + t gc`, `r = r0 + t gr`.
#[derive(Debug, Clone, Copy)]
pub(super) struct GridRay {
    o: Vector3<f64>,
    d: Vector3<f64>,
    c0: f64,
    r0: f64,
    gc: f64,
    gr: f64,
}

/// The origin of a frame's rays: its map position `o`, that position's (column, row)
/// in the DEM grid `oc`, and the heights (m) between which the rays can meet the DEM
/// surface (the footprint's lowest and highest posts, or the whole DEM's).
#[derive(Debug, Clone, Copy)]
pub(super) struct Eye {
    o: Vector3<f64>,
    oc: (f64, f64),
    h_lo: f64,
    h_hi: f64,
}

/// The DEM's bilinear height surface as rays meet it: per cell the bilinear patch and
/// its highest and lowest post, the DEM's height range, and the plane at its mean height
/// that stands for the ground beyond the map and behind voids.
#[derive(Debug)]
pub(super) struct BilinearSurface {
    /// Per DEM cell (row-major, `(rows − 1) × (cols − 1)`): the bilinear patch
    /// `h = h00 + a u + b v + k u v` as `[h00, a, b, k, max, min]` (NaN next to a void).
    pub(super) cells: Vec<[f64; 6]>,
    pub(super) grid: MapGrid,
    pub(super) h_min: f64,
    pub(super) h_max: f64,
    pub(super) outside_h: f64,
}

impl BilinearSurface {
    /// The surface of `dem`; `None` when the DEM has no finite height.
    pub(super) fn new(dem: &Dem) -> Option<BilinearSurface> {
        let (mut lo, mut hi, mut sum, mut n) = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0usize);
        for &h in dem.heights() {
            if h.is_finite() {
                lo = lo.min(h as f64);
                hi = hi.max(h as f64);
                sum += h as f64;
                n += 1;
            }
        }
        if n == 0 {
            return None;
        }
        let g = dem.map_grid();
        let mut cells = Vec::with_capacity((g.rows - 1) * (g.cols - 1));
        for r in 0..g.rows - 1 {
            for c in 0..g.cols - 1 {
                let h00 = dem.post(r, c) as f64;
                let h01 = dem.post(r, c + 1) as f64;
                let h10 = dem.post(r + 1, c) as f64;
                let h11 = dem.post(r + 1, c + 1) as f64;
                cells.push([
                    h00,
                    h01 - h00,
                    h10 - h00,
                    h00 - h01 - h10 + h11,
                    h00.max(h01).max(h10).max(h11),
                    h00.min(h01).min(h10).min(h11),
                ]);
            }
        }
        Some(BilinearSurface {
            cells,
            grid: g,
            h_min: lo,
            h_max: hi,
            outside_h: sum / n as f64,
        })
    }

    /// The first intersection of the ray `o + t d` (`t > 0`, map frame, `d` need not be
    /// unit) with the ground; `None` when the ray does not go down.
    pub(super) fn cast(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<Hit> {
        self.cast_within(&self.eye(o, self.h_min, self.h_max), d)
    }

    /// The origin `o` of rays known to meet the DEM surface, if at all, between the
    /// heights `h_lo` and `h_hi` (m).
    pub(super) fn eye(&self, o: &Vector3<f64>, h_lo: f64, h_hi: f64) -> Eye {
        Eye {
            o: *o,
            oc: self.grid.to_grid(o.x, o.y),
            h_lo,
            h_hi,
        }
    }

    /// [`BilinearSurface::cast`] of the ray `d` from `eye`.
    #[inline]
    pub(super) fn cast_within(&self, eye: &Eye, d: &Vector3<f64>) -> Option<Hit> {
        let Eye { o, oc, h_lo, h_hi } = *eye;
        if !(d.z < 0.0) {
            return None;
        }
        let g = &self.grid;
        // The ray between the heights of the highest and the lowest post.
        let t_top = ((o.z - h_hi) / -d.z).max(0.0);
        let t_bot = (o.z - h_lo) / -d.z;
        // In grid coordinates: c = c0 + t·gc, r = r0 + t·gr.
        let (c0, r0) = oc;
        let (gc, gr) = (d.x / g.dx, -d.y / g.dy);
        let (cmax, rmax) = ((g.cols - 1) as f64, (g.rows - 1) as f64);
        // Slab clip to the grid box.
        let (mut ta, mut tb) = (t_top, t_bot);
        for (p, dp, hi) in [(c0, gc, cmax), (r0, gr, rmax)] {
            if dp.abs() < 1e-300 {
                if p < 0.0 || p > hi {
                    ta = f64::INFINITY;
                }
            } else {
                let (t1, t2) = ((0.0 - p) / dp, (hi - p) / dp);
                ta = ta.max(t1.min(t2));
                tb = tb.min(t1.max(t2));
            }
        }
        let ray = GridRay {
            o,
            d: *d,
            c0,
            r0,
            gc,
            gr,
        };
        if ta <= tb {
            if let Some(hit) = self.walk(&ray, ta, tb) {
                return Some(hit);
            }
        }
        // Beyond the map, or through voids: the plane at the mean height.
        let t = (o.z - self.outside_h) / -d.z;
        (t > 0.0).then(|| Hit {
            point: o + d * t,
            normal: Vector3::z(),
        })
    }

    /// Walks the cells crossed by the ray for `t ∈ [ta, tb]` (inside the grid).
    fn walk(&self, ray: &GridRay, ta: f64, tb: f64) -> Option<Hit> {
        let GridRay { c0, r0, gc, gr, .. } = *ray;
        let g = &self.grid;
        let (cols, rows) = (g.cols, g.rows);
        let c_at = |t: f64| c0 + t * gc;
        let r_at = |t: f64| r0 + t * gr;
        // floor(v) clamped to [0, n − 2]; for v ≥ 0 the cast is the floor, and below 0
        // (or NaN) both give 0, so this is `v.floor().max(0.0)` without a libm call.
        let cell = |v: f64, n: usize| (v.max(0.0) as usize).min(n - 2);
        // Start cell: from a point just inside the interval.
        let t_probe = ta + 1e-9 * (tb - ta);
        let mut ci = cell(c_at(t_probe), cols) as i64;
        let mut ri = cell(r_at(t_probe), rows) as i64;
        let step_c: i64 = if gc > 0.0 { 1 } else { -1 };
        let step_r: i64 = if gr > 0.0 { 1 } else { -1 };
        let next = |i: i64, step: i64, p: f64, dp: f64| -> f64 {
            if dp.abs() < 1e-300 {
                f64::INFINITY
            } else {
                let b = if step > 0 { i + 1 } else { i } as f64;
                (b - p) / dp
            }
        };
        let mut t0 = ta;
        let mut guard = 0usize;
        // The ray parameter at the next column and row boundary; only the axis that
        // steps is recomputed (the other's boundary is the same).
        let (mut tc, mut tr) = (next(ci, step_c, c0, gc), next(ri, step_r, r0, gr));
        loop {
            let t1 = tc.min(tr).min(tb);
            if let Some(h) = self.in_cell(ray, ci as usize, ri as usize, t0, t1) {
                return Some(h);
            }
            if t1 >= tb {
                return None;
            }
            if tc <= tr {
                ci += step_c;
                tc = next(ci, step_c, c0, gc);
            } else {
                ri += step_r;
                tr = next(ri, step_r, r0, gr);
            }
            if ci < 0 || ri < 0 || ci as usize > cols - 2 || ri as usize > rows - 2 {
                return None;
            }
            t0 = t1;
            guard += 1;
            if guard > 4 * (cols + rows) {
                return None;
            }
        }
    }

    /// The ray's first intersection with the bilinear patch of cell (`ci`, `ri`) for
    /// `t ∈ [t0, t1]`: `z(t) − h(u(t), v(t))` is quadratic in t.
    fn in_cell(&self, ray: &GridRay, ci: usize, ri: usize, t0: f64, t1: f64) -> Option<Hit> {
        let GridRay {
            o,
            d,
            c0,
            r0,
            gc,
            gr,
        } = *ray;
        let [h00, a, b, k, h_max, _] = self.cells[ri * (self.grid.cols - 1) + ci];
        // The ray descends: above the cell's highest post at the exit, it misses the
        // patch (also false next to a void, whose NaN fails every comparison).
        if !(o.z + t1 * d.z <= h_max) {
            return None;
        }
        // u = u0 + t·gc, v = v0 + t·gr (cell-local), h = h00 + a u + b v + k u v.
        let (u0, v0) = (c0 - ci as f64, r0 - ri as f64);
        // f(t) = o.z + t d.z − h(u, v) = A t² + B t + C.
        let qa = -k * gc * gr;
        let qb = d.z - a * gc - b * gr - k * (u0 * gr + v0 * gc);
        let qc = o.z - h00 - a * u0 - b * v0 - k * u0 * v0;
        let f = |t: f64| (qa * t + qb) * t + qc;
        let t = if f(t0) <= 0.0 {
            t0
        } else {
            // Smallest root in [t0, t1] (the stable form of the quadratic formula: with
            // a tiny A the small root is C / q, accurate).
            let mut best = f64::INFINITY;
            if qa == 0.0 {
                if qb != 0.0 {
                    best = -qc / qb;
                }
            } else {
                let disc = qb * qb - 4.0 * qa * qc;
                if disc >= 0.0 {
                    let sq = disc.sqrt();
                    let q = -0.5 * (qb + qb.signum() * sq);
                    for r in [q / qa, if q != 0.0 { qc / q } else { f64::INFINITY }] {
                        if r >= t0 && r <= t1 && r < best {
                            best = r;
                        }
                    }
                }
            }
            if !(best >= t0 && best <= t1) {
                return None;
            }
            best
        };
        if !h00.is_finite() {
            return None;
        }
        let (u, v) = (u0 + t * gc, v0 + t * gr);
        // Gradient in (u, v), then in metres (u grows east, v grows south).
        let hu = a + k * v;
        let hv = b + k * u;
        let (hx, hy) = (hu / self.grid.dx, -hv / self.grid.dy);
        let n = Vector3::new(-hx, -hy, 1.0).normalize();
        let p = o + d * t;
        Some(Hit {
            point: p,
            normal: n,
        })
    }

    /// The lowest and highest post (m) of the cells in the grid box
    /// `[c_lo, c_hi] × [r_lo, r_hi]` (grid coordinates), one cell wider on every side
    /// and clamped to the grid; the whole DEM's when none of them has a height.
    pub(super) fn post_range(&self, c_lo: f64, c_hi: f64, r_lo: f64, r_hi: f64) -> (f64, f64) {
        let g = &self.grid;
        let (nc, nr) = (g.cols - 1, g.rows - 1);
        let clamp = |v: f64, n: usize| v.clamp(0.0, (n - 1) as f64) as usize;
        let (c0, c1) = (clamp(c_lo.floor() - 1.0, nc), clamp(c_hi.ceil() + 1.0, nc));
        let (r0, r1) = (clamp(r_lo.floor() - 1.0, nr), clamp(r_hi.ceil() + 1.0, nr));
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for r in r0..=r1 {
            for c in c0..=c1 {
                let cell = &self.cells[r * nc + c];
                if cell[4].is_finite() {
                    hi = hi.max(cell[4]);
                    lo = lo.min(cell[5]);
                }
            }
        }
        if lo <= hi {
            (lo, hi)
        } else {
            (self.h_min, self.h_max)
        }
    }
}
