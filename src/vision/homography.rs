//! Homography estimation: the DLT, a Sampson-error refinement and a seeded MSAC wrapper.
//!
//! # What is computed
//!
//! Given pixel correspondences `p0_i ↔ p1_i` of ground points seen in two frames and
//! the intrinsics `A`, [`estimate`] returns the **calibrated** homography `H` with
//! `x1 ∼ H x0` for `x = A⁻¹ p`, scaled so that its second singular value is 1 and
//! signed so that `x1ᵀ H x0 > 0` (positive depth: the points lie in front of both
//! cameras). That is the `H = R + T Nᵀ / d` of [`mod@super::decompose`].
//!
//! 1. **DLT** ([`dlt`]): the paper's Kronecker form. `x1 × (H x0) = 0` is
//!    `(x0ᵀ ⊗ x̂1) vec(H) = 0` (`vec` stacks columns): three rows per point, of rank 2.
//!    The rows are stacked into a `3n × 9` system whose right singular vector of the
//!    smallest singular value is `vec(H)`. With `n ≥ 4` there are at least 12 rows, so
//!    nalgebra's thin SVD has all 9 right singular vectors. The DLT runs on calibrated
//!    coordinates additionally Hartley-normalised (centroid at the origin, mean distance
//!    √2); the normalisation is undone before `H` is scaled, so the σ₂ normalisation
//!    is that of the calibrated `H` (normalising the pixel homography first is wrong).
//! 2. **Refinement** ([`refine`], optional, on by default): Levenberg–Marquardt on the
//!    Sampson error, the first-order geometric distance of each correspondence to the
//!    homography, expressed in **pixels** through `∂x/∂p = A⁻¹` (so it is the maximum
//!    likelihood estimate to first order for isotropic Gaussian pixel noise in both
//!    images). At 2 km, 45° FOV and 0.5 px noise it cuts the median translation error
//!    of the DLT by about 8 % with 100 points and 3 % with 1000 (measured over 400 and
//!    200 seeded pairs); it never increases the cost, and it supplies the Jacobian for
//!    the covariance.
//! 3. **Robust** (optional, [`RansacOptions`]): MSAC (RANSAC scored by the truncated
//!    squared Sampson distance) with a seeded ChaCha8 generator, minimal samples of 4
//!    checked for collinear triples, local optimisation of every new best model (up to
//!    4 DLT refits on its inliers, kept while the MSAC cost falls: LO-RANSAC, Chum,
//!    Matas & Kittler 2003), the adaptive stopping rule, and a final refit (DLT +
//!    refinement) on all inliers repeated until the inlier set is stable.
//!
//! # Failures
//!
//! Fewer than 4 points, lists of different lengths, NaN or infinite coordinates, all
//! points of a frame collinear, a DLT system with more than one null vector (repeated
//! points, 3 of 4 collinear) and too few RANSAC inliers are [`VisionError`]s.
//! A near-pure rotation is detected later, on `T/d` ([`mod@super::decompose`]).

use super::camera::Intrinsics;
use super::error::{VResult, VisionError};
use super::linalg::skew;
use nalgebra::{DMatrix, Matrix2, Matrix3, SMatrix, SVector, SymmetricEigen, Vector2, Vector3};

/// Re-exported where the homography's σ₂ normalisation uses it.
pub use super::linalg::singular_values3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A 9-vector (a homography's entries, row-major).
pub type Vector9 = SVector<f64, 9>;
/// A 9 × 9 matrix (covariance of a homography's entries, row-major).
pub type Matrix9 = SMatrix<f64, 9, 9>;

/// Options of the robust (MSAC) estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacOptions {
    /// Inlier threshold on the Sampson distance (px), finite and > 0. Default 2 px
    /// (4σ for the paper's 0.5 px noise).
    pub threshold_px: f64,
    /// Probability of drawing at least one all-inlier sample, in (0, 1). Default 0.999.
    pub confidence: f64,
    /// Most minimal samples drawn, ≥ 1. Default 2000.
    pub max_iterations: usize,
    /// Seed of the sampler. Default 0.
    pub seed: u64,
}

impl Default for RansacOptions {
    fn default() -> Self {
        RansacOptions {
            threshold_px: 2.0,
            confidence: 0.999,
            max_iterations: 2000,
            seed: 0,
        }
    }
}

impl RansacOptions {
    /// Checks the ranges documented on the fields.
    pub fn validate(&self) -> VResult<()> {
        if !(self.threshold_px.is_finite() && self.threshold_px > 0.0) {
            return Err(VisionError::param(
                "RANSAC threshold",
                format!("{} px: must be finite and > 0", self.threshold_px),
            ));
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return Err(VisionError::param(
                "RANSAC confidence",
                format!("{}: must lie in (0, 1)", self.confidence),
            ));
        }
        if self.max_iterations == 0 {
            return Err(VisionError::param("RANSAC iterations", "must be ≥ 1"));
        }
        Ok(())
    }
}

