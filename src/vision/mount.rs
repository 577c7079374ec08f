//! The airframe's attitude as autopilots report it, and how the camera sits on the
//! airframe: together they give the camera-to-map rotation `R_map←cam` without the
//! gimbal lock of a camera attitude at nadir.
//!
//! # Frames
//!
//! - **NED**: local north, east, down. **Map**: east, north, up
//!   ([`crate::terrain`]); `R_ENU←NED` ([`NED_TO_ENU`]) swaps the first two axes and
//!   negates the third.
//! - **Body** (the airframe): x forward, y right, z down (FRD), as MAVLink's ATTITUDE
//!   and ATTITUDE_QUATERNION report it.
//! - **Camera**: x right, y down the image (rows), z the optical axis ([`super`]).
//!
//! # Airframe attitude
//!
//! [`AirframeAttitude::Euler`] holds z-y-x Euler angles in radians: the body is the NED
//! frame turned by yaw ψ about z (heading, clockwise from north seen from above), then
//! pitch θ about the new y (nose up positive), then roll φ about the new x (right wing
//! down positive), so `R_NED←body = Rz(ψ) · Ry(θ) · Rx(φ)`.
//! [`AirframeAttitude::Quaternion`] is the unit quaternion of the same rotation
//! `R_NED←body` (w, x, y, z; MAVLink's q1..q4).
//!
//! # Mount
//!
//! [`CameraMount::r_body_from_cam`] is `R_body←cam`: its columns are the camera axes in
//! body coordinates. The default is the nadir mount of [`nadir_camera_to_body`]: the
//! optical axis along body z (down), image x along body y (right), image y along −body x
//! (rear), so the top edge of the image points forward. [`CameraMount::from_degrees`]
//! turns it: `R_body←cam = Rz(yaw) · Ry(pitch) · Rx(roll) · R_default`, the rotation
//! about the **body** axes, applied after the default mount; pitch θ moves the optical
//! axis from `(0, 0, 1)` to `(sin θ, 0, cos θ)`, so a camera tilted 10° forward is
//! pitch 10°, and roll φ moves it to `(0, −sin φ, cos φ)` (tilted to the left).
//!
//! The camera-to-map rotation is `R_map←cam = R_ENU←NED · R_NED←body · R_body←cam`
//! ([`CameraMount::camera_to_map`]). Level and heading north with the default mount it
//! is `diag(1, −1, −1)`: image x east, image y south, the optical axis down.
//!
//! # Why no gimbal lock
//!
//! z-y-x Euler angles are singular only at pitch ±90°, where yaw and roll turn about the
//! same axis. The camera yaw–pitch–roll of [`super::pair::CameraAttitude`] describes the
//! optical axis itself, so a nadir camera sits at pitch −90°, exactly on the
//! singularity: a 0.5° sideways tilt there swings its yaw and roll by ±90° or more. Here
//! the angles describe the airframe, which flies near pitch 0 (the middle of the chart,
//! where a small tilt changes the angles by about as much), and the nadir pointing is
//! carried by the fixed matrix `R_body←cam`, not by an angle. The quaternion has no
//! singularity at all. The mount's own angles are singular at a mount pitch of ±90°
//! (a camera looking straight forward or back), but they only build the fixed matrix
//! once, so nothing swings.

use super::camera::{nadir_camera_to_body, NED_TO_ENU};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};

/// The airframe's attitude as autopilots report it (MAVLink ATTITUDE /
/// ATTITUDE_QUATERNION): body axes x forward, y right, z down, relative to local
/// north-east-down (NED). Conventions in the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AirframeAttitude {
    /// z-y-x Euler angles (yaw, then pitch, then roll), radians.
    Euler {
        roll_rad: f64,
        pitch_rad: f64,
        yaw_rad: f64,
    },
    /// Unit quaternion body → NED (w, x, y, z), as MAVLink's ATTITUDE_QUATERNION q1..q4.
    Quaternion(UnitQuaternion<f64>),
}

impl AirframeAttitude {
    /// `R_NED←body`: `Rz(yaw) · Ry(pitch) · Rx(roll)` for Euler angles, the
    /// quaternion's rotation matrix otherwise.
    pub fn body_to_ned(&self) -> Rotation3<f64> {
        match self {
            AirframeAttitude::Euler {
                roll_rad,
                pitch_rad,
                yaw_rad,
            } => Rotation3::from_euler_angles(*roll_rad, *pitch_rad, *yaw_rad),
            AirframeAttitude::Quaternion(q) => q.to_rotation_matrix(),
        }
    }
}

