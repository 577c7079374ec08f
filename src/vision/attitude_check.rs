//! Whether a pair's frames contradict the attitudes it was solved with.
//!
//! With a known attitude (AHRS, [`super::odometry`]'s `AttitudeInput::Ahrs`, `vtrn vo
//! --rotation-from-attitude`) only `T/d` is fitted: any rotation gives *some* `T/d`,
//! so a wrong attitude (a yaw of 90° on unrotated frames, a camera "pointing at the
//! sky") still gives a step, with hundreds of inliers and a kilometre-long motion. The
//! frames can refute it in three ways, checked in this order by [`check`]:
//!
//! 1. **Ground ahead.** The plane `Nᵀ X = d` that the attitude implies (`N` the map's
//!    down in camera-1 axes) lies in front of the camera along a feature's ray
//!    `x = (x, y, 1)` only when `Nᵀ x > 0`. When it is behind the camera for half of
//!    the features or more, the attitude is refuted (a nadir camera sees the ground
//!    along every ray).
//! 2. **Residuals.** The known-rotation fit's RMS Sampson distance over the homography's
//!    inliers must stay within [`AttitudeCheck::max_rms_px`] (default: the RANSAC
//!    threshold those inliers met under the free homography). A wrong rotation leaves
//!    residuals of about `f · δθ` px that a translation cannot absorb: measured 26 px
//!    for a 10° yaw error, 210 px for 90°, against ≈ 0.5 px with the true attitude.
//! 3. **The homography's own rotation.** The free homography of the same
//!    correspondences, decomposed and its candidate selected by the attitude's ground
//!    normal, has a rotation `R_H`; the angle of `R_Hᵀ R` (`R` the attitudes') must stay
//!    within [`AttitudeCheck::max_rotation_deg`]: the AHRS's stated accuracy over the
//!    two frames (3 · √2 · σ, σ per frame) plus [`HOMOGRAPHY_ROTATION_DEG`], what the
//!    homography's rotation itself may be off by (≈ 0.1° at 45° field of view, 2 km and
//!    0.5 px noise: `δθ ≈ δT / d`; the margin covers relief and rolling shutter).
//!    Skipped when the free homography cannot be solved or decomposed (checks 1 and 2
//!    still hold).
//!
//! A refuted pair is [`VisionError::AttitudeContradicted`] (status
//! `attitude_contradicted`): no step, never a good one.

use super::camera::Intrinsics;
use super::decompose::{decompose, select_solution};
use super::error::{VResult, VisionError};
use super::homography::{estimate, EstimateOptions};
use super::measurement::{inlier_subset, Displacement};
use nalgebra::{Matrix3, Vector2, Vector3};

/// What the homography's own rotation may be off by (degrees), beside the AHRS's
/// noise (see the module docs).
pub const HOMOGRAPHY_ROTATION_DEG: f64 = 3.0;

/// The bounds of [`check`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeCheck {
    /// Largest RMS Sampson distance (px) of the known-rotation fit, > 0.
    pub max_rms_px: f64,
    /// Largest angle (degrees) between the attitudes' rotation and the homography's.
    pub max_rotation_deg: f64,
}

impl AttitudeCheck {
    /// The bounds for a RANSAC threshold `ransac_px` and an AHRS noise `ahrs_sigma_deg`
    /// (1σ per axis per frame): `max_rms_px = ransac_px`, `max_rotation_deg =
    /// 3 · √2 · σ + HOMOGRAPHY_ROTATION_DEG`.
    pub fn new(ransac_px: f64, ahrs_sigma_deg: f64) -> AttitudeCheck {
        AttitudeCheck {
            max_rms_px: ransac_px,
            max_rotation_deg: 3.0 * std::f64::consts::SQRT_2 * ahrs_sigma_deg
                + HOMOGRAPHY_ROTATION_DEG,
        }
    }
}