/// Options of [`estimate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateOptions {
    /// Refine the DLT by Levenberg–Marquardt on the Sampson error. Default true.
    pub refine: bool,
    /// Most refinement iterations, ≥ 1 when `refine`. Default 20.
    pub max_refine_iterations: usize,
    /// Robust estimation; `None` (default) fits all points.
    pub ransac: Option<RansacOptions>,
    /// Fewest RANSAC inliers accepted, ≥ 4. Default 8. (Without RANSAC 4 points are
    /// enough.)
    pub min_inliers: usize,
}

impl Default for EstimateOptions {
    fn default() -> Self {
        EstimateOptions {
            refine: true,
            max_refine_iterations: 20,
            ransac: None,
            min_inliers: 8,
        }
    }
}

impl EstimateOptions {
    /// Checks the ranges documented on the fields.
    pub fn validate(&self) -> VResult<()> {
        if self.refine && self.max_refine_iterations == 0 {
            return Err(VisionError::param(
                "refinement iterations",
                "must be ≥ 1 when refining",
            ));
        }
        if self.min_inliers < 4 {
            return Err(VisionError::param(
                "minimum inliers",
                format!("{}: must be ≥ 4", self.min_inliers),
            ));
        }
        if let Some(r) = &self.ransac {
            r.validate()?;
        }
        Ok(())
    }
}

/// The result of [`estimate`].
#[derive(Debug, Clone, PartialEq)]
pub struct HomographyEstimate {
    /// The calibrated homography (`x1 ∼ H x0`), σ₂(H) = 1, `x1ᵀ H x0 > 0`.
    pub h: Matrix3<f64>,
    /// Which correspondences were used (all `true` without RANSAC).
    pub inliers: Vec<bool>,
    /// Number of `true` in `inliers`.
    pub n_inliers: usize,
    /// RMS Sampson distance of the inliers (px).
    pub rms_px: f64,
    /// Pixel noise estimated from the residuals, `√(cost / (2n − 8))` (px per
    /// coordinate); `None` with exactly 4 inliers (no redundancy).
    pub sigma_px: Option<f64>,
    /// Covariance of the entries of `h` (row-major) for a pixel noise of 1 px per
    /// coordinate, from the linearised Sampson residuals: multiply by σ². Defined up to
    /// the scale gauge of `H` (it is singular along `h`); everything downstream of `H`
    /// is invariant to its scale.
    pub cov_h_per_px2: Matrix9,
    /// Minimal samples drawn by RANSAC (0 without it).
    pub ransac_iterations: usize,
}

impl HomographyEstimate {
    /// The pixel homography `G = A H A⁻¹` (`p1 ∼ G p0`), scaled so that `G₃₃ = 1` when
    /// that entry is not zero.
    pub fn pixel_homography(&self, k: &Intrinsics) -> Matrix3<f64> {
        let g = k.matrix() * self.h * k.inverse();
        if g[(2, 2)].abs() > 1e-300 {
            g / g[(2, 2)]
        } else {
            g
        }
    }
}

/// Checks lengths, the minimum count and finiteness of two point lists.
fn validate_points(p0: &[Vector2<f64>], p1: &[Vector2<f64>]) -> VResult<()> {
    if p0.len() != p1.len() {
        return Err(VisionError::LengthMismatch {
            p0: p0.len(),
            p1: p1.len(),
        });
    }
    if p0.len() < 4 {
        return Err(VisionError::TooFewPoints {
            got: p0.len(),
            need: 4,
        });
    }
    for (name, pts) in [("p0", p0), ("p1", p1)] {
        if let Some(i) = pts
            .iter()
            .position(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            return Err(VisionError::NonFinite {
                what: name.into(),
                index: i,
            });
        }
    }
    Ok(())
}

