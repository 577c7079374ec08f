//! Altimetry as it is in flight: an outlier-robust likelihood and an unknown vertical
//! offset between the altitude source and the DEM's datum (`[altimeter]`, see
//! [`AltimeterConfig`](crate::pmf::config::AltimeterConfig)).
//!
//! # The likelihood, cell by cell
//!
//! With residual `r = y − h(x) − b(x)` (measured terrain height, DEM height, offset
//! plane below) and `S = σ² + P` (the measurement's variance plus the offset's
//! conditional variance), the likelihood is the mixture
//!
//! ```text
//! p(r) = (1 − ε) N(r; 0, S) + ε (U ∗ N)(r),
//!     U = 1/W on [0, W] (one-sided, the default) or 1/2W on [−W, W] (two-sided)
//! ```
//!
//! with `ε = outlier_probability` and `W = outlier_range`: an outlier is a reading
//! short by a uniform amount, seen through the same Gaussian noise, so the broad
//! component is the uniform smoothed by `N(0, S)`,
//! `u·[Φ((r − lo)/√S) − Φ((r − hi)/√S)]` (no step at the support's ends, where the
//! Gaussian dominates: a step there would make the likelihood jump by `ln(1 + c)`
//! between neighbouring cells). The backends compute, in the log domain and relative
//! to the Gaussian's normalisation, `ℓ' = ln(exp(−r²/2S) + c·q(r))` with
//! `c = ε/(1−ε)·√(2πS)·u` and `q = Φ(a) − Φ(b)` from the same erfc approximation on
//! both backends ([`normal_band`]), as `max + ln(1 + exp(min − max))` so neither term
//! underflows, less `L = ln(1 + c)` so that `ℓ' ≤ 0` as the plain `ℓ` is (the update's
//! unshifted pass relies on it) ([`Outlier::mix`]); the cell-independent
//! `ln(1 − ε) + L` is added by the driver to the evidence and the largest
//! log-likelihood ([`Outlier::log_inlier`]). With `ε = 0` the Gaussian path is
//! untouched.
//!
//! **One-sided.** A radar or laser altimeter over canopy or roofs returns *short*: the
//! agl is too small, so the measured terrain height `y = alt − agl` is too *high* and
//! `r > 0`. The one-sided component excuses only such readings: a cell whose DEM lies
//! above the measured terrain (`r < 0`) is still penalised by the Gaussian alone, so an
//! outlier reading keeps half of its power to reject cells (the cells it would
//! contradict in the "long" direction), where a two-sided component flattens the
//! likelihood for every cell more than a few σ off. It also leaves the 5σ
//! large-innovation test (and re-acquisition) working for readings that are too long.
//!
//! # The offset: a linear-Gaussian conditional (see [`OffsetState`])
//!
//! The offset `b` between the altitude and the DEM datum is carried as a Gaussian
//! conditional on the position, `b | x ~ N(μ + Cᵀ(x − a), P)`: a plane across the grid
//! (value `μ` at the anchor `a`, gradient `C`) with one variance. The update is then
//! the grid update with `y − plane(x)` and `S = σ² + P` (exact for this prior), and each
//! cell's posterior offset is a scalar Kalman (or, with outliers, a responsibility-
//! weighted Kalman) update; those per-cell posteriors are projected back onto the
//! linear-Gaussian form by a weighted least-squares fit on the posterior
//! ([`OffsetState::update`]: their mean, the regression on position, and the average
//! variance plus the fit's residual variance). The prediction treats the position as
//! Gaussian: `C ← (Σ+Q)⁻¹ΣC`, `P ← P + Cᵀ(Σ⁻¹+Q⁻¹)⁻¹C + walk²·dt`.
//!
//! On a planar map with Gaussian noise every step is exact (the per-cell means are
//! linear in the position, the fit has no residual): the filter equals the Kalman
//! filter on (x, y, b). On real terrain it is an approximation where a multimodal
//! posterior's modes imply different offsets (the fit averages them and inflates `P`
//! by the spread: conservative). The cost: the update pass gains two multiply-adds per
//! cell, and the offset's moments take one more pass over the posterior (the host,
//! with the DEM's bilinear height per cell; on the GPU after a read-back of the
//! density) — against a per-cell Rao–Blackwellised grid's three convolutions per
//! prediction (and three fields through every re-grid), or a third grid axis's
//! factor of its bin count.

