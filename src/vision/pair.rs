//! From the correspondences of a frame pair to the camera's motion: undistortion,
//! the robust homography, decomposition and selection, metric scale.
//!
//! # Camera attitude (the `roll_deg, pitch_deg, yaw_deg` of `vtrn vo`'s POSES.csv)
//!
//! The attitude of the **camera** (not the vehicle: for a gimbal, the gimbal's
//! angles) as aerospace Euler angles relative to local north-east-down, applied yaw,
//! then pitch, then roll, of a frame whose x axis is the **optical axis**, y the image
//! x axis (right) and z the image y axis (down). So with all angles zero the camera
//! looks horizontally north with the image upright; pitch −90° is a nadir camera
//! (optical axis down), and then yaw is the heading of the image's top edge (clockwise
//! from north: 45° means the top edge points north-east); roll turns the image about
//! the optical axis. This is DJI's gimbal convention (gimbal pitch −90° at nadir).
//!
//! # What is measured
//!
//! With `X1 = R X0 + T` (camera-0 to camera-1 coordinates, [`super`]) the camera's
//! displacement from frame 0 to frame 1 in **camera-0 axes** is `C = −Rᵀ T` (x right,
//! y down, z optical axis), in metres when the height above ground `h` is given (the
//! plane distance is `d = h · Nᵀ down`, see [`super::odometry`]), else in units of `h`
//! (`d = 1`). With camera attitudes the displacement in the map is
//! `Δ = R_map←cam0 · C` (east, north, up).
//!
//! `R` is the homography's (decomposition + selection of the candidate whose normal is
//! closest to the ground's: the map's down in camera-0 axes with attitude, else the
//! optical axis), or the attitudes' `R = R_map←cam1ᵀ R_map←cam0` when
//! [`PairOptions::rotation_from_attitude`] (then only `T/d` is estimated, and a pair
//! whose frames contradict the attitudes is refused, status `attitude_contradicted`:
//! [`super::attitude_check`]).
//! The covariance of `C` is that of [`super::odometry`] (pixel noise estimated from the
//! residuals, propagated through the decomposition) rotated into camera-0 axes.

use super::camera::Attitude;
use super::camera_file::CameraModel;
use super::error::{VResult, VisionError};
use super::frontend::Correspondences;
use super::homography::{sampson_sq, EstimateOptions, RansacOptions};
use super::odometry::{measure_displacement, AttitudeInput, VoOptions};
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};

/// Camera attitude in degrees (convention in the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraAttitude {
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub yaw_deg: f64,
}

/// Camera-to-"optical body" axes: camera x → body y, camera y → body z, camera z →
/// body x (columns are the camera axes in body coordinates).
const CAM_TO_OPTICAL_BODY: Matrix3<f64> = Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);

impl CameraAttitude {
    /// `R_map←cam` (map x east, y north, z up): its columns are the camera axes in the
    /// map.
    pub fn camera_to_map(&self) -> Matrix3<f64> {
        Attitude::from_degrees(self.roll_deg, self.pitch_deg, self.yaw_deg).body_to_map()
            * CAM_TO_OPTICAL_BODY
    }
}

/// Options of [`measure_pair`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairOptions {
    /// MSAC threshold on the Sampson distance, full-resolution px, > 0. Default 2.
    pub ransac_px: f64,
    /// Fewest inliers, ≥ 8. Default 12.
    pub min_inliers: usize,
    /// Smallest `|T/d|` accepted, ≥ 0. Default 1e-3.
    pub min_t_over_d: f64,
    /// Take `R` from the two attitudes instead of the homography. Default false.
    pub rotation_from_attitude: bool,
    /// Seed of the sampler. Default 0.
    pub seed: u64,
}

impl Default for PairOptions {
    fn default() -> Self {
        PairOptions {
            ransac_px: 2.0,
            min_inliers: 12,
            min_t_over_d: 1e-3,
            rotation_from_attitude: false,
            seed: 0,
        }
    }
}

/// The motion of a pair (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct PairMotion {
    /// `C`: displacement frame 0 → frame 1 in camera-0 axes (m, or units of the height).
    pub c_cam0: Vector3<f64>,
    /// Covariance of `c_cam0`.
    pub cov_cam0: Matrix3<f64>,
    /// `Δ` east, north, up (m), with attitudes.
    pub delta_map: Option<Vector3<f64>>,
    /// Covariance of `delta_map`.
    pub cov_map: Option<Matrix3<f64>>,
    /// `R` (camera-0 to camera-1 coordinates).
    pub r: Matrix3<f64>,
    /// Inliers of the homography.
    pub n_inliers: usize,
    /// RMS Sampson distance of the inliers (px).
    pub rms_px: f64,
    /// Inlier correspondences (undistorted full-resolution px), for drawing.
    pub inliers: Vec<(Vector2<f64>, Vector2<f64>)>,
}