/// Hartley normalisation of a point set: `T` with the centroid at the origin and mean
/// distance √2. `None` when all points coincide.
fn hartley(pts: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    let n = pts.len() as f64;
    let c = pts.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let mean_d = pts.iter().map(|p| (p - c).norm()).sum::<f64>() / n;
    if !(mean_d > 0.0 && mean_d.is_finite()) {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_d;
    Some(Matrix3::new(
        s,
        0.0,
        -s * c.x,
        0.0,
        s,
        -s * c.y,
        0.0,
        0.0,
        1.0,
    ))
}

/// Ratio `√(λ_min/λ_max)` of a point set's scatter matrix (0 when collinear or
/// coincident).
pub fn spread_ratio(pts: &[Vector2<f64>]) -> f64 {
    let n = pts.len() as f64;
    let c = pts.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in pts {
        let d = p - c;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    let tr = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    let disc = (0.25 * tr * tr - det).max(0.0).sqrt();
    let l1 = 0.5 * tr + disc;
    if !(l1 > 0.0) {
        return 0.0;
    }
    // λ_min = det/λ_max is more accurate than the difference when λ_min ≪ λ_max.
    let l2 = (det / l1).max(0.0);
    (l2 / l1).sqrt()
}

/// Below this spread ratio a frame's points count as collinear.
const COLLINEAR_RATIO: f64 = 1e-7;
/// Below this ratio σ₈/σ₁ the DLT system counts as rank-deficient.
const RANK_RATIO: f64 = 1e-10;

/// The DLT core on points already validated: Hartley normalisation, the Kronecker
/// system, its null vector, de-normalisation; `H` scaled to unit Frobenius norm.
fn dlt_core(x0: &[Vector2<f64>], x1: &[Vector2<f64>]) -> VResult<Matrix3<f64>> {
    let t0 = hartley(x0).ok_or(VisionError::Collinear {
        frame: 0,
        ratio: 0.0,
    })?;
    let t1 = hartley(x1).ok_or(VisionError::Collinear {
        frame: 1,
        ratio: 0.0,
    })?;
    let n = x0.len();
    let mut m = DMatrix::<f64>::zeros(3 * n, 9);
    for i in 0..n {
        let a = t0 * Vector3::new(x0[i].x, x0[i].y, 1.0);
        let b = t1 * Vector3::new(x1[i].x, x1[i].y, 1.0);
        let bh = skew(&b);
        // Row block x0ᵀ ⊗ x̂1: columns 3j..3j+3 hold a_j · x̂1 (column-major vec(H)).
        for j in 0..3 {
            for r in 0..3 {
                for c in 0..3 {
                    m[(3 * i + r, 3 * j + c)] = a[j] * bh[(r, c)];
                }
            }
        }
    }
    let svd = m.svd(false, true);
    let v_t = svd.v_t.ok_or_else(|| VisionError::Degenerate {
        why: "SVD did not return V".into(),
    })?;
    // Sort singular values ourselves (robust to any ordering convention).
    let s = &svd.singular_values;
    let mut order: Vec<usize> = (0..s.len()).collect();
    order.sort_by(|&i, &j| s[j].partial_cmp(&s[i]).unwrap_or(std::cmp::Ordering::Equal));
    if s.len() < 9 {
        return Err(VisionError::Degenerate {
            why: format!("{} singular values", s.len()),
        });
    }
    let s_max = s[order[0]];
    let s8 = s[order[7]];
    if !(s_max.is_finite() && s_max > 0.0) || s8 / s_max < RANK_RATIO {
        return Err(VisionError::Degenerate {
            why: format!("σ₈/σ₁ = {:.3e}", s8 / s_max),
        });
    }
    let hv = v_t.row(order[8]);
    // Column-major reshape.
    let hn = Matrix3::new(
        hv[0], hv[3], hv[6], hv[1], hv[4], hv[7], hv[2], hv[5], hv[8],
    );
    let t1_inv = t1.try_inverse().ok_or(VisionError::Singular {
        what: "Hartley normalisation".into(),
    })?;
    let h = t1_inv * hn * t0;
    let f = h.norm();
    if !(f > 0.0 && f.is_finite()) {
        return Err(VisionError::Degenerate {
            why: "zero homography".into(),
        });
    }
    Ok(h / f)
}

/// The DLT homography `x1 ∼ H x0` of any coordinates (pixels or calibrated), at least 4
/// points, scaled to unit Frobenius norm (sign arbitrary). Errors on fewer than 4
/// points, length mismatch, non-finite values, collinear point sets or a
/// rank-deficient system.
pub fn dlt(x0: &[Vector2<f64>], x1: &[Vector2<f64>]) -> VResult<Matrix3<f64>> {
    validate_points(x0, x1)?;
    check_spread(x0, x1)?;
    dlt_core(x0, x1)
}

fn check_spread(x0: &[Vector2<f64>], x1: &[Vector2<f64>]) -> VResult<()> {
    for (frame, pts) in [(0, x0), (1, x1)] {
        let ratio = spread_ratio(pts);
        if !(ratio >= COLLINEAR_RATIO) {
            return Err(VisionError::Collinear { frame, ratio });
        }
    }
    Ok(())
}

/// Scales a calibrated homography so that σ₂ = 1 and flips its sign so that most
/// points have `x1ᵀ H x0 > 0` (positive depth). Errors when σ₂ is zero.
pub fn normalize_calibrated(
    h: &Matrix3<f64>,
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
) -> VResult<Matrix3<f64>> {
    let s2 = singular_values3(h)[1];
    if !(s2 > 0.0 && s2.is_finite()) {
        return Err(VisionError::Degenerate {
            why: format!("σ₂(H) = {s2}"),
        });
    }
    let h = h / s2;
    let positive = x0
        .iter()
        .zip(x1)
        .filter(|(a, b)| Vector3::new(b.x, b.y, 1.0).dot(&(h * Vector3::new(a.x, a.y, 1.0))) > 0.0)
        .count();
    Ok(if 2 * positive >= x0.len() { h } else { -h })
}

/// The parts of the Sampson residual that are linear in `H`: the algebraic error
/// `e = (e1, e2)`, the two independent rows of `x1 × (H x0)`, and the rows of its
/// Jacobian with respect to the four pixel coordinates, `p1a, p1b` (of `e1`, by
/// frame-0 and frame-1 pixels) and `p2a, p2b` (of `e2`). Being linear in `H`, the same
/// function evaluated at a direction `D` gives their derivatives along `D`.
#[derive(Clone, Copy)]
struct SampsonLinear {
    e: [f64; 2],
    p: [[f64; 2]; 4],
}

#[inline(always)]
fn sampson_linear(
    h: &Matrix3<f64>,
    a: &Vector2<f64>,
    b: &Vector2<f64>,
    jp: &Matrix2<f64>,
) -> SampsonLinear {
    let y1 = h[(0, 0)] * a.x + h[(0, 1)] * a.y + h[(0, 2)];
    let y2 = h[(1, 0)] * a.x + h[(1, 1)] * a.y + h[(1, 2)];
    let y3 = h[(2, 0)] * a.x + h[(2, 1)] * a.y + h[(2, 2)];
    let (u, v) = (b.x, b.y);
    let e1 = v * y3 - y2;
    let e2 = y1 - u * y3;
    // Jacobians with respect to the calibrated (a, b) and (u, v) ...
    let j1a = [v * h[(2, 0)] - h[(1, 0)], v * h[(2, 1)] - h[(1, 1)]];
    let j1b = [0.0, y3];
    let j2a = [h[(0, 0)] - u * h[(2, 0)], h[(0, 1)] - u * h[(2, 1)]];
    let j2b = [-y3, 0.0];
    // ... then to pixels: row · jp.
    let row = |r: [f64; 2]| -> [f64; 2] {
        [
            r[0] * jp[(0, 0)] + r[1] * jp[(1, 0)],
            r[0] * jp[(0, 1)] + r[1] * jp[(1, 1)],
        ]
    };
    SampsonLinear {
        e: [e1, e2],
        p: [row(j1a), row(j1b), row(j2a), row(j2b)],
    }
}

/// The whitening of [`SampsonLinear`]: `L` with `L Lᵀ = J Jᵀ` (`l11, l21, l22`) and
/// `r = L⁻¹ e`; `None` when `J Jᵀ` is not positive definite.
#[inline(always)]
fn sampson_whiten(s: &SampsonLinear) -> Option<([f64; 3], [f64; 2])> {
    let [p1a, p1b, p2a, p2b] = s.p;
    let c11 = p1a[0] * p1a[0] + p1a[1] * p1a[1] + p1b[0] * p1b[0] + p1b[1] * p1b[1];
    let c12 = p1a[0] * p2a[0] + p1a[1] * p2a[1] + p1b[0] * p2b[0] + p1b[1] * p2b[1];
    let c22 = p2a[0] * p2a[0] + p2a[1] * p2a[1] + p2b[0] * p2b[0] + p2b[1] * p2b[1];
    if !(c11 > 0.0) {
        return None;
    }
    let l11 = c11.sqrt();
    let l21 = c12 / l11;
    let d = c22 - l21 * l21;
    if !(d > 0.0) {
        return None;
    }
    let l22 = d.sqrt();
    let r1 = s.e[0] / l11;
    let r2 = (s.e[1] - l21 * r1) / l22;
    Some(([l11, l21, l22], [r1, r2]))
}

/// The residual given when `J Jᵀ` is singular (a degenerate correspondence): large, so
/// that robust scoring treats it as an outlier.
const SAMPSON_HUGE: f64 = 1e6;

/// The whitened Sampson residual of one correspondence (2 values): `L⁻¹ e`, with `e`
/// the two independent rows of `x1 × (H x0)` and `L Lᵀ = J Jᵀ`, `J` the Jacobian of `e`
/// with respect to the four **pixel** coordinates (`jp = ∂x/∂p`). Its squared norm is
/// the squared Sampson distance in px².
#[inline]
pub fn sampson_residual(
    h: &Matrix3<f64>,
    a: &Vector2<f64>,
    b: &Vector2<f64>,
    jp: &Matrix2<f64>,
) -> [f64; 2] {
    match sampson_whiten(&sampson_linear(h, a, b, jp)) {
        Some((_, r)) => r,
        None => [SAMPSON_HUGE, SAMPSON_HUGE],
    }
}

/// [`sampson_residual`] and its exact derivatives along `P` directions `D_k` of `H`
/// (`∂r/∂H · D_k`, px per unit of the direction). `e` and `J` are linear in `H`, so their
/// derivatives are the linear parts (`SampsonLinear`) at `D_k`; the whitening is differentiated by the
/// chain rule: with `c = J Jᵀ` and its Cholesky factor `l`,
/// `dl11 = dc11 / 2l11`, `dl21 = (dc12 − l21 dl11) / l11`, `dl22 = (dc22 − 2 l21 dl21) / 2l22`,
/// `dr1 = (de1 − r1 dl11) / l11`, `dr2 = (de2 − dl21 r1 − l21 dr1 − r2 dl22) / l22`.
/// A degenerate correspondence gives the large residual and zero derivatives.
#[inline]
pub fn sampson_residual_derivatives<const P: usize>(
    h: &Matrix3<f64>,
    dirs: &[Matrix3<f64>; P],
    a: &Vector2<f64>,
    b: &Vector2<f64>,
    jp: &Matrix2<f64>,
) -> ([f64; 2], [[f64; 2]; P]) {
    let s = sampson_linear(h, a, b, jp);
    let Some(([l11, l21, l22], [r1, r2])) = sampson_whiten(&s) else {
        return ([SAMPSON_HUGE, SAMPSON_HUGE], [[0.0; 2]; P]);
    };
    let l = [l11, l21, l22, 1.0 / l11, 1.0 / l22];
    let [p1a, p1b, p2a, p2b] = s.p;
    let mut out = [[0.0; 2]; P];
    for (o, d) in out.iter_mut().zip(dirs) {
        let ds = sampson_linear(d, a, b, jp);
        let [q1a, q1b, q2a, q2b] = ds.p;
        let dc11 = 2.0 * (dot2(p1a, q1a) + dot2(p1b, q1b));
        let dc12 = dot2(q1a, p2a) + dot2(p1a, q2a) + dot2(q1b, p2b) + dot2(p1b, q2b);
        let dc22 = 2.0 * (dot2(p2a, q2a) + dot2(p2b, q2b));
        *o = whitened_derivative(l, [r1, r2], ds.e, [dc11, dc12, dc22]);
    }
    ([r1, r2], out)
}

#[inline(always)]
fn dot2(x: [f64; 2], y: [f64; 2]) -> f64 {
    x[0] * y[0] + x[1] * y[1]
}

/// The derivative of `r = L⁻¹ e` given those of `e` and of `c = J Jᵀ` (the chain rule
/// through the Cholesky factor, see [`sampson_residual_derivatives`]).
#[inline(always)]
fn whitened_derivative(l: [f64; 5], r: [f64; 2], de: [f64; 2], dc: [f64; 3]) -> [f64; 2] {
    // l = [l11, l21, l22, 1/l11, 1/l22]
    let [_, l21, _, i11, i22] = l;
    let dl11 = 0.5 * dc[0] * i11;
    let dl21 = (dc[1] - l21 * dl11) * i11;
    let dl22 = 0.5 * (dc[2] - 2.0 * l21 * dl21) * i22;
    let dr1 = (de[0] - r[0] * dl11) * i11;
    let dr2 = (de[1] - dl21 * r[0] - l21 * dr1 - r[1] * dl22) * i22;
    [dr1, dr2]
}

/// [`sampson_residual`] of `H = R + t nᵀ` and its exact derivatives with respect to
/// the three entries of `t` (the AHRS solve for `T/d`; equal to
/// [`sampson_residual_derivatives`] along `e_q nᵀ`, in closed form). With `s = n·x0`
/// (`x0` homogeneous), `∂y/∂t_q = s e_q`, so `∂e/∂t = s (0, 1), s (−1, 0), s (v, −u)`
/// for `q = 0, 1, 2`, and the pixel Jacobian's rows change by multiples of
/// `N = [n0, n1]·jp` and of `jp`'s rows; `∂(J Jᵀ)` then takes six dot products per
/// correspondence.
#[inline]
pub fn sampson_residual_t_derivatives(
    h: &Matrix3<f64>,
    n: &Vector3<f64>,
    a: &Vector2<f64>,
    b: &Vector2<f64>,
    jp: &Matrix2<f64>,
) -> ([f64; 2], [[f64; 2]; 3]) {
    let lin = sampson_linear(h, a, b, jp);
    let Some(([l11, l21, l22], r)) = sampson_whiten(&lin) else {
        return ([SAMPSON_HUGE, SAMPSON_HUGE], [[0.0; 2]; 3]);
    };
    let l = [l11, l21, l22, 1.0 / l11, 1.0 / l22];
    let [p1a, p1b, p2a, p2b] = lin.p;
    let (u, v) = (b.x, b.y);
    let s = n.x * a.x + n.y * a.y + n.z;
    let nrow = [
        n.x * jp[(0, 0)] + n.y * jp[(1, 0)],
        n.x * jp[(0, 1)] + n.y * jp[(1, 1)],
    ];
    let j0 = [jp[(0, 0)], jp[(0, 1)]];
    let j1 = [jp[(1, 0)], jp[(1, 1)]];
    let (a1, a2) = (dot2(p1a, nrow), dot2(p2a, nrow));
    let (b1, b2) = (dot2(p1b, j1), dot2(p2b, j1));
    let (c1, c2) = (dot2(p1b, j0), dot2(p2b, j0));
    // q = 0: ∂j1 = 0, ∂j2a = N, ∂j2b = 0.
    let d0 = whitened_derivative(l, r, [0.0, s], [0.0, a1, 2.0 * a2]);
    // q = 1: ∂j1a = −N, the rest 0.
    let d1 = whitened_derivative(l, r, [-s, 0.0], [-2.0 * a1, -a2, 0.0]);
    // q = 2: ∂j1a = v N, ∂j1b = s·jp row 1, ∂j2a = −u N, ∂j2b = −s·jp row 0.
    let d2 = whitened_derivative(
        l,
        r,
        [s * v, -s * u],
        [
            2.0 * (v * a1 + s * b1),
            v * a2 - u * a1 + s * (b2 - c1),
            2.0 * (-u * a2 - s * c2),
        ],
    );
    (r, [d0, d1, d2])
}

/// Squared Sampson distances (px²) of correspondences under a homography of the same
/// coordinates; `jp` maps pixel displacements to those coordinates (`A⁻¹`'s 2 × 2 block
/// for calibrated coordinates, the identity for pixels).
pub fn sampson_sq(
    h: &Matrix3<f64>,
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    jp: &Matrix2<f64>,
) -> Vec<f64> {
    x0.iter()
        .zip(x1)
        .map(|(a, b)| {
            let r = sampson_residual(h, a, b, jp);
            r[0] * r[0] + r[1] * r[1]
        })
        .collect()
}

fn cost_of(h: &Matrix3<f64>, x0: &[Vector2<f64>], x1: &[Vector2<f64>], jp: &Matrix2<f64>) -> f64 {
    x0.iter()
        .zip(x1)
        .map(|(a, b)| {
            let r = sampson_residual(h, a, b, jp);
            r[0] * r[0] + r[1] * r[1]
        })
        .sum()
}

fn to_vec9(h: &Matrix3<f64>) -> Vector9 {
    Vector9::from_iterator(h.transpose().iter().copied())
}

fn from_vec9(v: &Vector9) -> Matrix3<f64> {
    Matrix3::new(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8])
}

/// `JᵀJ`, `Jᵀr` and the cost at `h` (unit Frobenius norm) with the exact Jacobian of
/// the whitened Sampson residuals with respect to the nine entries of `H` (row-major,
/// [`sampson_residual_derivatives`] along the unit matrices).
fn normal_equations(
    h: &Vector9,
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    jp: &Matrix2<f64>,
) -> (Matrix9, Vector9, f64) {
    let hm = from_vec9(h);
    let dirs: [Matrix3<f64>; 9] = std::array::from_fn(|k| {
        let mut d = Matrix3::zeros();
        d[(k / 3, k % 3)] = 1.0;
        d
    });
    let mut jtj = Matrix9::zeros();
    let mut jtr = Vector9::zeros();
    let mut cost = 0.0;
    for (a, b) in x0.iter().zip(x1) {
        let (r, dr) = sampson_residual_derivatives(&hm, &dirs, a, b, jp);
        cost += r[0] * r[0] + r[1] * r[1];
        let j1 = Vector9::from_fn(|k, _| dr[k][0]);
        let j2 = Vector9::from_fn(|k, _| dr[k][1]);
        jtj += j1 * j1.transpose() + j2 * j2.transpose();
        jtr += j1 * r[0] + j2 * r[1];
    }
    (jtj, jtr, cost)
}

/// Levenberg–Marquardt on the Sampson error (px) of a homography of the given
/// coordinates, starting at `h`; returns the refined `H` (unit Frobenius norm) and its
/// final cost (sum of squared Sampson distances, px²). Never returns a worse cost than
/// the start.
pub fn refine(
    h: &Matrix3<f64>,
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    jp: &Matrix2<f64>,
    max_iterations: usize,
) -> (Matrix3<f64>, f64) {
    let mut hv = to_vec9(h);
    hv /= hv.norm();
    let mut cost = cost_of(&from_vec9(&hv), x0, x1, jp);
    let mut mu = -1.0;
    for _ in 0..max_iterations {
        let (jtj, jtr, _) = normal_equations(&hv, x0, x1, jp);
        if mu < 0.0 {
            mu = 1e-4 * (0..9).map(|k| jtj[(k, k)]).fold(0.0, f64::max);
        }
        let mut improved = false;
        for _ in 0..12 {
            let a = jtj + Matrix9::identity() * mu;
            let Some(step) = a.cholesky().map(|c| c.solve(&(-jtr))) else {
                mu *= 10.0;
                continue;
            };
            let mut cand = hv + step;
            cand /= cand.norm();
            let c = cost_of(&from_vec9(&cand), x0, x1, jp);
            if c.is_finite() && c < cost {
                let rel = (cost - c) / cost.max(1e-300);
                hv = cand;
                cost = c;
                mu = (mu / 3.0).max(1e-300);
                improved = true;
                if rel < 1e-12 || step.norm() < 1e-14 {
                    return (from_vec9(&hv), cost);
                }
                break;
            }
            mu *= 4.0;
        }
        if !improved {
            break;
        }
    }
    (from_vec9(&hv), cost)
}

/// Whether 3 points are (numerically) collinear relative to their spread.
fn collinear3(a: &Vector2<f64>, b: &Vector2<f64>, c: &Vector2<f64>) -> bool {
    let u = b - a;
    let v = c - a;
    let cross = (u.x * v.y - u.y * v.x).abs();
    let scale = u
        .norm_squared()
        .max(v.norm_squared())
        .max((c - b).norm_squared());
    !(cross > 1e-9 * scale) || scale == 0.0
}

fn sample_degenerate(pts: &[Vector2<f64>], idx: &[usize; 4]) -> bool {
    let p = |k: usize| &pts[idx[k]];
    collinear3(p(0), p(1), p(2))
        || collinear3(p(0), p(1), p(3))
        || collinear3(p(0), p(2), p(3))
        || collinear3(p(1), p(2), p(3))
}

/// Refits of the local optimisation per new best model.
const LO_STEPS: usize = 4;

/// The MSAC cost `Σ min(e², t²)` (px²) and the inlier count of a model.
fn msac_score(
    h: &Matrix3<f64>,
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    jp: &Matrix2<f64>,
    t2: f64,
) -> (f64, usize) {
    let mut cost = 0.0;
    let mut inl = 0usize;
    for (a, b) in x0.iter().zip(x1) {
        let r = sampson_residual(h, a, b, jp);
        let e2 = r[0] * r[0] + r[1] * r[1];
        if e2 < t2 {
            inl += 1;
            cost += e2;
        } else {
            cost += t2;
        }
    }
    (cost, inl)
}

/// MSAC over minimal samples; returns the inlier mask of the best model and the number
/// of samples drawn.
fn msac(
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    jp: &Matrix2<f64>,
    opts: &RansacOptions,
) -> (Option<Matrix3<f64>>, usize) {
    let n = x0.len();
    let t2 = opts.threshold_px * opts.threshold_px;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut best: Option<(f64, Matrix3<f64>)> = None;
    let mut k_max = opts.max_iterations;
    let mut it = 0;
    let mut s0 = [Vector2::zeros(); 4];
    let mut s1 = [Vector2::zeros(); 4];
    while it < k_max {
        it += 1;
        let mut idx = [0usize; 4];
        for k in 0..4 {
            loop {
                let c = rand::RngExt::random_range(&mut rng, 0..n);
                if !idx[..k].contains(&c) {
                    idx[k] = c;
                    break;
                }
            }
        }
        if sample_degenerate(x0, &idx) || sample_degenerate(x1, &idx) {
            continue;
        }
        for k in 0..4 {
            s0[k] = x0[idx[k]];
            s1[k] = x1[idx[k]];
        }
        let Ok(h) = dlt_core(&s0, &s1) else { continue };
        let (cost, inl) = msac_score(&h, x0, x1, jp, t2);
        if best.as_ref().is_none_or(|(c, _)| cost < *c) {
            // Local optimisation (LO-RANSAC): refit the DLT on the new best model's
            // inliers while that lowers the MSAC cost.
            let (mut h, mut cost, mut inl) = (h, cost, inl);
            for _ in 0..LO_STEPS {
                let mask: Vec<bool> = sampson_sq(&h, x0, x1, jp).iter().map(|&e| e < t2).collect();
                if mask.iter().filter(|&&m| m).count() < 8 {
                    break;
                }
                let (a, b) = subset(x0, x1, &mask);
                let Ok(hl) = dlt_core(&a, &b) else { break };
                let (cl, il) = msac_score(&hl, x0, x1, jp, t2);
                if !(cl < cost) {
                    break;
                }
                (h, cost, inl) = (hl, cl, il);
            }
            best = Some((cost, h));
            let w = inl as f64 / n as f64;
            let denom = (1.0 - w.powi(4)).ln();
            let needed = if w >= 1.0 {
                1.0
            } else if denom < 0.0 {
                ((1.0 - opts.confidence).ln() / denom).ceil()
            } else {
                f64::INFINITY
            };
            if needed.is_finite() {
                k_max = k_max.min((needed as usize).max(1));
            }
        }
    }
    (best.map(|b| b.1), it)
}

/// Fits (DLT + optional refinement) on a subset.
fn fit_subset(
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    mask: &[bool],
    jp: &Matrix2<f64>,
    opts: &EstimateOptions,
) -> VResult<Matrix3<f64>> {
    let (s0, s1) = subset(x0, x1, mask);
    check_spread(&s0, &s1)?;
    let h = dlt_core(&s0, &s1)?;
    Ok(if opts.refine {
        refine(&h, &s0, &s1, jp, opts.max_refine_iterations).0
    } else {
        h
    })
}

fn subset(
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    mask: &[bool],
) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
    let mut s0 = Vec::with_capacity(x0.len());
    let mut s1 = Vec::with_capacity(x0.len());
    for i in 0..x0.len() {
        if mask[i] {
            s0.push(x0[i]);
            s1.push(x1[i]);
        }
    }
    (s0, s1)
}