/// How the camera sits on the airframe: `r_body_from_cam` (columns: camera axes x right,
/// y down-the-image, z optical axis, in body coordinates). Default: nadir, image top
/// forward (camera x = body y, camera y = −body x, camera z = body z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraMount {
    /// `R_body←cam`.
    pub r_body_from_cam: Matrix3<f64>,
}

impl Default for CameraMount {
    /// The nadir mount, image top forward ([`nadir_camera_to_body`]).
    fn default() -> Self {
        CameraMount {
            r_body_from_cam: nadir_camera_to_body(),
        }
    }
}

impl CameraMount {
    /// The default mount turned by roll, pitch, yaw (degrees, z-y-x about the BODY axes,
    /// applied after the default mount): e.g. a camera tilted 10° forward is pitch 10°.
    /// `R_body←cam = Rz(yaw) · Ry(pitch) · Rx(roll) · R_default` (module docs).
    pub fn from_degrees(roll_deg: f64, pitch_deg: f64, yaw_deg: f64) -> CameraMount {
        let turn = Rotation3::from_euler_angles(
            roll_deg.to_radians(),
            pitch_deg.to_radians(),
            yaw_deg.to_radians(),
        );
        CameraMount {
            r_body_from_cam: turn.matrix() * nadir_camera_to_body(),
        }
    }

    /// R_map←cam, map = east-north-up: R_ENU←NED · R_NED←body · R_body←cam.
    pub fn camera_to_map(&self, airframe: &AirframeAttitude) -> Matrix3<f64> {
        NED_TO_ENU * airframe.body_to_ned().matrix() * self.r_body_from_cam
    }

