//! The digital elevation model [`Dem`]: heights on a regular grid of posts, their
//! georeference and local frame, bilinear interpolation, cropping and summary
//! statistics ([`DemStats`]).

use crate::error::{Error, Result};
use crate::geo::LocalFrame;
use crate::terrain::georef::{Crs, MapGrid};
use serde::Serialize;

/// How far beyond the outer posts (in cells) a point still samples the edge: covers
/// the rounding of a coordinate printed to 6 decimals of a degree (5e-7°, 6e-4 of a
/// 3″ cell) and of map ↔ native conversions; far below any real position error.
pub const EDGE_SLACK_CELLS: f64 = 1e-3;
/// Valid post spacings (metres): 0.1 mm to 1000 km (the lower bound leaves room for a
/// degree-spaced grid read without its `.prj`, whose map units are unknown).
pub const SPACING_RANGE_M: (f64, f64) = (1e-4, 1e6);
/// The largest projected coordinate (metres): ten times the Earth's circumference.
pub const MAX_PROJECTED_M: f64 = 4e8;

/// Summary statistics of a DEM (voids excluded).
#[derive(Debug, Clone, Serialize)]
pub struct DemStats {
    pub min_m: f64,
    pub max_m: f64,
    pub mean_m: f64,
    /// Standard deviation of the heights (m): the usual roughness measure of TRN.
    pub std_m: f64,
    /// Share of posts that are voids, in [0, 1].
    pub void_fraction: f64,
    /// Mean terrain slope (degrees) from central differences in metres.
    pub mean_slope_deg: f64,
}

/// A digital elevation model: heights on a regular grid of posts plus georeference.
#[derive(Debug, Clone)]
pub struct Dem {
    rows: usize,
    cols: usize,
    heights: Vec<f32>,
    crs: Crs,
    x0: f64,
    y0: f64,
    dx: f64,
    dy: f64,
    frame: Option<LocalFrame>,
    /// Vertical datum of the heights, e.g. "EGM96" or "unknown".
    pub vertical_datum: String,
    /// Source format, e.g. "SRTM HGT", "DTED1", "GeoTIFF", "Esri ASCII grid".
    pub format: String,
}

/// Refuses fewer than 2×2 posts and a height count that does not match the shape.
fn check_shape(rows: usize, cols: usize, heights: &[f32]) -> Result<()> {
    if rows < 2 || cols < 2 {
        return Err(Error::invalid(
            "DEM shape",
            format!("{rows}×{cols}: need at least 2×2 posts"),
        ));
    }
    if heights.len() != rows * cols {
        return Err(Error::invalid(
            "DEM heights",
            format!("{} values for {rows}×{cols} posts", heights.len()),
        ));
    }
    Ok(())
}

/// Refuses spacings that are not finite and positive and an origin that is not finite.
fn check_affine(x0: f64, y0: f64, dx: f64, dy: f64) -> Result<()> {
    if !(dx > 0.0 && dy > 0.0 && dx.is_finite() && dy.is_finite()) {
        return Err(Error::invalid(
            "DEM spacing",
            format!("dx = {dx}, dy = {dy}: must be finite and > 0"),
        ));
    }
    if !(x0.is_finite() && y0.is_finite()) {
        return Err(Error::invalid("DEM origin", format!("({x0}, {y0})")));
    }
    Ok(())
}

/// Refuses posts outside physics: geographic posts beyond ±360° longitude or ±90°
/// latitude, projected posts beyond ±[`MAX_PROJECTED_M`].
fn check_extent(
    crs: &Crs,
    rows: usize,
    cols: usize,
    x0: f64,
    y0: f64,
    dx: f64,
    dy: f64,
) -> Result<()> {
    let (x1, y1) = (x0 + (cols - 1) as f64 * dx, y0 - (rows - 1) as f64 * dy);
    if matches!(crs, Crs::Geographic) {
        if !(y0 <= 90.0 && y1 >= -90.0 && x0 >= -360.0 && x1 <= 360.0) {
            return Err(Error::invalid(
                "geographic DEM",
                format!("posts span longitude {x0}..{x1}°, latitude {y1}..{y0}°: must lie within ±360° and ±90°"),
            ));
        }
    } else if x0.abs().max(x1.abs()).max(y0.abs()).max(y1.abs()) > MAX_PROJECTED_M {
        // (finite origin and spacings: the far posts are finite or infinite, not NaN)
        return Err(Error::invalid(
            "projected DEM",
            format!(
                "posts span x {x0}..{x1}, y {y1}..{y0} m: must lie within ±{MAX_PROJECTED_M} m"
            ),
        ));
    }
    Ok(())
}

