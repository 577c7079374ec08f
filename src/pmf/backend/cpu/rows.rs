//! The log-likelihood of the DEM height under every cell of one grid row: the DEM's
//! bilinear lookup inlined per row, with the DEM rows blended once per row and, for an
//! unrotated grid, runs of cells that share two blended posts.

use super::vectorised;
use crate::terrain::Dem;

/// Consecutive cells `start..end` of a grid row in the same DEM column interval.
struct Run {
    start: usize,
    end: usize,
    /// The interval's first DEM column, `[c0, c0 + 1]`; `None` outside `[0, cols−1]`.
    c0: Option<usize>,
}

/// How the cells of every grid row fall on DEM columns, when that is the same for all
/// rows (an unrotated grid on a DEM whose columns run along grid x: the affine map's
/// `∂col/∂j = ∂row/∂i = 0`). Built once per update: maximal runs of consecutive cells
/// in the same DEM column interval `[c0, c0+1]` (or outside the DEM), and each cell's
/// fraction `fc` in it, computed exactly as the per-cell lookup computes them.
struct ColumnRuns {
    runs: Vec<Run>,
    /// Each cell's fraction between its two DEM columns.
    fc: Vec<f64>,
    /// The DEM columns `lo..=hi` a row's blended buffer spans (`None`: no cell inside).
    span: Option<(usize, usize)>,
}

impl ColumnRuns {
    fn new(dem: &Dem, aff: &[f64; 6], nx: usize) -> Option<ColumnRuns> {
        if aff[2] != 0.0 || aff[4] != 0.0 {
            return None;
        }
        let cols = dem.cols();
        let cmax = (cols - 1) as f64;
        // Row j's `cj = aff[0] + j·aff[2]` is this for every finite j.
        let cj = aff[0] + 0.0;
        let c_end = cj + (nx - 1) as f64 * aff[1];
        let (c_lo, c_hi) = (cj.min(c_end).max(0.0), cj.max(c_end).min(cmax));
        let span = (c_lo <= c_hi).then(|| {
            (
                (c_lo as usize).min(cols - 2),
                (c_hi as usize + 1).min(cols - 1),
            )
        });
        let mut runs: Vec<Run> = Vec::new();
        let mut fc = vec![0.0; nx];
        for (i, f) in fc.iter_mut().enumerate() {
            let c = cj + i as f64 * aff[1];
            let key = (c >= 0.0 && c <= cmax).then(|| {
                let c0 = (c as usize).min(cols - 2);
                *f = c - c0 as f64;
                c0
            });
            match runs.last_mut() {
                Some(last) if last.c0 == key => last.end = i + 1,
                _ => runs.push(Run {
                    start: i,
                    end: i + 1,
                    c0: key,
                }),
            }
        }
        Some(ColumnRuns { runs, fc, span })
    }
}

/// What the log-likelihoods of the rows of one update need: the DEM, the grid's
/// per-cell affine map into DEM (col, row) ([`dem_affine`](crate::pmf::grid::dem_affine)),
/// its [`ColumnRuns`] when it has them, and the measurement.
pub(super) struct RowLikelihood<'a> {
    dem: &'a Dem,
    aff: [f64; 6],
    runs: Option<ColumnRuns>,
    /// The measured terrain height (m).
    y: f64,
    /// `1 / 2σ²` (1/m²).
    inv_2s2: f64,
    /// Fill the residuals `y − z` instead of the log-likelihoods (for
    /// [`CellLikelihood`](super::update::CellLikelihood)'s offset and outlier terms).
    residual: bool,
}

impl<'a> RowLikelihood<'a> {
    /// For a grid of `nx` cells per row with affine map `aff` on `dem`.
    pub(super) fn new(dem: &'a Dem, aff: [f64; 6], nx: usize, y: f64, inv_2s2: f64) -> Self {
        let runs = ColumnRuns::new(dem, &aff, nx);
        RowLikelihood {
            dem,
            aff,
            runs,
            y,
            inv_2s2,
            residual: false,
        }
    }

    /// The same lookups filling the residuals `y − z` (−∞ where the DEM has no height).
    pub(super) fn residuals(mut self) -> Self {
        self.residual = true;
        self
    }

    /// `−(y − z)²/2σ²`, or `y − z` in residual mode.
    #[inline(always)]
    fn value(&self, z: f64) -> f64 {
        let r = self.y - z;
        if self.residual {
            r
        } else {
            -r * r * self.inv_2s2
        }
    }

    /// Log-likelihoods of one grid row j into `out` (−∞ where the DEM has no height):
    /// `ℓ = −(y − z)² / 2σ²` with `z` the DEM's bilinear height under the cell; `buf`
    /// is scratch.
    ///
    /// The DEM lookup is [`Dem::bilinear`] inlined for the row, with the same support
    /// rule (no height outside `[0, cols−1] × [0, rows−1]` or next to a void, the last
    /// cell closed). For an unrotated grid the DEM row coordinate is constant along a
    /// grid row, so the two DEM rows are blended once per DEM column (`buf`) and each
    /// cell interpolates between two blended values: equal to `Dem::bilinear` up to
    /// rounding (~1e-13 m). With [`ColumnRuns`] the cells of one run share those two
    /// values, so the run is a vectorised `z = b0 + (b1 − b0)·fc` (the same arithmetic
    /// per cell).
    #[inline]
    pub(super) fn fill(&self, j: usize, out: &mut [f64], buf: &mut Vec<f64>) {
        let aff = &self.aff;
        let cj = aff[0] + j as f64 * aff[2];
        let rj = aff[3] + j as f64 * aff[5];
        if aff[4] == 0.0 {
            self.fill_along_dem_row(cj, rj, out, buf);
        } else {
            self.fill_cell_by_cell(cj, rj, out);
        }
    }