use crate::pmf::grid::{dem_affine, Grid};
use crate::terrain::Dem;

/// The broad component of the likelihood mixture (module docs), for one update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outlier {
    /// `ln c`, `c = ε/(1−ε) · √(2πS) · U` with `U` the component's density (1/m).
    pub log_c: f64,
    /// `W` (m): the support is `[0, W]` when `one_sided`, else `[−W, W]`.
    pub range: f64,
    pub one_sided: bool,
    /// `ln(1 − ε) + ln(1 + c)`, added by the driver to the evidence and the largest ℓ.
    pub log_inlier: f64,
}

impl Outlier {
    /// The component for outlier probability `eps` in (0, 1), range `w` (m) and the
    /// residual variance `s` (m²).
    pub fn new(eps: f64, w: f64, one_sided: bool, s: f64) -> Outlier {
        let width = if one_sided { w } else { 2.0 * w };
        let log_c =
            (eps / (1.0 - eps)).ln() + 0.5 * (2.0 * std::f64::consts::PI * s).ln() - width.ln();
        Outlier {
            log_c,
            range: w,
            one_sided,
            log_inlier: (1.0 - eps).ln() + log_c.exp().ln_1p(),
        }
    }

    /// The lower end of the support (m): 0 one-sided, `−W` two-sided.
    pub fn lower(&self) -> f64 {
        if self.one_sided {
            0.0
        } else {
            -self.range
        }
    }