impl Dem {
    /// A DEM from row-major heights (row 0 north, NaN = void) and its georeference:
    /// native coordinates of post (0, 0) and positive post spacings.
    #[allow(clippy::too_many_arguments)] // shape, data, CRS and the four affine terms
    pub fn new(
        rows: usize,
        cols: usize,
        heights: Vec<f32>,
        crs: Crs,
        x0: f64,
        y0: f64,
        dx: f64,
        dy: f64,
    ) -> Result<Dem> {
        check_shape(rows, cols, &heights)?;
        check_affine(x0, y0, dx, dy)?;
        if heights.iter().any(|h| h.is_infinite()) {
            return Err(Error::invalid("DEM heights", "infinite value"));
        }
        check_extent(&crs, rows, cols, x0, y0, dx, dy)?;
        let mut dem = Dem {
            rows,
            cols,
            heights,
            crs,
            x0,
            y0,
            dx,
            dy,
            frame: None,
            vertical_datum: "unknown".into(),
            format: "memory".into(),
        };
        if dem.is_geographic() {
            dem.frame = Some(dem.centre_frame()?);
        }
        dem.check_spacing_m()?;
        Ok(dem)
    }

    /// The local frame centred on a geographic DEM; refuses a centre beyond ±89.9°
    /// latitude, where the frame's east–west scale degenerates.
    fn centre_frame(&self) -> Result<LocalFrame> {
        let (lon_c, lat_c) =
            self.native_of((self.cols - 1) as f64 / 2.0, (self.rows - 1) as f64 / 2.0);
        if !(-90.0..=90.0).contains(&lat_c) || lat_c.abs() > 89.9 {
            return Err(Error::invalid(
                "geographic DEM",
                format!("centre latitude {lat_c}° outside ±89.9°"),
            ));
        }
        Ok(LocalFrame::new(lat_c, lon_c))
    }

    /// Refuses post spacings (in metres, at the frame origin) outside
    /// [`SPACING_RANGE_M`].
    fn check_spacing_m(&self) -> Result<()> {
        let (sx, sy) = self.spacing_m();
        let (lo, hi) = SPACING_RANGE_M;
        if !(sx >= lo && sx <= hi && sy >= lo && sy <= hi) {
            return Err(Error::invalid(
                "DEM spacing",
                format!(
                    "posts {sx} m east × {sy} m north apart: each must be within [{lo}, {hi}] m"
                ),
            ));
        }
        Ok(())
    }

    /// Number of rows (north–south posts).
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// Number of columns (east–west posts).
    pub fn cols(&self) -> usize {
        self.cols
    }
    /// Row-major heights, row 0 north; NaN marks a void.
    pub fn heights(&self) -> &[f32] {
        &self.heights
    }
    /// The native coordinate reference.
    pub fn crs(&self) -> &Crs {
        &self.crs
    }
    /// Whether native coordinates are longitude/latitude.
    pub fn is_geographic(&self) -> bool {
        matches!(self.crs, Crs::Geographic)
    }
    /// Native coordinates of post (0, 0) and the spacings: (x0, y0, dx, dy).
    pub fn native_geometry(&self) -> (f64, f64, f64, f64) {
        (self.x0, self.y0, self.dx, self.dy)
    }
    /// The local frame of a geographic DEM (None for projected DEMs).
    pub fn frame(&self) -> Option<&LocalFrame> {
        self.frame.as_ref()
    }
    /// The same DEM navigated in another local frame (geographic DEMs only).
    pub fn with_frame(mut self, frame: LocalFrame) -> Result<Dem> {
        if !self.is_geographic() {
            return Err(Error::invalid(
                "local frame",
                "a projected DEM uses its own map coordinates",
            ));
        }
        self.frame = Some(frame);
        Ok(self)
    }

    /// Height of post (row, col) (NaN for a void). Panics if out of range (internal use).
    #[inline]
    pub fn post(&self, row: usize, col: usize) -> f32 {
        self.heights[row * self.cols + col]
    }

    /// Native coordinates of a fractional (column, row).
    #[inline]
    pub fn native_of(&self, c: f64, r: f64) -> (f64, f64) {
        (self.x0 + c * self.dx, self.y0 - r * self.dy)
    }

