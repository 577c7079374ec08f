//! The pinhole camera: intrinsics `A` (the paper's eq. 19), projection, back-projection
//! and the nadir mount on the vehicle.
//!
//! # Pixel coordinates
//!
//! Pixels are continuous `(u, v)`: `u` grows to the right (columns), `v` downwards
//! (rows); the top-left corner of the image is `(0, 0)` and pixel `(i, j)`'s centre is
//! `(i + ½, j + ½)`. A `W × H` image spans `[0, W] × [0, H]`.
//!
//! # Frames
//!
//! - **Map**: x east, y north, z up (metres).
//! - **Body** (the vehicle): x forward, y right, z down (FRD), with the usual aerospace
//!   Euler angles relative to the local north-east-down frame, applied yaw → pitch →
//!   roll ([`Attitude`]): yaw is the heading, clockwise from north; pitch is positive
//!   nose up; roll is positive right wing down.
//! - **Camera**: x right, y down (image rows), z along the optical axis.
//! - **Nadir mount** ([`nadir_camera_to_body`]): the optical axis is the body's z (down),
//!   the image x axis is the vehicle's right and the image y axis points to the
//!   vehicle's rear, so image rows increase backwards. Flying level and heading north,
//!   the image is a map with north up and east to the right:
//!   `R_map←cam = diag(1, −1, −1)`.

use super::error::{VResult, VisionError};
use nalgebra::{Matrix2, Matrix3, Rotation3, Unit, Vector2, Vector3};

/// Pinhole intrinsics as in the paper's eq. 19:
///
/// ```text
///     ⎡ a   −a·cot φ   u0 ⎤
/// A = ⎢ 0    b/sin φ   v0 ⎥      p = A x,  x = (X/Z, Y/Z, 1)
///     ⎣ 0      0        1 ⎦
/// ```
///
/// `a`, `b` are the focal lengths in pixels along u and v, `(u0, v0)` the principal
/// point (pixels), `φ` the angle between the pixel axes (π/2 for square pixels, no skew).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal scaling along u (px), > 0.
    pub a: f64,
    /// Focal scaling along v (px), > 0.
    pub b: f64,
    /// Principal point u (px).
    pub u0: f64,
    /// Principal point v (px).
    pub v0: f64,
    /// Skew angle φ (radians), in (0, π); π/2 means no skew.
    pub phi: f64,
}

impl Intrinsics {
    /// Intrinsics from their parameters; errors when a focal length is not finite and
    /// positive, the principal point is not finite, or `φ ∉ (0, π)`.
    pub fn new(a: f64, b: f64, u0: f64, v0: f64, phi: f64) -> VResult<Intrinsics> {
        if !(a.is_finite() && a > 0.0 && b.is_finite() && b > 0.0) {
            return Err(VisionError::param(
                "focal lengths",
                format!("a = {a}, b = {b}: must be finite and > 0"),
            ));
        }
        if !(u0.is_finite() && v0.is_finite()) {
            return Err(VisionError::param(
                "principal point",
                format!("({u0}, {v0}) is not finite"),
            ));
        }
        if !(phi > 1e-6 && phi < std::f64::consts::PI - 1e-6) {
            return Err(VisionError::param(
                "skew angle",
                format!("φ = {phi} rad: must lie in (0, π)"),
            ));
        }
        Ok(Intrinsics { a, b, u0, v0, phi })
    }

    /// Square pixels (`a = b`, `φ = 90°`), principal point at the image centre, focal
    /// length from the horizontal field of view: `a = (W/2) / tan(hfov/2)`.
    pub fn from_fov(width_px: f64, height_px: f64, hfov_rad: f64) -> VResult<Intrinsics> {
        if !(width_px.is_finite() && width_px > 0.0 && height_px.is_finite() && height_px > 0.0) {
            return Err(VisionError::param(
                "image size",
                format!("{width_px} × {height_px} px"),
            ));
        }
        if !(hfov_rad > 0.0 && hfov_rad < std::f64::consts::PI) {
            return Err(VisionError::param(
                "field of view",
                format!("{hfov_rad} rad: must lie in (0, π)"),
            ));
        }
        let a = 0.5 * width_px / (0.5 * hfov_rad).tan();
        Intrinsics::new(
            a,
            a,
            0.5 * width_px,
            0.5 * height_px,
            std::f64::consts::FRAC_PI_2,
        )
    }