/// Estimates the calibrated homography of pixel correspondences (see the module docs).
pub fn estimate(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    k: &Intrinsics,
    opts: &EstimateOptions,
) -> VResult<HomographyEstimate> {
    validate_points(p0, p1)?;
    let x0 = k.calibrate_points(p0);
    let x1 = k.calibrate_points(p1);
    estimate_calibrated(&x0, &x1, &k.inverse_jacobian(), opts)
}

/// The robust fit of [`estimate_calibrated`]: MSAC (returning its iterations), then a
/// refit on the inliers repeated (at most 4 times) until the inlier set is stable;
/// `mask` (all true on entry) ends as the final inliers. Errors with fewer than `need`
/// inliers.
fn robust_fit(
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    jp: &Matrix2<f64>,
    opts: &EstimateOptions,
    r: &RansacOptions,
    need: usize,
    mask: &mut Vec<bool>,
) -> VResult<(Matrix3<f64>, usize)> {
    let n = x0.len();
    check_spread(x0, x1)?;
    let (best, its) = msac(x0, x1, jp, r);
    let mut h = best.ok_or(VisionError::TooFewInliers {
        inliers: 0,
        total: n,
        need,
    })?;
    let t2 = r.threshold_px * r.threshold_px;
    for _round in 0..4 {
        let new_mask: Vec<bool> = sampson_sq(&h, x0, x1, jp).iter().map(|&e| e < t2).collect();
        let count = new_mask.iter().filter(|&&m| m).count();
        if count < need {
            return Err(VisionError::TooFewInliers {
                inliers: count,
                total: n,
                need,
            });
        }
        let changed = new_mask != *mask;
        *mask = new_mask;
        // A degenerate consensus set is what a mostly-outlier input gives: say so.
        h = fit_subset(x0, x1, mask, jp, opts).map_err(|e| match e {
            VisionError::Degenerate { why } => VisionError::Degenerate {
                why: format!(
                    "{why}; RANSAC's consensus is {count} of {n} correspondences (mostly outliers?)"
                ),
            },
            e => e,
        })?;
        if !changed {
            break;
        }
    }
    Ok((h, its))
}