    /// Map coordinates → native coordinates.
    #[inline]
    pub fn map_to_native(&self, x: f64, y: f64) -> (f64, f64) {
        match &self.frame {
            Some(f) => {
                let (lat, lon) = f.to_geographic(x, y);
                (lon, lat)
            }
            None => (x, y),
        }
    }

    /// Native coordinates → map coordinates.
    #[inline]
    pub fn native_to_map(&self, xn: f64, yn: f64) -> (f64, f64) {
        match &self.frame {
            Some(f) => f.to_local(yn, xn),
            None => (xn, yn),
        }
    }

    /// The DEM's grid in the map frame (affine, metres).
    pub fn map_grid(&self) -> MapGrid {
        let (x0, y0) = self.native_to_map(self.x0, self.y0);
        let (dx, dy) = match &self.frame {
            Some(f) => (self.dx * f.m_per_deg_lon, self.dy * f.m_per_deg_lat),
            None => (self.dx, self.dy),
        };
        MapGrid {
            rows: self.rows,
            cols: self.cols,
            x0,
            y0,
            dx,
            dy,
        }
    }

    /// Post spacing in metres (east, north) at the frame origin.
    pub fn spacing_m(&self) -> (f64, f64) {
        let g = self.map_grid();
        (g.dx, g.dy)
    }

    /// Bilinear height at fractional grid coordinates (column `c`, row `r`).
    ///
    /// NaN outside `[0, cols−1] × [0, rows−1]` or when one of the four surrounding
    /// posts is a void. Exact on planar data (up to f32 storage of the posts). The same
    /// arithmetic as the height of [`Dem::bilinear_with_gradient`] (bit-identical),
    /// without the gradient: this is the lookup the VO's depth solve and the simulated
    /// camera call millions of times per Monte Carlo.
    #[inline]
    pub fn bilinear(&self, c: f64, r: f64) -> f64 {
        match self.cell(c, r) {
            Some(([h00, h01, h10, h11], fc, fr)) => {
                let top = h00 + (h01 - h00) * fc;
                let bot = h10 + (h11 - h10) * fc;
                top + (bot - top) * fr
            }
            None => f64::NAN,
        }
    }

    /// The four posts around a fractional grid point, row-major (`h00, h01, h10, h11`:
    /// the cell's north-west, north-east, south-west and south-east posts), and the
    /// point's fractions `(fc, fr)` in the cell; `None` outside the grid (beyond
    /// [`EDGE_SLACK_CELLS`]) or when a post is a void.
    #[inline(always)]
    fn cell(&self, c: f64, r: f64) -> Option<([f64; 4], f64, f64)> {
        // Integers between f64 and usize go through i64 (exact below 2⁵³, far above any
        // post count): one instruction each way on baseline x86_64, where usize's
        // conversions are branchy sequences.
        let (cols, rows) = (self.cols as i64, self.rows as i64);
        let cmax = (cols - 1) as f64;
        let rmax = (rows - 1) as f64;
        // `!(a >= b)` is also true for NaN inputs.
        let e = EDGE_SLACK_CELLS;
        if !(c >= -e && c <= cmax + e && r >= -e && r <= rmax + e) {
            return None;
        }
        let (c, r) = (c.clamp(0.0, cmax), r.clamp(0.0, rmax));
        // Non-negative after the clamp, so the truncating cast is the floor (no libm
        // call on baseline x86_64, which has no rounding instruction).
        let c0 = (c as i64).min(cols - 2);
        let r0 = (r as i64).min(rows - 2);
        let fc = c - c0 as f64;
        let fr = r - r0 as f64;
        let i = r0 as usize * self.cols + c0 as usize;
        let (n, s) = (&self.heights[i..i + 2], &self.heights[i + self.cols..][..2]);
        let h = [n[0] as f64, n[1] as f64, s[0] as f64, s[1] as f64];
        if h.iter().any(|v| v.is_nan()) {
            return None;
        }
        Some((h, fc, fr))
    }