    /// Reads the parameters back from a calibration matrix of the form above (after
    /// scaling so that `K₃₃ = 1`). Errors when the bottom row is not `(0, 0, k)`,
    /// `K₂₁ ≠ 0`, or a parameter is out of range.
    pub fn from_matrix(k: &Matrix3<f64>) -> VResult<Intrinsics> {
        if k.iter().any(|v| !v.is_finite()) {
            return Err(VisionError::NonFinite {
                what: "K".into(),
                index: 0,
            });
        }
        let s = k[(2, 2)];
        if s.abs() < 1e-300 {
            return Err(VisionError::param("K", "K₃₃ is zero"));
        }
        let k = k / s;
        let tol = 1e-12 * k.abs().max();
        if k[(2, 0)].abs() > tol || k[(2, 1)].abs() > tol || k[(1, 0)].abs() > tol {
            return Err(VisionError::param(
                "K",
                "must be upper triangular with bottom row (0, 0, 1)",
            ));
        }
        let a = k[(0, 0)];
        // K₁₂ = −a·cot φ  ⇒  φ = atan2(a, −K₁₂) for a > 0.
        let phi = a.atan2(-k[(0, 1)]);
        let b = k[(1, 1)] * phi.sin();
        Intrinsics::new(a, b, k[(0, 2)], k[(1, 2)], phi)
    }

    /// The calibration matrix `A`.
    pub fn matrix(&self) -> Matrix3<f64> {
        let s = -self.a / self.phi.tan();
        let c = self.b / self.phi.sin();
        Matrix3::new(self.a, s, self.u0, 0.0, c, self.v0, 0.0, 0.0, 1.0)
    }

    /// `A⁻¹` in closed form.
    pub fn inverse(&self) -> Matrix3<f64> {
        let a = self.a;
        let s = -self.a / self.phi.tan();
        let c = self.b / self.phi.sin();
        Matrix3::new(
            1.0 / a,
            -s / (a * c),
            (s * self.v0 - c * self.u0) / (a * c),
            0.0,
            1.0 / c,
            -self.v0 / c,
            0.0,
            0.0,
            1.0,
        )
    }

    /// The upper-left 2×2 block of `A⁻¹`: `∂x/∂p`, how a pixel displacement maps to
    /// calibrated coordinates (used to express errors in pixels).
    pub fn inverse_jacobian(&self) -> Matrix2<f64> {
        self.inverse().fixed_view::<2, 2>(0, 0).into_owned()
    }

    /// Pixel of calibrated coordinates `x` (`x_z = 1` or any homogeneous scale).
    #[inline]
    pub fn to_pixel(&self, x: &Vector3<f64>) -> Vector2<f64> {
        let p = self.matrix() * x;
        Vector2::new(p.x / p.z, p.y / p.z)
    }

    /// Calibrated coordinates `x = A⁻¹ (u, v, 1)` of a pixel (`x_z = 1`).
    #[inline]
    pub fn to_calibrated(&self, p: &Vector2<f64>) -> Vector3<f64> {
        apply_inverse(&self.inverse(), p)
    }

    /// The inhomogeneous calibrated coordinates `(x_x/x_z, x_y/x_z)` of
    /// `x = A⁻¹ (u, v, 1)` for every pixel, with `A⁻¹` formed once (it takes a `tan` and
    /// a `sin`). For a finite pixel `x_z` is exactly 1, so each point is the `x, y` of
    /// [`Intrinsics::to_calibrated`]; a non-finite pixel gives NaN in both coordinates.
    pub fn calibrate_points(&self, p: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
        let k_inv = self.inverse();
        p.iter()
            .map(|p| {
                let x = apply_inverse(&k_inv, p);
                Vector2::new(x.x / x.z, x.y / x.z)
            })
            .collect()
    }
}

