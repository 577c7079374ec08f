//! The known-attitude (AHRS) plane solve: `T/d` by linear least squares then
//! Gauss–Newton on the Sampson error, with its covariance from pixel, altimeter and
//! attitude noise.

use super::camera::Intrinsics;
use super::decompose::HomographySolution;
use super::error::{VResult, VisionError};
use super::homography::sampson_residual_t_derivatives;
use super::linalg::singular_values3;
use super::measurement::{inlier_mask, inlier_subset, map_motion, Displacement, VoOptions};
use super::vo_covariance::{rotation_noise_cov, solve_cov};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// Linear least squares for `t = T/d` with `H = R + t nᵀ` known up to `t`: the rows
/// of `x1 × ((R + t nᵀ) x0) = 0`, `e1 = v·y3 − y2 + s(v t3 − t2)` and
/// `e2 = y1 − u·y3 + s(t1 − u t3)` with `y = R x0`, `s = n·x0`. The normal matrix
/// `AᵀA` does not depend on `R` and `Aᵀb` is linear in it (`Aᵀb = M vec(R)`, `M`
/// 3 × 9, `vec` row-major), so both are accumulated once and [`LinearT::solve`] costs
/// O(1) per rotation (the AHRS covariance solves for six perturbed rotations).
struct LinearT {
    chol: nalgebra::Cholesky<f64, nalgebra::U3>,
    m: nalgebra::SMatrix<f64, 3, 9>,
}

impl LinearT {
    /// `None` when `AᵀA` is singular (fewer than 2 points, or degenerate geometry).
    fn new(n: &Vector3<f64>, x0: &[Vector2<f64>], x1: &[Vector2<f64>]) -> Option<LinearT> {
        let mut ata = Matrix3::zeros();
        let mut m = nalgebra::SMatrix::<f64, 3, 9>::zeros();
        for (a, b) in x0.iter().zip(x1) {
            let xa = Vector3::new(a.x, a.y, 1.0);
            let s = n.dot(&xa);
            let (u, v) = (b.x, b.y);
            let rho1 = Vector3::new(0.0, -s, s * v);
            let rho2 = Vector3::new(s, 0.0, -s * u);
            ata += rho1 * rho1.transpose() + rho2 * rho2.transpose();
            // rhs1 = −(v·y3 − y2) = Σ_j (R_1j − v R_2j) x_j,
            // rhs2 = −(y1 − u·y3) = Σ_j (u R_2j − R_0j) x_j.
            for j in 0..3 {
                let c1 = rho1 * xa[j];
                let c2 = rho2 * xa[j];
                let mut col = |k: usize, c: Vector3<f64>| {
                    let mut mc = m.column_mut(k);
                    mc += c;
                };
                col(3 + j, c1);
                col(6 + j, -v * c1 + u * c2);
                col(j, -c2);
            }
        }
        Some(LinearT {
            chol: ata.cholesky()?,
            m,
        })
    }

    /// The least-squares `t` for rotation `r`.
    fn solve(&self, r: &Matrix3<f64>) -> Vector3<f64> {
        let vec_r = nalgebra::SVector::<f64, 9>::from_iterator(r.transpose().iter().copied());
        self.chol.solve(&(self.m * vec_r))
    }
}

/// Sampson residuals' normal equations for `t` (3 parameters): `H = R + t nᵀ`, with
/// the exact Jacobian ([`super::homography::sampson_residual_t_derivatives`]).
fn t_normal_equations(
    r: &Matrix3<f64>,
    n: &Vector3<f64>,
    t: &Vector3<f64>,
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    jp: &Matrix2<f64>,
) -> (Matrix3<f64>, Vector3<f64>, f64) {
    let h = r + t * n.transpose();
    let mut jtj = Matrix3::zeros();
    let mut jtr = Vector3::zeros();
    let mut cost = 0.0;
    for (a, b) in x0.iter().zip(x1) {
        let (res, dr) = sampson_residual_t_derivatives(&h, n, a, b, jp);
        cost += res[0] * res[0] + res[1] * res[1];
        let j1 = Vector3::new(dr[0][0], dr[1][0], dr[2][0]);
        let j2 = Vector3::new(dr[0][1], dr[1][1], dr[2][1]);
        jtj += j1 * j1.transpose() + j2 * j2.transpose();
        jtr += j1 * res[0] + j2 * res[1];
    }
    (jtj, jtr, cost)
}