/// The rotation angle of `r` (degrees), from its trace.
fn angle_deg(r: &Matrix3<f64>) -> f64 {
    ((r.trace() - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

fn refuted(why: String) -> VisionError {
    VisionError::AttitudeContradicted { why }
}

/// Checks a known-attitude displacement `d` of the undistorted correspondences
/// `p0 ↔ p1` (px, intrinsics `k`) against its frames (module docs); `est` are the
/// homography options the pair's inliers were found with.
pub fn check(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    k: &Intrinsics,
    d: &Displacement,
    est: &EstimateOptions,
    bounds: &AttitudeCheck,
) -> VResult<()> {
    ground_ahead(&k.calibrate_points(p0), &d.n)?;
    if !(d.rms_px <= bounds.max_rms_px) {
        return Err(refuted(format!(
            "with the attitudes' rotation the inliers' RMS residual is {:.1} px, above the {:.1} px they met under a free homography",
            d.rms_px, bounds.max_rms_px
        )));
    }
    if let Some(gap) = rotation_gap(p0, p1, k, d, est) {
        if gap > bounds.max_rotation_deg {
            return Err(refuted(format!(
                "the attitudes' rotation is {gap:.1}° from the homography's own, more than the {:.1}° the AHRS's accuracy allows",
                bounds.max_rotation_deg
            )));
        }
    }
    Ok(())
}

/// Check 1: the attitude's ground plane (normal `n`, camera-1 axes, towards the
/// ground) is in front of the camera along most of the rays `x0` (calibrated).
fn ground_ahead(x0: &[Vector2<f64>], n: &Vector3<f64>) -> VResult<()> {
    let behind = x0
        .iter()
        .filter(|x| !(n.dot(&Vector3::new(x.x, x.y, 1.0)) > 0.0))
        .count();
    if x0.is_empty() || 2 * behind < x0.len() {
        return Ok(());
    }
    let axis = n.z.clamp(-1.0, 1.0).acos().to_degrees();
    Err(refuted(format!(
        "the attitude puts the ground behind the camera for {behind} of {} features (the optical axis {axis:.0}° from down)",
        x0.len()
    )))
}

/// Check 3's angle (degrees), `None` when the free homography cannot be solved.
fn rotation_gap(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    k: &Intrinsics,
    d: &Displacement,
    est: &EstimateOptions,
) -> Option<f64> {
    let h = estimate(p0, p1, k, est).ok()?;
    let x0 = inlier_subset(&k.calibrate_points(p0), &h.inliers);
    let x1 = inlier_subset(&k.calibrate_points(p1), &h.inliers);
    let sols = decompose(&h.h).ok()?;
    let i = select_solution(&sols, &x0, &x1, Some(&d.n)).ok()?;
    Some(angle_deg(&(sols[i].r.transpose() * d.r)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ground_behind_the_camera_is_refuted() {
        let rays: Vec<Vector2<f64>> = (0..9)
            .map(|i| Vector2::new(0.1 * (i % 3) as f64 - 0.1, 0.1 * (i / 3) as f64 - 0.1))
            .collect();
        // Nadir: the ground along every ray.
        ground_ahead(&rays, &Vector3::new(0.0, 0.0, 1.0)).unwrap();
        // Pointing at the sky: the ground behind.
        let e = ground_ahead(&rays, &Vector3::new(0.0, 0.0, -1.0)).unwrap_err();
        assert!(
            e.to_string().contains("behind the camera for 9 of 9"),
            "{e}"
        );
        assert!(matches!(e, VisionError::AttitudeContradicted { .. }));
    }

    #[test]
    fn angles_and_bounds() {
        let r = nalgebra::Rotation3::from_euler_angles(0.0, 0.0, 0.3).into_inner();
        assert!((angle_deg(&r) - 0.3f64.to_degrees()).abs() < 1e-9);
        let b = AttitudeCheck::new(2.0, 1.0);
        assert_eq!(b.max_rms_px, 2.0);
        assert!((b.max_rotation_deg - (3.0 * 2f64.sqrt() + 3.0)).abs() < 1e-12);
    }
}