/// The covariance of the unit-norm homography vector `hv` from the normal matrix
/// `jtj` (per unit pixel variance): the pseudo-inverse on the tangent space of the
/// unit sphere (the scale gauge), eigenvalues below 1e-14 of the largest dropped.
fn gauge_free_cov(hv: &Vector9, jtj: &Matrix9) -> Matrix9 {
    let p = Matrix9::identity() - hv * hv.transpose();
    let eig = SymmetricEigen::new(p * jtj * p);
    let mut cov = Matrix9::zeros();
    let lmax = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
    for k in 0..9 {
        let v = eig.eigenvectors.column(k);
        if v.dot(hv).abs() > 0.5 {
            continue; // the gauge direction
        }
        let l = eig.eigenvalues[k];
        if l > 1e-14 * lmax && l > 0.0 {
            cov += v * v.transpose() / l;
        }
    }
    cov
}

/// [`estimate`] on calibrated coordinates (`x = A⁻¹ p`, inhomogeneous) with
/// `jp = ∂x/∂p` (the 2 × 2 block of `A⁻¹`) to express errors in pixels. With `jp = I`
/// it estimates the homography of any coordinates, with errors in those units (the
/// σ₂/sign normalisation still applies).
pub fn estimate_calibrated(
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    jp: &Matrix2<f64>,
    opts: &EstimateOptions,
) -> VResult<HomographyEstimate> {
    opts.validate()?;
    validate_points(x0, x1)?;
    if jp.iter().any(|v| !v.is_finite()) || jp.determinant().abs() < 1e-300 {
        return Err(VisionError::Singular {
            what: "pixel Jacobian".into(),
        });
    }
    let n = x0.len();
    let need = opts.min_inliers.max(4);
    let mut mask = vec![true; n];
    let mut ransac_iterations = 0;
    let h = if let Some(r) = &opts.ransac {
        let (h, its) = robust_fit(x0, x1, jp, opts, r, need, &mut mask)?;
        ransac_iterations = its;
        h
    } else {
        fit_subset(x0, x1, &mask, jp, opts)?
    };
    let (s0, s1) = subset(x0, x1, &mask);
    let m = s0.len();
    let mut hv = to_vec9(&h);
    hv /= hv.norm();
    let (jtj, _, cost) = normal_equations(&hv, &s0, &s1, jp);
    let cov = gauge_free_cov(&hv, &jtj);
    let hu = from_vec9(&hv);
    let hn = normalize_calibrated(&hu, &s0, &s1)?;
    // hn = c · hu with c = ±1/σ₂; the covariance scales by c².
    let c2 = (hn.norm() / hu.norm()).powi(2);
    let n_inliers = m;
    Ok(HomographyEstimate {
        h: hn,
        inliers: mask,
        n_inliers,
        rms_px: (cost / m as f64).sqrt(),
        sigma_px: (m > 4).then(|| (cost / (2 * m - 8) as f64).sqrt()),
        cov_h_per_px2: cov * c2,
        ransac_iterations,
    })
}
