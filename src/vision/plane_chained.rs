//! The chained-attitude plane solve: the homography decomposed into `R`, `T/d` and `N`,
//! scaled by the altimeter range, with the covariance by central differences of the
//! homography's entries.

use super::camera::Intrinsics;
use super::decompose::{decompose, select_solution};
use super::error::{VResult, VisionError};
use super::homography::{HomographyEstimate, Matrix9, Vector9};
use super::measurement::{inlier_subset, map_motion, Displacement, VoOptions};
use nalgebra::{Matrix3, Vector2, Vector3};

/// The plane distance `d = h · Nᵀ down` (see [`mod@super::odometry`]).
fn plane_distance(agl_m: f64, n: &Vector3<f64>, down: &Vector3<f64>) -> VResult<f64> {
    let c = n.dot(down);
    if !(c > 0.1) {
        return Err(VisionError::NoValidSolution {
            why: format!(
                "plane normal is {:.1}° from the vertical",
                c.clamp(-1.0, 1.0).acos().to_degrees()
            ),
        });
    }
    Ok(agl_m * c)
}

/// The chained solve: the homography `est` of the pair decomposed, the candidate
/// selected by the ground normal hint `down` (camera-1 axes), scaled by the plane
/// distance below the range `agl_m`, and its covariance from the homography's.
#[allow(clippy::too_many_arguments)]
pub(super) fn chained(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    k: &Intrinsics,
    agl_m: f64,
    r_mc1: &Matrix3<f64>,
    down: &Vector3<f64>,
    est: &HomographyEstimate,
    opts: &VoOptions,
) -> VResult<Displacement> {
    let x0 = inlier_subset(&k.calibrate_points(p0), &est.inliers);
    let x1 = inlier_subset(&k.calibrate_points(p1), &est.inliers);
    let sols = decompose(&est.h)?;
    let idx = select_solution(&sols, &x0, &x1, Some(down))?;
    let sol = sols[idx];
    let tn = sol.t_over_d.norm();
    if tn < opts.min_t_over_d {
        return Err(VisionError::NearPureRotation {
            t_over_d: tn,
            min: opts.min_t_over_d,
        });
    }
    let d = plane_distance(agl_m, &sol.n, down)?;
    let (delta, t, r_mc2) = map_motion(r_mc1, &sol, d);

    // Covariance: Δ as a function of the homography entries, by central differences,
    // following the candidate nearest to the selected one.
    let f = |h: &Matrix3<f64>| -> Option<Vector3<f64>> {
        let cands = decompose(h).ok()?;
        let near = cands.iter().min_by(|a, b| {
            let da = (a.n - sol.n).norm() + (a.r - sol.r).norm();
            let db = (b.n - sol.n).norm() + (b.r - sol.r).norm();
            da.partial_cmp(&db).unwrap_or(std::cmp::Ordering::Equal)
        })?;
        let d = agl_m * near.n.dot(down);
        Some(map_motion(r_mc1, near, d).0)
    };
    let sigma = opts.pixel_sigma_px.or(est.sigma_px).unwrap_or(0.0);
    let mut jac = nalgebra::SMatrix::<f64, 3, 9>::zeros();
    let hv = Vector9::from_iterator(est.h.transpose().iter().copied());
    let eps = 1e-6 * hv.norm();
    let mut ok = true;
    for q in 0..9 {
        let mut hp = hv;
        let mut hm = hv;
        hp[q] += eps;
        hm[q] -= eps;
        let to_m = |v: &Vector9| Matrix3::from_row_slice(v.as_slice());
        match (f(&to_m(&hp)), f(&to_m(&hm))) {
            (Some(a), Some(b)) => jac.set_column(q, &((a - b) / (2.0 * eps))),
            _ => ok = false,
        }
    }
    let cov_h: Matrix9 = est.cov_h_per_px2 * (sigma * sigma);
    let mut cov = if ok {
        jac * cov_h * jac.transpose()
    } else {
        Matrix3::from_diagonal_element(f64::MAX.sqrt())
    };
    let dd = delta / d * opts.altimeter_sigma_m;
    cov += dd * dd.transpose();
    Ok(Displacement {
        delta_map: delta,
        cov_map: 0.5 * (cov + cov.transpose()),
        r: sol.r,
        t,
        n: sol.n,
        d_m: d,
        r_map_from_cam2: r_mc2,
        n_inliers: est.n_inliers,
        rms_px: est.rms_px,
        h: est.h,
    })
}
