//! Posterior Cramér–Rao bound (PCRB) along a true track.
//!
//! For the model `x_{t+1} = x_t + u_t + w_t`, `w_t ~ N(0, Q_t)`, and
//! `y_t = h(x_t) + v_t`, `v_t ~ N(0, σ²)`, Tichavský, Muravchik and Nehorai's recursion
//! for the Fisher information `J_t` (Bergman's TRN form) reduces, with additive
//! Gaussian process noise, to
//!
//! ```text
//! J_0     = P_0⁻¹ + ∇h(x_0) ∇h(x_0)ᵀ / σ²
//! J_{t+1} = (Q_t + J_t⁻¹)⁻¹ + ∇h(x_{t+1}) ∇h(x_{t+1})ᵀ / σ²
//! ```
//!
//! where the expectation of `∇h ∇hᵀ` over the state distribution is approximated by its
//! value on the true track (the usual approximation for TRN; it makes the bound a
//! per-run quantity). `∇h` is the gradient of the DEM's bilinear interpolant (1/m·m).
//! The bound on the position error covariance is `J_t⁻¹`; its RMS radius is
//! `√trace(J_t⁻¹)`. Steps without a measurement, or with no terrain gradient (outside
//! the map or at a void), add no information.

use crate::terrain::Dem;
use nalgebra::Matrix2;

/// `√trace(J_t⁻¹)` (m) at each point of `track` (map frame), for prior covariance
/// `p0`, per-step process noise `q` (`q[t]` is the noise from step t−1 to t; `q[0]`
/// unused) and measurement σ (m). `measured[t]` says whether step t had a reading.
pub fn pcrb_rms(
    dem: &Dem,
    track: &[[f64; 2]],
    measured: &[bool],
    p0: [[f64; 2]; 2],
    q: &[[[f64; 2]; 2]],
    sigma_m: f64,
) -> Vec<f64> {
    let m2 = |a: [[f64; 2]; 2]| Matrix2::new(a[0][0], a[0][1], a[1][0], a[1][1]);
    let info = |x: [f64; 2]| -> Matrix2<f64> {
        let (_, gx, gy) = dem.height_and_gradient(x[0], x[1]);
        if gx.is_finite() && gy.is_finite() {
            Matrix2::new(gx * gx, gx * gy, gx * gy, gy * gy) / (sigma_m * sigma_m)
        } else {
            Matrix2::zeros()
        }
    };
    let mut out = Vec::with_capacity(track.len());
    let mut j = m2(p0).try_inverse().unwrap_or_else(Matrix2::zeros);
    for (t, &x) in track.iter().enumerate() {
        if t > 0 {
            let p = j
                .try_inverse()
                .unwrap_or_else(|| Matrix2::identity() * 1e12);
            j = (m2(q[t]) + p).try_inverse().unwrap_or_else(Matrix2::zeros);
        }
        if measured.get(t).copied().unwrap_or(true) {
            j += info(x);
        }
        let c = j
            .try_inverse()
            .unwrap_or_else(|| Matrix2::identity() * f64::INFINITY);
        out.push(c.trace().max(0.0).sqrt());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::terrain::Crs;

    #[test]
    fn planar_terrain_matches_kalman_covariance() {
        // On a plane h = 0.1 x the bound is the Kalman filter's covariance.
        let n = 101;
        let mut h = vec![0f32; n * n];
        for r in 0..n {
            for c in 0..n {
                h[r * n + c] = (0.1 * (c as f64 * 10.0)) as f32;
            }
        }
        let crs = Crs::Projected {
            epsg: None,
            description: "t".into(),
        };
        let dem = Dem::new(n, n, h, crs, 0.0, 1000.0, 10.0, 10.0).unwrap();
        let track = vec![[500.0, 500.0]; 5];
        let q = vec![[[1.0, 0.0], [0.0, 1.0]]; 5];
        let b = pcrb_rms(
            &dem,
            &track,
            &[true; 5],
            [[100.0, 0.0], [0.0, 100.0]],
            &q,
            5.0,
        );
        // KF along x: P ← (P⁻¹ + 0.01/25)⁻¹ then +1; along y: +1 per step.
        let (mut px, mut py) = (100.0f64, 100.0f64);
        for (t, v) in b.iter().enumerate() {
            if t > 0 {
                px += 1.0;
                py += 1.0;
            }
            px = 1.0 / (1.0 / px + 0.01 / 25.0);
            assert!(
                (v - (px + py).sqrt()).abs() < 1e-6,
                "{v} vs {}",
                (px + py).sqrt()
            );
        }
    }
}
