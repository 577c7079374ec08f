//! Homography visual odometry over a ground plane: from a frame pair, the altimeter range
//! and the attitudes to the camera's displacement in the map.
//!
//! # From `H` to a map displacement
//!
//! With `X2 = R X1 + T` the centre of camera 2 (`X2 = 0`) is `C = −Rᵀ T` in camera-1
//! coordinates, so the displacement of the camera centre in the map (east, north, up) is
//! `Δ = R_map←cam1 · (−Rᵀ T)`, and camera 2's attitude is `R_map←cam2 = R_map←cam1 Rᵀ`.
//!
//! The homography gives `T/d`; the metric scale comes from the radar altimeter. It
//! measures the vertical range `h` from the camera to the terrain below. For a plane
//! `Nᵀ X1 = d` through that point (`X1 = h · down`, `down` the map's down direction in
//! camera-1 coordinates), `d = h · Nᵀ down`: exact on sloped planar ground, and equal
//! to `h` on level ground. On real terrain the plane is a fit through the visible
//! points and its distance differs from the range below: the paper's model error,
//! which grows with roughness.
//!
//! # Attitude
//!
//! - [`AttitudeInput::Chained`] (the paper): camera 1's attitude is known (from the
//!   previous step); `R` and `N` come from the homography, and camera 2's attitude is
//!   chained, `R_map←cam2 = R_map←cam1 Rᵀ`. Rotation errors accumulate, and because
//!   small rotations and translations give nearly the same image flow at a narrow
//!   field of view, `T` errors are ~4 m per pair with 100 points at 2 km.
//! - [`AttitudeInput::Ahrs`]: both attitudes come from an attitude reference, so `R`
//!   and the nominal (level) ground normal `N` are known and only `T/d` is estimated:
//!   linear least squares on `x1 × ((R + t Nᵀ) x0) = 0`, then Gauss–Newton on the
//!   Sampson error. Much more accurate (sub-metre with exact attitudes), limited by the
//!   AHRS's relative-rotation noise (`d · σ_θ` per axis) and by the level-ground
//!   assumption.
//!
//! # Covariance
//!
//! [`Displacement::cov_map`] linearises the estimate: the covariance of the homography
//! entries (or of `T/d`) from the Sampson residuals' Jacobian, scaled by the pixel
//! noise (given in [`VoOptions::pixel_sigma_px`] or estimated from the residuals),
//! propagated through decomposition, selection and the rotation to the map by
//! central differences; plus the altimeter's range noise (`Δ/d · σ_d`) and, with an
//! AHRS, its relative-rotation noise. It does not contain the terrain model error. The
//! filter can use it as the process noise of the step.
//!
//! The measurement's types and shared steps are in [`super::measurement`]; the two
//! solves behind [`measure_displacement`] are private files beside this one (chained:
//! `plane_chained.rs`, AHRS: `plane_ahrs.rs`).

use super::camera::Intrinsics;
use super::error::{VResult, VisionError};
use super::homography::estimate;
use super::measurement::check_rotation;
use super::plane_ahrs::ahrs;
use super::plane_chained::chained;
use nalgebra::{Vector2, Vector3};

// The measurement's inputs and output: defined beside the steps the terrain solve
// shares, and named here too, where the measurement is.
pub use super::measurement::{AttitudeInput, Displacement, VoOptions};

/// Measures the displacement of the camera between two frames from pixel
/// correspondences `p0 ↔ p1` (intrinsics `k`), the altimeter's vertical range
/// `agl_m` (m, > 0) below camera 1, and the attitude input (see the module docs).
///
/// Errors: the [`super::homography::estimate`] errors, a near-pure rotation
/// (`|T/d| < min_t_over_d`), no candidate with positive depth, invalid options or
/// rotations.
pub fn measure_displacement(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    k: &Intrinsics,
    agl_m: f64,
    attitude: &AttitudeInput,
    opts: &VoOptions,
) -> VResult<Displacement> {
    measure(p0, p1, k, agl_m, None, attitude, opts)
}

/// A ground plane known from elsewhere (e.g. fitted to the DEM over the camera's
/// footprint), in the map frame: its unit normal pointing from the camera towards the
/// ground (`(0, 0, −1)` for level ground) and the camera's perpendicular distance to it
/// (m, > 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundPlane {
    pub normal_map: Vector3<f64>,
    pub distance_m: f64,
}

impl GroundPlane {
    /// The camera's vertical range to the plane (m): `distance / (N · down)`.
    pub fn vertical_range_m(&self) -> f64 {
        self.distance_m / (-self.normal_map.z)
    }
}

/// [`measure_displacement`] over a known ground plane instead of level ground below an
/// altimeter range. With an AHRS the plane's normal (in camera 1's axes) and distance
/// replace the level normal and the vertical range, so a tilted footprint does not
/// lengthen every step by 1/cos(tilt) as level ground would; chained, the homography's own normal is kept
/// and the plane only gives the vertical range. Errors as [`measure_displacement`], and
/// for a plane whose normal is more than 84° from the vertical or whose distance is not
/// finite and positive.
pub fn measure_displacement_on_plane(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    k: &Intrinsics,
    plane: &GroundPlane,
    attitude: &AttitudeInput,
    opts: &VoOptions,
) -> VResult<Displacement> {
    let n = plane.normal_map;
    if !(plane.distance_m.is_finite()
        && plane.distance_m > 0.0
        && n.iter().all(|v| v.is_finite())
        && (n.norm() - 1.0).abs() < 1e-9
        && -n.z > 0.1)
    {
        return Err(VisionError::param(
            "ground plane",
            format!(
                "normal {:?}, distance {} m: the normal must be a unit vector within 84° of down and the distance finite and > 0",
                n.as_slice(),
                plane.distance_m
            ),
        ));
    }
    measure(p0, p1, k, plane.vertical_range_m(), Some(n), attitude, opts)
}

fn measure(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    k: &Intrinsics,
    agl_m: f64,
    normal_map: Option<Vector3<f64>>,
    attitude: &AttitudeInput,
    opts: &VoOptions,
) -> VResult<Displacement> {
    opts.validate()?;
    if !(agl_m.is_finite() && agl_m > 0.0) {
        return Err(VisionError::param(
            "altimeter range",
            format!("{agl_m} m: must be finite and > 0"),
        ));
    }
    let r_mc1 = *attitude.r_map_from_cam1();
    check_rotation(&r_mc1, "camera-1 attitude")?;
    let down = r_mc1.transpose() * Vector3::new(0.0, 0.0, -1.0);
    match attitude {
        AttitudeInput::Chained { .. } => {
            let est = estimate(p0, p1, k, &opts.estimate)?;
            chained(p0, p1, k, agl_m, &r_mc1, &down, &est, opts)
        }
        AttitudeInput::Ahrs {
            r_map_from_cam2, ..
        } => {
            check_rotation(r_map_from_cam2, "camera-2 attitude")?;
            // The plane N·X1 = d in camera-1 axes: level ground below the range, or
            // the given plane (d = h · N·down for the vertical range h).
            let (n, d) = match normal_map {
                None => (down, agl_m),
                Some(n) => {
                    let n = r_mc1.transpose() * n;
                    (n, agl_m * n.dot(&down))
                }
            };
            ahrs(p0, p1, k, d, &r_mc1, r_map_from_cam2, &n, opts)
        }
    }
}