/// `t = T/d` by linear least squares then Gauss–Newton on the Sampson error; returns
/// `t`, `JᵀJ`, the cost and the linear solve (reused for the covariance).
fn solve_t(
    r: &Matrix3<f64>,
    n: &Vector3<f64>,
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    jp: &Matrix2<f64>,
) -> VResult<(Vector3<f64>, Matrix3<f64>, f64, LinearT)> {
    let linear = LinearT::new(n, x0, x1).ok_or(VisionError::Degenerate {
        why: "T/d least squares is singular".into(),
    })?;
    let mut t = linear.solve(r);
    let (mut jtj, mut jtr, mut cost) = t_normal_equations(r, n, &t, x0, x1, jp);
    for _ in 0..10 {
        let Some(step) = jtj.cholesky().map(|c| c.solve(&(-jtr))) else {
            break;
        };
        // The Gauss–Newton model's decrease, −Jᵀr·step (= Jᵀr (JᵀJ)⁻¹ Jᵀr): when it is
        // below 1e-12 of the cost the step is far below the solution's uncertainty, and
        // it is not taken (saves one evaluation of the normal equations per pair).
        if !(-jtr.dot(&step) > 1e-12 * cost) {
            break;
        }
        let cand = t + step;
        let (j2, r2, c2) = t_normal_equations(r, n, &cand, x0, x1, jp);
        if !(c2 < cost) {
            break;
        }
        let rel = (cost - c2) / cost.max(1e-300);
        t = cand;
        jtj = j2;
        jtr = r2;
        cost = c2;
        if rel < 1e-12 {
            break;
        }
    }
    Ok((t, jtj, cost, linear))
}

/// The AHRS solve for the plane `nᵀ X1 = d_m` (camera-1 axes; `n` a unit normal
/// towards the ground, `d_m` the perpendicular distance, m).
#[allow(clippy::too_many_arguments)]
pub(super) fn ahrs(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    k: &Intrinsics,
    d_m: f64,
    r_mc1: &Matrix3<f64>,
    r_mc2: &Matrix3<f64>,
    plane_n: &Vector3<f64>,
    opts: &VoOptions,
) -> VResult<Displacement> {
    let x0_all = k.calibrate_points(p0);
    let x1_all = k.calibrate_points(p1);
    let mask = inlier_mask(p0, p1, k, &x0_all, &x1_all, opts)?;
    let x0 = inlier_subset(&x0_all, &mask);
    let x1 = inlier_subset(&x1_all, &mask);
    let m = x0.len();
    if m < 4 {
        return Err(VisionError::TooFewPoints { got: m, need: 4 });
    }
    let r = r_mc2.transpose() * r_mc1;
    let n = *plane_n;
    let jp = k.inverse_jacobian();
    let (t_over_d, jtj, cost, linear) = solve_t(&r, &n, &x0, &x1, &jp)?;
    let tn = t_over_d.norm();
    if tn < opts.min_t_over_d {
        return Err(VisionError::NearPureRotation {
            t_over_d: tn,
            min: opts.min_t_over_d,
        });
    }
    let sol = HomographySolution { r, t_over_d, n };
    let d = d_m;
    let (delta, t, _) = map_motion(r_mc1, &sol, d);
    // Covariance: pixel noise through t, the altimeter, and the AHRS's relative rotation.
    let sigma = opts
        .pixel_sigma_px
        .or_else(|| (m > 3).then(|| (cost / (2 * m - 3) as f64).sqrt()))
        .unwrap_or(0.0);
    let a = -(r_mc1 * r.transpose()) * d; // ∂Δ/∂t
    let mut cov = solve_cov(&a, &jtj, sigma, &(delta / d * opts.altimeter_sigma_m));
    // R = R2ᵀ R1 with independent errors in both. Propagated through the linear solve
    // (its normal matrix does not depend on R, so each solve is one 3 × 9 product).
    cov += rotation_noise_cov(opts.ahrs_sigma_deg, &r, |rq| {
        let sol = HomographySolution {
            r: *rq,
            t_over_d: linear.solve(rq),
            n,
        };
        Some(map_motion(r_mc1, &sol, d).0)
    });
    let h = r + t_over_d * n.transpose();
    let h = h / singular_values3(&h)[1];
    Ok(Displacement {
        delta_map: delta,
        cov_map: 0.5 * (cov + cov.transpose()),
        r,
        t,
        n,
        d_m: d,
        r_map_from_cam2: *r_mc2,
        n_inliers: m,
        rms_px: (cost / m as f64).sqrt(),
        h,
    })
}