    /// [`fill`](Self::fill) for a grid row that lies along one DEM row coordinate
    /// `rj` (`∂row/∂i = 0`) and starts at DEM column `cj`.
    #[inline]
    fn fill_along_dem_row(&self, cj: f64, rj: f64, out: &mut [f64], buf: &mut Vec<f64>) {
        let rows = self.dem.rows();
        let rmax = (rows - 1) as f64;
        let r = rj;
        if !(r >= 0.0 && r <= rmax) {
            out.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
            return;
        }
        let r0 = (r as usize).min(rows - 2);
        let fr = r - r0 as f64;
        match &self.runs {
            Some(runs) => self.fill_runs(runs, r0, fr, out, buf),
            None => self.fill_blended(cj, r0, fr, out, buf),
        }
    }

    /// DEM rows `r0` and `r0 + 1` blended at `fr` for the DEM columns `lo..=hi`, into
    /// `buf`.
    #[inline]
    fn blend(&self, buf: &mut Vec<f64>, r0: usize, fr: f64, lo: usize, hi: usize) {
        let h = self.dem.heights();
        let cols = self.dem.cols();
        buf.clear();
        buf.extend((lo..=hi).map(|c| {
            let (a, b) = (h[r0 * cols + c] as f64, h[(r0 + 1) * cols + c] as f64);
            a + (b - a) * fr
        }));
    }

    /// [`fill_along_dem_row`](Self::fill_along_dem_row) run by run of `runs`.
    #[inline]
    fn fill_runs(
        &self,
        runs: &ColumnRuns,
        r0: usize,
        fr: f64,
        out: &mut [f64],
        buf: &mut Vec<f64>,
    ) {
        let Some((lo, hi)) = runs.span else {
            out.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
            return;
        };
        self.blend(buf, r0, fr, lo, hi);
        for run in &runs.runs {
            let (a, b) = (run.start, run.end);
            let o = &mut out[a..b];
            let Some(c0) = run.c0 else {
                o.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
                continue;
            };
            let (b0, b1) = (buf[c0 - lo], buf[c0 + 1 - lo]);
            if b0.is_nan() || b1.is_nan() {
                // A void among the posts: z is NaN for every cell of the run.
                o.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
                continue;
            }
            if self.residual {
                let d = b1 - b0;
                for (v, &f) in o.iter_mut().zip(&runs.fc[a..b]) {
                    *v = self.y - (b0 + d * f);
                }
            } else {
                vectorised::run_log_likelihood(o, &runs.fc[a..b], b0, b1, self.y, self.inv_2s2);
            }
        }
    }

    /// [`fill_along_dem_row`](Self::fill_along_dem_row) cell by cell between the
    /// blended posts, for a row starting at DEM column `cj`.
    #[inline]
    fn fill_blended(&self, cj: f64, r0: usize, fr: f64, out: &mut [f64], buf: &mut Vec<f64>) {
        let aff = &self.aff;
        let cols = self.dem.cols();
        let cmax = (cols - 1) as f64;
        let c_end = cj + (out.len() - 1) as f64 * aff[1];
        let (c_lo, c_hi) = (cj.min(c_end).max(0.0), cj.max(c_end).min(cmax));
        if c_lo > c_hi || c_lo.is_nan() || c_hi.is_nan() {
            out.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
            return;
        }
        let lo = (c_lo as usize).min(cols - 2);
        let hi = (c_hi as usize + 1).min(cols - 1);
        self.blend(buf, r0, fr, lo, hi);
        for (i, o) in out.iter_mut().enumerate() {
            let c = cj + i as f64 * aff[1];
            let mut l = f64::NEG_INFINITY;
            if c >= 0.0 && c <= cmax {
                let c0 = (c as usize).min(cols - 2);
                let fc = c - c0 as f64;
                let (b0, b1) = (buf[c0 - lo], buf[c0 + 1 - lo]);
                let z = b0 + (b1 - b0) * fc;
                if !z.is_nan() {
                    l = self.value(z);
                }
            }
            *o = l;
        }
    }

    /// [`fill`](Self::fill) for a rotated grid: the full bilinear lookup per cell, for a
    /// row starting at DEM (col, row) `(cj, rj)`.
    #[inline]
    fn fill_cell_by_cell(&self, cj: f64, rj: f64, out: &mut [f64]) {
        let aff = &self.aff;
        let h = self.dem.heights();
        let (cols, rows) = (self.dem.cols(), self.dem.rows());
        let (cmax, rmax) = ((cols - 1) as f64, (rows - 1) as f64);
        for (i, o) in out.iter_mut().enumerate() {
            let c = cj + i as f64 * aff[1];
            let r = rj + i as f64 * aff[4];
            let mut l = f64::NEG_INFINITY;
            // `!(a >= b)` is also true for NaN.
            if c >= 0.0 && c <= cmax && r >= 0.0 && r <= rmax {
                // Non-negative, so `as usize` is the floor.
                let c0 = (c as usize).min(cols - 2);
                let r0 = (r as usize).min(rows - 2);
                let (fc, fr) = (c - c0 as f64, r - r0 as f64);
                let k = r0 * cols + c0;
                let (h00, h01) = (h[k] as f64, h[k + 1] as f64);
                let (h10, h11) = (h[k + cols] as f64, h[k + cols + 1] as f64);
                let top = h00 + (h01 - h00) * fc;
                let bot = h10 + (h11 - h10) * fc;
                let z = top + (bot - top) * fr;
                // A void among the four posts makes z NaN.
                if !z.is_nan() {
                    l = self.value(z);
                }
            }
            *o = l;
        }
    }
}