/// The rotation vector of `R` (axis × angle), degrees.
pub fn rotation_vector_deg(r: &Matrix3<f64>) -> Vector3<f64> {
    Rotation3::from_matrix(r)
        .scaled_axis()
        .map(|v| v.to_degrees())
}

/// The correspondences of a pair in ideal (undistorted) pixels of `camera`; a pair
/// whose either point cannot be undistorted is dropped.
pub fn undistorted(
    corr: &Correspondences,
    camera: &CameraModel,
) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
    let (mut p0, mut p1) = (Vec::new(), Vec::new());
    for (a, b) in corr.p0.iter().zip(&corr.p1) {
        if let (Some(a), Some(b)) = (camera.undistort(a), camera.undistort(b)) {
            p0.push(a);
            p1.push(b);
        }
    }
    (p0, p1)
}

/// Measures a pair's motion (see the module docs). `agl_m`: height above ground at
/// frame 0 (m), `None` for units of the height; `att`: the two camera attitudes.
pub fn measure_pair(
    corr: &Correspondences,
    camera: &CameraModel,
    agl_m: Option<f64>,
    att: Option<(&CameraAttitude, &CameraAttitude)>,
    opts: &PairOptions,
) -> VResult<PairMotion> {
    let (p0, p1) = undistorted(corr, camera);
    let k = camera.pinhole.intrinsics;
    let (r_mc0, r_mc1) = match att {
        Some((a0, a1)) => (a0.camera_to_map(), a1.camera_to_map()),
        // Nadir and level, top edge north: the normal hint is the optical axis.
        None => {
            let m = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
            (m, m)
        }
    };
    let attitude = if opts.rotation_from_attitude {
        if att.is_none() {
            return Err(VisionError::param(
                "rotation from attitude",
                "needs the camera attitudes of both frames",
            ));
        }
        AttitudeInput::Ahrs {
            r_map_from_cam1: r_mc0,
            r_map_from_cam2: r_mc1,
        }
    } else {
        AttitudeInput::Chained {
            r_map_from_cam1: r_mc0,
        }
    };
    let vo = VoOptions {
        estimate: EstimateOptions {
            ransac: Some(RansacOptions {
                threshold_px: opts.ransac_px,
                seed: opts.seed,
                ..Default::default()
            }),
            min_inliers: opts.min_inliers.max(8),
            ..Default::default()
        },
        min_t_over_d: opts.min_t_over_d,
        ..Default::default()
    };
    let d = measure_displacement(&p0, &p1, &k, agl_m.unwrap_or(1.0), &attitude, &vo)?;
    if opts.rotation_from_attitude {
        let bounds = super::attitude_check::AttitudeCheck::new(opts.ransac_px, 0.0);
        super::attitude_check::check(&p0, &p1, &k, &d, &vo.estimate, &bounds)?;
    }
    let c = r_mc0.transpose() * d.delta_map;
    let cov_c = r_mc0.transpose() * d.cov_map * r_mc0;
    // Inliers: Sampson distance under the final homography.
    // `p0`, `p1` are finite here (the measurement checked them), so these are exactly
    // the `x, y` of `to_calibrated`.
    let x0 = k.calibrate_points(&p0);
    let x1 = k.calibrate_points(&p1);
    let e2 = sampson_sq(&d.h, &x0, &x1, &k.inverse_jacobian());
    let t2 = opts.ransac_px * opts.ransac_px;
    let inliers = (0..p0.len())
        .filter(|&i| e2[i] < t2)
        .map(|i| (p0[i], p1[i]))
        .collect();
    Ok(PairMotion {
        c_cam0: c,
        cov_cam0: 0.5 * (cov_c + cov_c.transpose()),
        delta_map: att.map(|_| d.delta_map),
        cov_map: att.map(|_| d.cov_map),
        r: d.r,
        n_inliers: d.n_inliers,
        rms_px: d.rms_px,
        inliers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attitude_convention() {
        // Nadir, top edge north: camera x east, y south, z down.
        let a = CameraAttitude {
            roll_deg: 0.0,
            pitch_deg: -90.0,
            yaw_deg: 0.0,
        };
        let m = a.camera_to_map();
        let want = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        assert!((m - want).abs().max() < 1e-12, "{m}");
        // Yaw 90°: the top edge (−y) points east.
        let a = CameraAttitude { yaw_deg: 90.0, ..a };
        let top = a.camera_to_map() * Vector3::new(0.0, -1.0, 0.0);
        assert!((top - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12, "{top}");
        // Level, looking north: the optical axis is north.
        let a = CameraAttitude {
            roll_deg: 0.0,
            pitch_deg: 0.0,
            yaw_deg: 0.0,
        };
        let z = a.camera_to_map() * Vector3::new(0.0, 0.0, 1.0);
        assert!((z - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12, "{z}");
    }
}
