//! A VO measurement's inputs and output ([`AttitudeInput`], [`VoOptions`],
//! [`Displacement`]) and the steps the plane and terrain solves share: attitude checks,
//! inlier selection and a candidate's motion in the map.

use super::camera::Intrinsics;
use super::decompose::HomographySolution;
use super::error::{VResult, VisionError};
use super::homography::{estimate, EstimateOptions};
use nalgebra::{Matrix3, Vector2, Vector3};

/// Where the attitudes of the two cameras come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AttitudeInput {
    /// Only camera 1's camera-to-map rotation is known; camera 2's is chained from the
    /// homography's `R`.
    Chained { r_map_from_cam1: Matrix3<f64> },
    /// Both cameras' camera-to-map rotations are measured (AHRS); `R` and the level
    /// ground normal are taken as known.
    Ahrs {
        r_map_from_cam1: Matrix3<f64>,
        r_map_from_cam2: Matrix3<f64>,
    },
}

impl AttitudeInput {
    /// Camera 1's camera-to-map rotation (given in both modes).
    pub(crate) fn r_map_from_cam1(&self) -> &Matrix3<f64> {
        match self {
            AttitudeInput::Chained { r_map_from_cam1 } => r_map_from_cam1,
            AttitudeInput::Ahrs {
                r_map_from_cam1, ..
            } => r_map_from_cam1,
        }
    }
}

/// Options of the VO measurements ([`measure_displacement`] and its plane and terrain
/// variants).
///
/// [`measure_displacement`]: super::odometry::measure_displacement
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoOptions {
    /// Homography estimation (refinement, RANSAC, minimum inliers). In AHRS mode only
    /// its RANSAC options are used (to find the inliers); at least 4 points are needed.
    pub estimate: EstimateOptions,
    /// Smallest `|T/d|` accepted (baseline over height), ≥ 0. Below it the pair is a
    /// near-pure rotation and [`VisionError::NearPureRotation`] is returned. Default
    /// 1e-3 (2 m at 2 km).
    pub min_t_over_d: f64,
    /// Pixel noise (px, 1σ per coordinate, > 0) for the covariance; `None` (default)
    /// estimates it from the residuals.
    pub pixel_sigma_px: Option<f64>,
    /// Altimeter range noise (m, 1σ, ≥ 0) for the covariance. Default 0.
    pub altimeter_sigma_m: f64,
    /// AHRS attitude noise (degrees, 1σ per axis per frame, ≥ 0) for the covariance in
    /// AHRS mode. Default 0.
    pub ahrs_sigma_deg: f64,
}

impl Default for VoOptions {
    fn default() -> Self {
        VoOptions {
            estimate: EstimateOptions::default(),
            min_t_over_d: 1e-3,
            pixel_sigma_px: None,
            altimeter_sigma_m: 0.0,
            ahrs_sigma_deg: 0.0,
        }
    }
}

impl VoOptions {
    /// Checks the ranges documented on the fields.
    pub fn validate(&self) -> VResult<()> {
        self.estimate.validate()?;
        if !(self.min_t_over_d.is_finite() && self.min_t_over_d >= 0.0) {
            return Err(VisionError::param(
                "minimum T/d",
                format!("{}: must be finite and ≥ 0", self.min_t_over_d),
            ));
        }
        if let Some(s) = self.pixel_sigma_px {
            if !(s.is_finite() && s > 0.0) {
                return Err(VisionError::param(
                    "pixel sigma",
                    format!("{s} px: must be finite and > 0"),
                ));
            }
        }
        for (what, v) in [
            ("altimeter sigma", self.altimeter_sigma_m),
            ("AHRS sigma", self.ahrs_sigma_deg),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(VisionError::param(
                    what,
                    format!("{v}: must be finite and ≥ 0"),
                ));
            }
        }
        Ok(())
    }
}

/// One visual-odometry measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct Displacement {
    /// Displacement of the camera centre from frame 1 to frame 2 in the map frame (m):
    /// east, north, up.
    pub delta_map: Vector3<f64>,
    /// Covariance of `delta_map` (m²), see [`mod@super::odometry`].
    pub cov_map: Matrix3<f64>,
    /// Rotation from camera 1 to camera 2.
    pub r: Matrix3<f64>,
    /// Metric translation `T` (m, camera-2 frame).
    pub t: Vector3<f64>,
    /// Plane normal used (camera-1 frame).
    pub n: Vector3<f64>,
    /// Plane distance used (m).
    pub d_m: f64,
    /// Camera 2's camera-to-map rotation (chained or the AHRS's).
    pub r_map_from_cam2: Matrix3<f64>,
    /// Correspondences used.
    pub n_inliers: usize,
    /// RMS Sampson distance of the inliers (px).
    pub rms_px: f64,
    /// The calibrated homography (σ₂ = 1; in AHRS mode `R + (T/d) Nᵀ` scaled likewise).
    pub h: Matrix3<f64>,
}

/// Checks that `r` is a finite rotation matrix (orthonormal to 1e-6, determinant 1);
/// `what` names it in the error.
pub(crate) fn check_rotation(r: &Matrix3<f64>, what: &str) -> VResult<()> {
    if r.iter().any(|v| !v.is_finite()) {
        return Err(VisionError::NonFinite {
            what: what.into(),
            index: 0,
        });
    }
    let e = (r.transpose() * r - Matrix3::identity()).abs().max();
    if e > 1e-6 || (r.determinant() - 1.0).abs() > 1e-6 {
        return Err(VisionError::param(what, "not a rotation matrix"));
    }
    Ok(())
}

/// The map displacement, the metric translation `T` and camera 2's camera-to-map
/// rotation of a candidate and a plane distance (see [`mod@super::odometry`]).
pub(crate) fn map_motion(
    r_mc1: &Matrix3<f64>,
    sol: &HomographySolution,
    d: f64,
) -> (Vector3<f64>, Vector3<f64>, Matrix3<f64>) {
    let t = sol.t_over_d * d;
    let c = -(sol.r.transpose() * t);
    (r_mc1 * c, t, r_mc1 * sol.r.transpose())
}

/// The correspondences the known-attitude solves use: the inliers of a homography
/// found by the RANSAC of `opts.estimate` (its refinement off), or all of them (checked
/// finite and of equal length) without RANSAC.
pub(crate) fn inlier_mask(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    k: &Intrinsics,
    x0_all: &[Vector2<f64>],
    x1_all: &[Vector2<f64>],
    opts: &VoOptions,
) -> VResult<Vec<bool>> {
    if opts.estimate.ransac.is_some() {
        let mut eo = opts.estimate;
        eo.refine = false;
        return Ok(estimate(p0, p1, k, &eo)?.inliers);
    }
    if p0.len() != p1.len() {
        return Err(VisionError::LengthMismatch {
            p0: p0.len(),
            p1: p1.len(),
        });
    }
    if let Some(i) = x0_all
        .iter()
        .chain(x1_all)
        .position(|p| !(p.x.is_finite() && p.y.is_finite()))
    {
        return Err(VisionError::NonFinite {
            what: if i < x0_all.len() { "p0" } else { "p1" }.into(),
            index: i % x0_all.len().max(1),
        });
    }
    Ok(vec![true; p0.len()])
}

/// The points of `x` whose `mask` entry is true, in order.
pub(crate) fn inlier_subset(x: &[Vector2<f64>], mask: &[bool]) -> Vec<Vector2<f64>> {
    x.iter()
        .zip(mask)
        .filter(|(_, &m)| m)
        .map(|(p, _)| *p)
        .collect()
}