    /// Bilinear height and its gradient with respect to (column, row) at a
    /// fractional grid point: `(h, ∂h/∂c, ∂h/∂r)`, all NaN where [`Dem::bilinear`] is.
    pub fn bilinear_with_gradient(&self, c: f64, r: f64) -> (f64, f64, f64) {
        let Some(([h00, h01, h10, h11], fc, fr)) = self.cell(c, r) else {
            return (f64::NAN, f64::NAN, f64::NAN);
        };
        let top = h00 + (h01 - h00) * fc;
        let bot = h10 + (h11 - h10) * fc;
        let h = top + (bot - top) * fr;
        let dc = (h01 - h00) * (1.0 - fr) + (h11 - h10) * fr;
        let dr = bot - top;
        (h, dc, dr)
    }

    /// Bilinear height (m) at a map point (metres, x east, y north). NaN outside or
    /// next to a void.
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        let (c, r) = self.map_grid().to_grid(x, y);
        self.bilinear(c, r)
    }

    /// Bilinear height at native coordinates (lon/lat degrees or projected units).
    pub fn height_at_native(&self, xn: f64, yn: f64) -> f64 {
        self.bilinear((xn - self.x0) / self.dx, (self.y0 - yn) / self.dy)
    }

    /// Height (m) and gradient (∂h/∂x east, ∂h/∂y north, dimensionless m/m) at a map
    /// point; NaN where [`Dem::height_at`] is. The gradient is that of the bilinear
    /// interpolant (piecewise constant along each axis within a cell).
    pub fn height_and_gradient(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let g = self.map_grid();
        let (c, r) = g.to_grid(x, y);
        let (h, dc, dr) = self.bilinear_with_gradient(c, r);
        // c grows with x; r grows southwards (against y).
        (h, dc / g.dx, -dr / g.dy)
    }

    /// Map extent covered by the posts: (x_min, x_max, y_min, y_max).
    pub fn map_extent(&self) -> (f64, f64, f64, f64) {
        let g = self.map_grid();
        let (xa, ya) = g.to_map(0.0, (self.rows - 1) as f64);
        let (xb, yb) = g.to_map((self.cols - 1) as f64, 0.0);
        (xa, xb, ya, yb)
    }

    /// A window of the DEM: the posts within `half_w` east–west and `half_h`
    /// north–south (metres) of the map point (`cx`, `cy`), keeping the local frame.
    /// Errors when the window holds fewer than 2×2 posts.
    pub fn crop(&self, cx: f64, cy: f64, half_w: f64, half_h: f64) -> Result<Dem> {
        let g = self.map_grid();
        let (c_lo, r_lo) = g.to_grid(cx - half_w, cy + half_h);
        let (c_hi, r_hi) = g.to_grid(cx + half_w, cy - half_h);
        let c0 = c_lo.ceil().max(0.0) as usize;
        let r0 = r_lo.ceil().max(0.0) as usize;
        let c1 = (c_hi.floor().min((self.cols - 1) as f64)).max(-1.0);
        let r1 = (r_hi.floor().min((self.rows - 1) as f64)).max(-1.0);
        if c1 < c0 as f64 + 1.0 || r1 < r0 as f64 + 1.0 {
            return Err(Error::invalid(
                "crop window",
                format!(
                    "centre ({cx:.1}, {cy:.1}) ± ({half_w}, {half_h}) m holds fewer than 2×2 posts of the DEM"
                ),
            ));
        }
        let (c1, r1) = (c1 as usize, r1 as usize);
        let (nr, nc) = (r1 - r0 + 1, c1 - c0 + 1);
        let mut h = Vec::with_capacity(nr * nc);
        for r in r0..=r1 {
            h.extend_from_slice(&self.heights[r * self.cols + c0..=r * self.cols + c1]);
        }
        let (x0, y0) = self.native_of(c0 as f64, r0 as f64);
        let mut out = Dem::new(nr, nc, h, self.crs.clone(), x0, y0, self.dx, self.dy)?;
        out.frame = self.frame;
        out.vertical_datum = self.vertical_datum.clone();
        out.format = self.format.clone();
        Ok(out)
    }

    /// A statistic to `decimals` decimals for a caption, or `n/a` when it is not
    /// finite ([`Dem::stats`] of an all-void DEM has no heights; of one post, no slope).
    pub fn stat_text(v: f64, decimals: usize) -> String {
        if v.is_finite() {
            format!("{v:.decimals$}")
        } else {
            "n/a".into()
        }
    }

    /// Min, max, mean, standard deviation, void fraction and mean slope.
    pub fn stats(&self) -> DemStats {
        let mut n = 0usize;
        let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut sum = 0.0;
        for &h in &self.heights {
            if !h.is_nan() {
                let h = h as f64;
                n += 1;
                min = min.min(h);
                max = max.max(h);
                sum += h;
            }
        }
        let total = self.heights.len();
        let mean = if n > 0 { sum / n as f64 } else { f64::NAN };
        let var = if n > 0 {
            self.heights
                .iter()
                .filter(|h| !h.is_nan())
                .map(|&h| (h as f64 - mean).powi(2))
                .sum::<f64>()
                / n as f64
        } else {
            f64::NAN
        };
        let (sx, sy) = self.spacing_m();
        let (mut slope_sum, mut ns) = (0.0, 0usize);
        // Central differences at the interior posts; along an axis of only two posts
        // (no interior), the one-sided difference between them at both.
        let inner = |n: usize| if n > 2 { 1..n - 1 } else { 0..n };
        let (rows, cols) = (self.rows, self.cols);
        for r in inner(rows) {
            for c in inner(cols) {
                let (cw, ce) = (c.saturating_sub(1), (c + 1).min(cols - 1));
                let (rn, rs) = (r.saturating_sub(1), (r + 1).min(rows - 1));
                let e = self.post(r, ce) as f64;
                let w = self.post(r, cw) as f64;
                let no = self.post(rn, c) as f64;
                let so = self.post(rs, c) as f64;
                let gx = (e - w) / ((ce - cw) as f64 * sx);
                let gy = (no - so) / ((rs - rn) as f64 * sy);
                let s = (gx * gx + gy * gy).sqrt();
                if s.is_finite() {
                    slope_sum += s.atan();
                    ns += 1;
                }
            }
        }
        DemStats {
            min_m: if n > 0 { min } else { f64::NAN },
            max_m: if n > 0 { max } else { f64::NAN },
            mean_m: mean,
            std_m: var.sqrt(),
            void_fraction: (total - n) as f64 / total as f64,
            mean_slope_deg: if ns > 0 {
                (slope_sum / ns as f64).to_degrees()
            } else {
                f64::NAN
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane() -> Dem {
        // h = 100 + 2·x_east − 3·y_north in map units (projected, 10 m posts).
        let (rows, cols) = (5, 7);
        let mut h = vec![0.0f32; rows * cols];
        for r in 0..rows {
            for c in 0..cols {
                let x = 1000.0 + c as f64 * 10.0;
                let y = 2000.0 - r as f64 * 10.0;
                h[r * cols + c] = (100.0 + 0.2 * x - 0.3 * y) as f32;
            }
        }
        Dem::new(
            rows,
            cols,
            h,
            Crs::Projected {
                epsg: None,
                description: "test".into(),
            },
            1000.0,
            2000.0,
            10.0,
            10.0,
        )
        .unwrap()
    }

    #[test]
    fn bilinear_exact_on_plane_and_gradient() {
        let d = plane();
        for &(x, y) in &[(1003.3, 1987.1), (1060.0, 1960.0), (1000.0, 2000.0)] {
            let (h, gx, gy) = d.height_and_gradient(x, y);
            let want = 100.0 + 0.2 * x - 0.3 * y;
            assert!((h - want).abs() < 1e-3, "{h} vs {want}");
            assert!(
                (gx - 0.2).abs() < 1e-4 && (gy + 0.3).abs() < 1e-4,
                "{gx} {gy}"
            );
        }
        assert!(d.height_at(999.9, 1990.0).is_nan());
        assert!(d.height_at(1030.0, 1959.9).is_nan());
    }

    #[test]
    fn voids_poison_their_cells() {
        let mut d = plane();
        d.heights[2 * 7 + 3] = f32::NAN;
        assert!(d.height_at(1025.0, 1985.0).is_nan()); // cell touching the void
        assert!(d.height_at(1035.0, 1975.0).is_nan());
        assert!(!d.height_at(1005.0, 1995.0).is_nan());
        assert!(d.stats().void_fraction > 0.0);
    }

    #[test]
    fn crop_keeps_heights() {
        let d = plane();
        let c = d.crop(1030.0, 1980.0, 10.0, 10.0).unwrap();
        assert_eq!((c.rows(), c.cols()), (3, 3));
        assert_eq!(c.height_at(1025.0, 1975.0), d.height_at(1025.0, 1975.0));
        assert!(d.crop(5000.0, 0.0, 10.0, 10.0).is_err());
    }
}