    /// The airframe attitude `R_NED←body` that gives the camera-to-map rotation
    /// `r_map_from_cam` on this mount (the inverse of [`CameraMount::camera_to_map`]):
    /// `R_NED←ENU · R_map←cam · R_body←camᵀ`. `r_map_from_cam` must be a rotation (it
    /// is not re-orthonormalised).
    pub fn body_to_ned_of(&self, r_map_from_cam: &Matrix3<f64>) -> Rotation3<f64> {
        Rotation3::from_matrix_unchecked(
            NED_TO_ENU.transpose() * r_map_from_cam * self.r_body_from_cam.transpose(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::camera::Attitude;
    use crate::vision::pair::CameraAttitude;
    use nalgebra::{Unit, Vector3};

    fn euler_deg(roll: f64, pitch: f64, yaw: f64) -> AirframeAttitude {
        AirframeAttitude::Euler {
            roll_rad: roll.to_radians(),
            pitch_rad: pitch.to_radians(),
            yaw_rad: yaw.to_radians(),
        }
    }

    /// The same z-y-x attitude as a quaternion, composed from its three elementary
    /// turns (independently of nalgebra's Euler-angle code).
    fn quaternion_deg(roll: f64, pitch: f64, yaw: f64) -> AirframeAttitude {
        let turn = |axis: Vector3<f64>, deg: f64| {
            UnitQuaternion::from_axis_angle(&Unit::new_normalize(axis), deg.to_radians())
        };
        AirframeAttitude::Quaternion(
            turn(Vector3::z(), yaw) * turn(Vector3::y(), pitch) * turn(Vector3::x(), roll),
        )
    }

    /// The angle (degrees) of the rotation between two rotation matrices.
    fn angle_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        Rotation3::from_matrix_unchecked(a.transpose() * b)
            .angle()
            .to_degrees()
    }

    #[test]
    fn level_default_mount_is_the_nadir_convention() {
        let m = CameraMount::default();
        let r = m.camera_to_map(&euler_deg(0.0, 0.0, 0.0));
        let nadir = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        assert!((r - nadir).abs().max() < 1e-12, "{r}");
        assert_eq!(CameraMount::from_degrees(0.0, 0.0, 0.0), m);
        for yaw in [0.0, 30.0, 90.0, 181.0, -45.0] {
            let ours = m.camera_to_map(&euler_deg(0.0, 0.0, yaw));
            let cam = CameraAttitude {
                roll_deg: 0.0,
                pitch_deg: -90.0,
                yaw_deg: yaw,
            }
            .camera_to_map();
            assert!(
                (ours - cam).abs().max() < 1e-12,
                "yaw {yaw}: {ours} vs {cam}"
            );
            // And the vision module's nadir camera on the same airframe.
            let v = Attitude::from_degrees(0.0, 0.0, yaw).nadir_camera_to_map();
            assert!((ours - v).abs().max() < 1e-12, "yaw {yaw}");
        }
    }

    #[test]
    fn a_small_tilt_stays_small_in_both_conventions() {
        let m = CameraMount::default();
        let heading = 30.0;
        let nadir = m.camera_to_map(&euler_deg(0.0, 0.0, heading));
        // The camera's yaw–pitch–roll of `vtrn vo`'s POSES (optical axis as x) of a
        // camera-to-map rotation.
        let camera_yaw = |r: &Matrix3<f64>| {
            let cam_to_optical = Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
            Attitude::from_body_to_map(&(r * cam_to_optical.transpose()))
                .yaw
                .to_degrees()
        };
        let mut cam_yaws = Vec::new();
        for tilt in [0.5, -0.5] {
            for att in [
                euler_deg(tilt, 0.0, heading),
                quaternion_deg(tilt, 0.0, heading),
            ] {
                let r = m.camera_to_map(&att);
                let a = angle_deg(&nadir, &r);
                assert!(a <= 0.5 + 1e-9 && a > 0.49, "{att:?}: {a}°");
                // Read back as the airframe's angles: roll = the tilt, the rest as flown.
                let (roll, pitch, yaw) = m.body_to_ned_of(&r).euler_angles();
                assert!((roll.to_degrees() - tilt).abs() < 1e-9, "{roll}");
                assert!(pitch.abs() < 1e-9 && (yaw.to_degrees() - heading).abs() < 1e-9);
                cam_yaws.push(camera_yaw(&r));
            }
        }
        // The camera convention at pitch −90° swings: opposite tilts of 0.5° differ in
        // yaw by far more than a degree.
        let swing = (cam_yaws[0] - cam_yaws[2]).abs();
        assert!(swing > 90.0, "camera yaws {cam_yaws:?}");
    }

    #[test]
    fn euler_and_quaternion_agree() {
        let m = CameraMount::from_degrees(2.0, 10.0, -5.0);
        for (r, p, y) in [
            (0.0, 0.0, 0.0),
            (3.0, -2.0, 123.0),
            (-20.0, 15.0, -170.0),
            (45.0, 80.0, 359.0),
        ] {
            let (e, q) = (euler_deg(r, p, y), quaternion_deg(r, p, y));
            let d = (e.body_to_ned().matrix() - q.body_to_ned().matrix())
                .abs()
                .max();
            assert!(d < 1e-12, "{r} {p} {y}: {d}");
            let d = (m.camera_to_map(&e) - m.camera_to_map(&q)).abs().max();
            assert!(d < 1e-12, "{r} {p} {y}: {d}");
        }
    }

    #[test]
    fn mount_angles_turn_the_optical_axis_about_the_body_axes() {
        let level = euler_deg(0.0, 0.0, 0.0);
        let axis = |m: CameraMount| m.camera_to_map(&level) * Vector3::z();
        // Tilted 10° forward: the optical axis leans north (forward) from straight down.
        let (s, c) = 10f64.to_radians().sin_cos();
        let fwd = axis(CameraMount::from_degrees(0.0, 10.0, 0.0));
        assert!((fwd - Vector3::new(0.0, s, -c)).norm() < 1e-12, "{fwd}");
        // Roll 10°: it leans to the left (west).
        let left = axis(CameraMount::from_degrees(10.0, 0.0, 0.0));
        assert!((left - Vector3::new(-s, 0.0, -c)).norm() < 1e-12, "{left}");
        // Yaw 90° about the body's z: the optical axis stays down, the top edge (−y)
        // turns from forward (north) to the right (east).
        let m = CameraMount::from_degrees(0.0, 0.0, 90.0);
        let top = m.camera_to_map(&level) * -Vector3::y();
        assert!((top - Vector3::x()).norm() < 1e-12, "{top}");
        // A pitched airframe with a mount that undoes it looks straight down again.
        let m = CameraMount::from_degrees(0.0, -5.0, 0.0);
        let down = m.camera_to_map(&euler_deg(0.0, 5.0, 0.0)) * Vector3::z();
        assert!((down + Vector3::z()).norm() < 1e-12, "{down}");
    }
}