/// `A⁻¹ (u, v, 1)` for a given `A⁻¹`: the product behind every pixel-to-calibrated
/// conversion of [`Intrinsics`].
#[inline]
fn apply_inverse(k_inv: &Matrix3<f64>, p: &Vector2<f64>) -> Vector3<f64> {
    k_inv * Vector3::new(p.x, p.y, 1.0)
}

/// A pinhole camera: intrinsics and image size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeCamera {
    pub intrinsics: Intrinsics,
    /// Image width (px).
    pub width_px: f64,
    /// Image height (px).
    pub height_px: f64,
}

impl PinholeCamera {
    /// A camera with square pixels from its image size and horizontal field of view
    /// (radians), principal point at the centre.
    pub fn from_fov(width_px: f64, height_px: f64, hfov_rad: f64) -> VResult<PinholeCamera> {
        Ok(PinholeCamera {
            intrinsics: Intrinsics::from_fov(width_px, height_px, hfov_rad)?,
            width_px,
            height_px,
        })
    }

    /// The paper's camera: 640 × 480 px, 45° horizontal field of view.
    pub fn paper() -> PinholeCamera {
        PinholeCamera::from_fov(640.0, 480.0, 45f64.to_radians()).expect("valid constants")
    }

    /// Pixel of a camera-frame point, `None` when the point is not in front of the
    /// camera (`Z ≤ 0`) or not finite. The pixel may lie outside the image; see
    /// [`PinholeCamera::in_image`].
    pub fn project(&self, x_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        self.projector().project(x_cam)
    }

    /// [`PinholeCamera::project`] with the calibration matrix built once, for
    /// projecting many points (building `A` takes a `tan` and a `sin`).
    pub fn projector(&self) -> Projector {
        Projector {
            k: self.intrinsics.matrix(),
        }
    }

    /// Whether a pixel lies inside the image `[0, W] × [0, H]`.
    pub fn in_image(&self, p: &Vector2<f64>) -> bool {
        p.x >= 0.0 && p.x <= self.width_px && p.y >= 0.0 && p.y <= self.height_px
    }

    /// Unit ray (camera frame) through a pixel; it points into the scene (`z > 0`).
    pub fn back_project(&self, p: &Vector2<f64>) -> Unit<Vector3<f64>> {
        Unit::new_normalize(self.intrinsics.to_calibrated(p))
    }

    /// The four image corners (px), clockwise from the top-left.
    pub fn corners(&self) -> [Vector2<f64>; 4] {
        [
            Vector2::new(0.0, 0.0),
            Vector2::new(self.width_px, 0.0),
            Vector2::new(self.width_px, self.height_px),
            Vector2::new(0.0, self.height_px),
        ]
    }
}

/// A camera's projection with its calibration matrix `A` computed once (see
/// [`PinholeCamera::projector`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projector {
    k: Matrix3<f64>,
}

impl Projector {
    /// Pixel of a camera-frame point: `A (X / Z)` dehomogenised, `None` when the point
    /// is not in front of the camera (`Z ≤ 0`) or not finite.
    #[inline]
    pub fn project(&self, x_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if !(x_cam.z > 0.0) || !x_cam.iter().all(|v| v.is_finite()) {
            return None;
        }
        let p = self.k * (x_cam / x_cam.z);
        Some(Vector2::new(p.x / p.z, p.y / p.z))
    }
}

/// Vehicle attitude: aerospace Euler angles (radians) of the body (x forward, y right,
/// z down) relative to local north-east-down, applied yaw, then pitch, then roll.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Attitude {
    /// Roll (rad), positive right wing down.
    pub roll: f64,
    /// Pitch (rad), positive nose up.
    pub pitch: f64,
    /// Yaw = heading (rad), clockwise from north (0 = north, π/2 = east).
    pub yaw: f64,
}

/// NED → ENU (map): `v_enu = (v_E, v_N, −v_D)`; its own inverse.
pub const NED_TO_ENU: Matrix3<f64> = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0);