    /// `ln(e^g + c·q(r)) − ln(1 + c)` (≤ 0) for the Gaussian part `g = −r²/2S`
    /// (module docs); `isd` is `1/√S`.
    #[inline]
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(q > …)`: also true for NaN
    pub fn mix(&self, g: f64, r: f64, isd: f64) -> f64 {
        let l = self.log_c.exp().ln_1p();
        let q = normal_band((r - self.lower()) * isd, (r - self.range) * isd);
        if !(q > MIN_BAND) {
            return g - l;
        }
        let b = self.log_c + q.ln();
        let (hi, lo) = if g > b { (g, b) } else { (b, g) };
        hi + (lo - hi).exp().ln_1p() - l
    }

    /// The Gaussian's share of the mixture at `r`: `exp(g − ln(1 + c) − mix)`.
    #[inline]
    pub fn responsibility(&self, g: f64, r: f64, isd: f64) -> f64 {
        (g - self.log_c.exp().ln_1p() - self.mix(g, r, isd))
            .exp()
            .min(1.0)
    }

    /// The range as the GPU's `out_range` carries it: `W` one-sided, `−W` two-sided.
    pub fn signed_range(&self) -> f64 {
        if self.one_sided {
            self.range
        } else {
            -self.range
        }
    }
}

/// Below this `q` the outlier component is left out (the f32 shader's `exp(−x²)`
/// underflows there too).
pub const MIN_BAND: f64 = 1e-37;

/// Upper tail `Q(z) = ½ erfc(z/√2)` of the standard normal for `z ≥ 0`, by Abramowitz
/// & Stegun 7.1.26 (|error| ≤ 1.5e-7 in erf); `common::normal_tail` in the shaders is
/// the same formula in f32.
#[inline]
pub fn normal_tail(z: f64) -> f64 {
    let x = z * std::f64::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let p = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    0.5 * p * (-x * x).exp()
}

/// `Φ(a) − Φ(b)` for `a ≥ b`, from upper tails only (no cancellation of values near
/// 1).
#[inline]
pub fn normal_band(a: f64, b: f64) -> f64 {
    if b >= 0.0 {
        normal_tail(b) - normal_tail(a)
    } else if a <= 0.0 {
        normal_tail(-a) - normal_tail(-b)
    } else {
        1.0 - normal_tail(a) - normal_tail(-b)
    }
}

/// The offset plane `b(x) = value + gradient·(x − anchor)` (m; map frame).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Plane {
    pub value: f64,
    pub anchor: [f64; 2],
    pub gradient: [f64; 2],
}

impl Plane {
    /// The plane's height at map point `p` (m).
    #[inline]
    pub fn at(&self, p: [f64; 2]) -> f64 {
        self.value
            + self.gradient[0] * (p[0] - self.anchor[0])
            + self.gradient[1] * (p[1] - self.anchor[1])
    }

    /// The plane on `grid` as `(b at cell (0, 0), step per i, step per j)` (m).
    pub fn on_grid(&self, grid: &Grid) -> (f64, f64, f64) {
        let p00 = grid.cell_to_map(0, 0);
        let (ex, ey) = grid.axes();
        let g = self.gradient;
        (
            self.at(p00),
            grid.dx * (g[0] * ex[0] + g[1] * ex[1]),
            grid.dy * (g[0] * ey[0] + g[1] * ey[1]),
        )
    }
}

/// What a backend's update subtracts and mixes in beyond the Gaussian of
/// [`Measurement`](crate::pmf::Measurement) (the default: nothing, today's update).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LikelihoodTerms {
    /// The offset plane subtracted from every cell's residual.
    pub plane: Plane,
    /// The broad component, `None`: Gaussian only.
    pub outlier: Option<Outlier>,
}

impl LikelihoodTerms {
    /// Whether these terms leave the update as it is without them.
    pub fn is_plain(&self) -> bool {
        self.outlier.is_none() && self.plane == Plane::default()
    }
}

/// The offset's Gaussian conditional on the position (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetState {
    /// `μ + Cᵀ(x − a)`.
    pub plane: Plane,
    /// Conditional variance `P` (m²).
    pub var: f64,
}

/// Posterior-weighted sums of one update's per-cell offset posteriors
/// ([`offset_moments`]), positions relative to the grid's centre (m).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OffsetMoments {
    /// Σπ (the posterior's total).
    pub w: f64,
    /// Σπ·d (d = x − centre).
    pub d: [f64; 2],
    /// Σπ·d dᵀ as (xx, xy, yy).
    pub dd: [f64; 3],
    /// Σπ·t, t = ρ K r the cell's shift of the offset mean.
    pub t: f64,
    /// Σπ·t·d.
    pub td: [f64; 2],
    /// Σπ·t².
    pub tt: f64,
    /// Σπ·v, v the cell's posterior offset variance.
    pub v: f64,
}

/// 2×2 symmetric inverse of (a, b, d) = [[a, b], [b, d]]; `None` when singular.
fn inv2(a: f64, b: f64, d: f64) -> Option<(f64, f64, f64)> {
    let det = a * d - b * b;
    let scale = (a * a + 2.0 * b * b + d * d).max(1e-300);
    (det > 1e-12 * scale && det.is_finite()).then(|| (d / det, -b / det, a / det))
}

/// `M v` for symmetric M = (a, b, d).
fn mul(m: (f64, f64, f64), v: [f64; 2]) -> [f64; 2] {
    [m.0 * v[0] + m.1 * v[1], m.1 * v[0] + m.2 * v[1]]
}

impl OffsetState {
    /// The prior: offset 0 ± `sigma` (m), no dependence on position.
    pub fn new(sigma: f64) -> OffsetState {
        OffsetState {
            plane: Plane::default(),
            var: sigma * sigma,
        }
    }

    /// The prediction over one step: odometry `shift` (m), process noise `q` (m²),
    /// position covariance `sigma` of the posterior before it (m²), offset random walk
    /// `walk` (m/√s) over `dt` (s). Module docs.
    pub fn predict(&mut self, shift: [f64; 2], q: [[f64; 2]; 2], sigma: [[f64; 2]; 2], w: f64) {
        let p = &mut self.plane;
        p.anchor = [p.anchor[0] + shift[0], p.anchor[1] + shift[1]];
        let s = (sigma[0][0], sigma[0][1], sigma[1][1]);
        let sq = (s.0 + q[0][0], s.1 + q[0][1], s.2 + q[1][1]);
        if let Some(isq) = inv2(sq.0, sq.1, sq.2) {
            let c = p.gradient;
            let sc = mul(s, c);
            let c2 = mul(isq, sc);
            // Cᵀ(Σ − Σ(Σ+Q)⁻¹Σ)C = Cᵀ Σ C − (ΣC)ᵀ(Σ+Q)⁻¹(ΣC).
            let lost = (c[0] * sc[0] + c[1] * sc[1]) - (sc[0] * c2[0] + sc[1] * c2[1]);
            p.gradient = c2;
            self.var += lost.max(0.0);
        }
        self.var += w;
    }

    /// The update from the posterior's [`OffsetMoments`] on a grid centred at
    /// `centre`: the weighted least-squares fit of the module docs.
    pub fn update(&mut self, m: &OffsetMoments, centre: [f64; 2]) {
        if !(m.w > 0.0 && m.w.is_finite()) {
            return;
        }
        let iw = 1.0 / m.w;
        let md = [m.d[0] * iw, m.d[1] * iw];
        let s = (
            m.dd[0] * iw - md[0] * md[0],
            m.dd[1] * iw - md[0] * md[1],
            m.dd[2] * iw - md[1] * md[1],
        );
        let et = m.t * iw;
        let cdt = [m.td[0] * iw - md[0] * et, m.td[1] * iw - md[1] * et];
        let var_t = (m.tt * iw - et * et).max(0.0);
        let mean_x = [centre[0] + md[0], centre[1] + md[1]];
        let c = self.plane.gradient;
        let value = self.plane.at(mean_x) + et;
        let var_m = (c[0] * mul(s, c)[0] + c[1] * mul(s, c)[1])
            + 2.0 * (c[0] * cdt[0] + c[1] * cdt[1])
            + var_t;
        let c2 = match inv2(s.0, s.1, s.2) {
            Some(is) => {
                let dc = mul(is, cdt);
                [c[0] + dc[0], c[1] + dc[1]]
            }
            None => c,
        };
        let sc2 = mul(s, c2);
        let explained = c2[0] * sc2[0] + c2[1] * sc2[1];
        self.plane = Plane {
            value,
            anchor: mean_x,
            gradient: c2,
        };
        self.var = m.v * iw + (var_m - explained).max(0.0);
    }

    /// Forgets the dependence on position (a re-acquisition resets the density):
    /// `P ← P + CᵀΣC`, `C ← 0`, anchored at `mean`.
    pub fn marginalise(&mut self, mean: [f64; 2], sigma: [[f64; 2]; 2]) {
        let c = self.plane.gradient;
        let s = (sigma[0][0], sigma[0][1], sigma[1][1]);
        let sc = mul(s, c);
        self.var += (c[0] * sc[0] + c[1] * sc[1]).max(0.0);
        self.plane = Plane {
            value: self.plane.at(mean),
            anchor: mean,
            gradient: [0.0; 2],
        };
    }

    /// The offset's marginal mean and σ at the position mean `mean` with covariance
    /// `sigma` (m).
    pub fn marginal(&self, mean: [f64; 2], sigma: [[f64; 2]; 2]) -> (f64, f64) {
        let c = self.plane.gradient;
        let s = (sigma[0][0], sigma[0][1], sigma[1][1]);
        let sc = mul(s, c);
        let v = self.var + (c[0] * sc[0] + c[1] * sc[1]).max(0.0);
        (self.plane.at(mean), v.sqrt())
    }
}

/// One update's [`OffsetMoments`] from the posterior `density` on `grid` over `dem`:
/// per cell `r = y − h − b(x)`, the Gaussian's responsibility `ρ = exp(g − ℓ')` (1
/// without outliers), `t = ρ K r`, `v = P − ρ K P + ρ(1−ρ) K² r²` with `K = P/S`.
/// Cells without mass or without a DEM height are skipped. f64 throughout.
#[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(p > 0)`: also true for NaN
pub fn offset_moments(
    grid: &Grid,
    density: &[f64],
    dem: &Dem,
    y: f64,
    s: f64,
    state: &OffsetState,
    outlier: Option<&Outlier>,
) -> OffsetMoments {
    let aff = dem_affine(grid, dem);
    let (b00, bi, bj) = state.plane.on_grid(grid);
    let (k, p) = (state.var / s, state.var);
    let isd = 1.0 / s.sqrt();
    let mut m = OffsetMoments::default();
    for (idx, &pi) in density.iter().enumerate() {
        if !(pi > 0.0) {
            continue;
        }
        let (i, j) = ((idx % grid.nx) as f64, (idx / grid.nx) as f64);
        let h = dem.bilinear(
            aff[0] + i * aff[1] + j * aff[2],
            aff[3] + i * aff[4] + j * aff[5],
        );
        if h.is_nan() {
            continue;
        }
        let r = y - h - (b00 + i * bi + j * bj);
        let g = -0.5 * r * r / s;
        let rho = outlier.map_or(1.0, |o| o.responsibility(g, r, isd));
        let t = rho * k * r;
        let v = p - rho * k * p + rho * (1.0 - rho) * k * k * r * r;
        let (u, w) = grid.offset(idx % grid.nx, idx / grid.nx);
        let (ex, ey) = grid.axes();
        let d = [u * ex[0] + w * ey[0], u * ex[1] + w * ey[1]];
        m.w += pi;
        m.d[0] += pi * d[0];
        m.d[1] += pi * d[1];
        m.dd[0] += pi * d[0] * d[0];
        m.dd[1] += pi * d[0] * d[1];
        m.dd[2] += pi * d[1] * d[1];
        m.t += pi * t;
        m.td[0] += pi * t * d[0];
        m.td[1] += pi * t * d[1];
        m.tt += pi * t * t;
        m.v += pi * v;
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixture_is_log_sum_and_one_sided() {
        let o = Outlier::new(0.05, 60.0, true, 25.0);
        let isd = 0.2;
        let g: f64 = -0.5 * 30.0 * 30.0 / 25.0;
        let l = o.log_c.exp().ln_1p();
        // Mid-support: q ≈ 1.
        let want = (g.exp() + o.log_c.exp()).ln() - l;
        assert!((o.mix(g, 30.0, isd) - want).abs() < 1e-6);
        // A long reading (r < 0, 6σ below the support) is not excused.
        assert!((o.mix(g, -30.0, isd) - (g - l)).abs() < 1e-3);
        assert!(o.responsibility(g, -30.0, isd) > 0.999);
        assert!(o.responsibility(g, 30.0, isd) < 1e-3);
        let two = Outlier::new(0.05, 60.0, false, 25.0);
        assert!(two.mix(g, -30.0, isd) > g + 5.0);
        // At the support's end the band is one half: smooth, no step.
        assert!((normal_band(0.0, -12.0) - 0.5).abs() < 1e-6);
        assert!((normal_band(1.0, -1.0) - 0.682_689_5).abs() < 1e-6);
        // ℓ' stays ≤ 0 (the unshifted update pass needs it).
        for r in [-3.0, 0.0, 0.5, 2.0, 10.0] {
            assert!(o.mix(-0.02 * r * r, r, isd) <= 0.0);
        }
    }

    #[test]
    fn linear_gaussian_update_is_the_kalman_update() {
        // Flat posterior moments: t = K r for every cell with r constant ⇒ the mean moves
        // by K r and the variance is P σ²/S.
        let mut st = OffsetState::new(10.0);
        let (s2, r) = (25.0, 7.0);
        let s = st.var + s2;
        let k = st.var / s;
        let m = OffsetMoments {
            w: 1.0,
            d: [0.0; 2],
            dd: [4.0, 0.0, 9.0],
            t: k * r,
            td: [0.0; 2],
            tt: (k * r) * (k * r),
            v: st.var - k * st.var,
        };
        st.update(&m, [0.0; 2]);
        assert!((st.plane.value - k * r).abs() < 1e-12);
        assert!((st.var - 100.0 * 25.0 / 125.0).abs() < 1e-9);
    }
}
