//! The covariance terms of a VO displacement: pixel noise through a solve's normal
//! matrix with the altimeter's scale term, and an AHRS's attitude noise by central
//! differences.

use nalgebra::{Matrix3, Rotation3, Vector3};

/// `a (JᵀJ)⁻¹ aᵀ σ² + g gᵀ`: a solve's normal matrix `JᵀJ` (per unit pixel variance)
/// with pixel noise `σ`, mapped to the map by `a = ∂Δ/∂t`, plus a rank-one scale term
/// `g` (the altimeter's). A singular `JᵀJ` gives an enormous (not infinite) variance.
pub(crate) fn solve_cov(
    a: &Matrix3<f64>,
    jtj: &Matrix3<f64>,
    sigma: f64,
    g: &Vector3<f64>,
) -> Matrix3<f64> {
    let cov_t = jtj
        .try_inverse()
        .map(|i| i * sigma * sigma)
        .unwrap_or_else(|| Matrix3::from_diagonal_element(f64::MAX.sqrt()));
    a * cov_t * a.transpose() + g * g.transpose()
}

/// The covariance (m²) that an AHRS's attitude noise of `sigma_deg` per frame and axis
/// adds to a displacement `f(R)` computed from the relative rotation `R = R2ᵀ R1`: both
/// attitudes err independently, so the relative rotation errs by `σ√2` per axis;
/// propagated by central differences (step 1e-6 rad) of `f` about `R`. Zero for
/// `sigma_deg = 0`; an axis where `f` fails on either side adds nothing.
pub(crate) fn rotation_noise_cov(
    sigma_deg: f64,
    r: &Matrix3<f64>,
    f: impl Fn(&Matrix3<f64>) -> Option<Vector3<f64>>,
) -> Matrix3<f64> {
    let mut cov = Matrix3::zeros();
    if !(sigma_deg > 0.0) {
        return cov;
    }
    let s_rel = sigma_deg.to_radians() * std::f64::consts::SQRT_2;
    let eps = 1e-6;
    for q in 0..3 {
        let mut w = Vector3::zeros();
        w[q] = eps;
        let rp = Rotation3::new(w).matrix() * r;
        let rm = Rotation3::new(-w).matrix() * r;
        if let (Some(fp), Some(fm)) = (f(&rp), f(&rm)) {
            let g = (fp - fm) / (2.0 * eps) * s_rel;
            cov += g * g.transpose();
        }
    }
    cov
}