impl Attitude {
    /// An attitude from angles in degrees.
    pub fn from_degrees(roll: f64, pitch: f64, yaw: f64) -> Attitude {
        Attitude {
            roll: roll.to_radians(),
            pitch: pitch.to_radians(),
            yaw: yaw.to_radians(),
        }
    }

    /// The body-to-NED rotation `Rz(yaw) · Ry(pitch) · Rx(roll)`.
    pub fn body_to_ned(&self) -> Matrix3<f64> {
        *Rotation3::from_euler_angles(self.roll, self.pitch, self.yaw).matrix()
    }

    /// The body-to-map rotation (map x east, y north, z up).
    pub fn body_to_map(&self) -> Matrix3<f64> {
        NED_TO_ENU * self.body_to_ned()
    }

    /// The camera-to-map rotation `R_map←cam` of a nadir camera ([`nadir_camera_to_body`])
    /// on a vehicle with this attitude: its columns are the camera axes in map
    /// coordinates.
    pub fn nadir_camera_to_map(&self) -> Matrix3<f64> {
        self.body_to_map() * nadir_camera_to_body()
    }

    /// The attitude of a body-to-map rotation (inverse of [`Attitude::body_to_map`]).
    pub fn from_body_to_map(r: &Matrix3<f64>) -> Attitude {
        let ned = NED_TO_ENU.transpose() * r;
        let rot = Rotation3::from_matrix(&ned);
        let (roll, pitch, yaw) = rot.euler_angles();
        Attitude { roll, pitch, yaw }
    }

    /// The vehicle attitude of a nadir camera's camera-to-map rotation.
    pub fn from_nadir_camera_to_map(r: &Matrix3<f64>) -> Attitude {
        Attitude::from_body_to_map(&(r * nadir_camera_to_body().transpose()))
    }
}

/// The camera-to-body rotation of the nadir mount: camera x = body y (right), camera
/// y = −body x (rear), camera z = body z (down).
pub fn nadir_camera_to_body() -> Matrix3<f64> {
    Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
}

/// The pose of a camera in the map: its centre and its camera-to-map rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Camera centre in the map frame (m): east, north, up.
    pub position: Vector3<f64>,
    /// `R_map←cam`: camera axes in map coordinates (columns).
    pub r_map_from_cam: Matrix3<f64>,
}

impl CameraPose {
    /// The pose of a nadir camera at `position` on a vehicle with `attitude`.
    pub fn nadir(position: Vector3<f64>, attitude: &Attitude) -> CameraPose {
        CameraPose {
            position,
            r_map_from_cam: attitude.nadir_camera_to_map(),
        }
    }

    /// A map point in camera coordinates: `R_map←camᵀ (X − C)`.
    #[inline]
    pub fn to_camera(&self, x_map: &Vector3<f64>) -> Vector3<f64> {
        self.r_map_from_cam.transpose() * (x_map - self.position)
    }

    /// A camera-frame direction in the map frame.
    #[inline]
    pub fn dir_to_map(&self, d_cam: &Vector3<f64>) -> Vector3<f64> {
        self.r_map_from_cam * d_cam
    }

    /// The relative motion `(R, T)` from this pose (frame 1) to `other` (frame 2) in the
    /// module's convention `X2 = R X1 + T`: `R = R2ᵀ R1`, `T = R2ᵀ (C1 − C2)`.
    pub fn relative_to(&self, other: &CameraPose) -> (Matrix3<f64>, Vector3<f64>) {
        let r2t = other.r_map_from_cam.transpose();
        (
            r2t * self.r_map_from_cam,
            r2t * (self.position - other.position),
        )
    }

    /// The map's down direction `(0, 0, −1)` in camera coordinates: the normal of a
    /// horizontal ground plane, pointing from the camera to the ground.
    pub fn down_in_camera(&self) -> Vector3<f64> {
        self.r_map_from_cam.transpose() * Vector3::new(0.0, 0.0, -1.0)
    }
}
