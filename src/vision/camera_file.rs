//! The camera file (TOML) of `vtrn vo`: image size, pinhole intrinsics, optional
//! Brown–Conrady lens distortion and the optional mount on the airframe.
//!
//! ```toml
//! [camera]
//! width_px = 4000     # image width, px: an integer in [16, 100000]
//! height_px = 2250    # image height, px: an integer in [16, 100000]
//! fx_px = 2340.4      # focal length along image x (columns), px: [1, 1e6]
//! fy_px = 2340.4      # focal length along image y (rows), px: [1, 1e6]
//! cx_px = 2000.0      # principal point x, px from the left image edge: [0, width_px]
//! cy_px = 1125.0      # principal point y, px from the top image edge: [0, height_px]
//! # Optional Brown–Conrady distortion (OpenCV's convention), default 0:
//! k1 = 0.0            # radial, dimensionless: [-10, 10]
//! k2 = 0.0            # radial: [-10, 10]
//! k3 = 0.0            # radial: [-10, 10]
//! p1 = 0.0            # tangential: [-1, 1]
//! p2 = 0.0            # tangential: [-1, 1]
//!
//! # Optional: how the camera sits on the airframe, default 0 (nadir, image top forward)
//! [mount]
//! roll_deg = 0.0      # about the body's x (forward), degrees: [-180, 180]
//! pitch_deg = 0.0     # about the body's y (right): 10 = tilted 10° forward; [-180, 180]
//! yaw_deg = 0.0       # about the body's z (down): [-180, 180]
//! ```
//!
//! The `[mount]` angles turn the default nadir mount about the airframe's body axes
//! (z-y-x, after the default mount; [`CameraMount::from_degrees`], conventions in
//! [`super::mount`]). They matter only where the airframe's attitude is given (as
//! autopilots report it); a camera attitude of its own (`vtrn vo`'s POSES) ignores them.
//!
//! Pixel coordinates follow [`super::camera`] (the top-left image corner is `(0, 0)`;
//! for a principal point at the image centre write `cx_px = width_px / 2`). Unknown keys
//! are refused, and so is a value outside its range (the error names the key).
//!
//! # Distortion
//!
//! With `x = (u − cx)/fx`, `y = (v − cy)/fy` the ideal (undistorted) normalised
//! coordinates and `r² = x² + y²`, the lens maps them to the observed ones
//!
//! ```text
//! x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)
//! y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y
//! ```
//!
//! [`CameraModel::undistort`] inverts it by Newton's method (the 2 × 2 Jacobian of the
//! map above) and returns the ideal pixel `(fx x + cx, fy y + cy)`; it gives `None` where
//! the iteration does not converge to 1e-9 (normalised units), which happens only far
//! outside the image for strong distortion. Feature positions are undistorted before
//! the homography, so every pixel the homography sees is an ideal pinhole pixel.

use super::camera::{Intrinsics, PinholeCamera};
use super::mount::CameraMount;
use crate::error::{Error, FormatKind, Location, Result};
use crate::toml_input::{parse_toml, Range};
use nalgebra::Vector2;
use serde::Deserialize;
use std::path::Path;

/// Range of `width_px` and `height_px`.
pub const SIZE_RANGE: Range = Range::closed(16.0, 100_000.0, "px");
/// Range of `fx_px` and `fy_px`.
pub const FOCAL_RANGE: Range = Range::closed(1.0, 1e6, "px");
/// Range of `k1`, `k2`, `k3`.
pub const RADIAL_RANGE: Range = Range::closed(-10.0, 10.0, "");
/// Range of `p1`, `p2`.
pub const TANGENTIAL_RANGE: Range = Range::closed(-1.0, 1.0, "");
/// Range of the `[mount]` angles `roll_deg`, `pitch_deg`, `yaw_deg`.
pub const MOUNT_RANGE: Range = Range::closed(-180.0, 180.0, "°");

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileToml {
    camera: CameraToml,
    #[serde(default)]
    mount: MountToml,
}

/// The `[mount]` table (degrees, default 0).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct MountToml {
    #[serde(default)]
    roll_deg: f64,
    #[serde(default)]
    pitch_deg: f64,
    #[serde(default)]
    yaw_deg: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraToml {
    width_px: u64,
    height_px: u64,
    fx_px: f64,
    fy_px: f64,
    cx_px: f64,
    cy_px: f64,
    #[serde(default)]
    k1: f64,
    #[serde(default)]
    k2: f64,
    #[serde(default)]
    k3: f64,
    #[serde(default)]
    p1: f64,
    #[serde(default)]
    p2: f64,
}

/// Brown–Conrady distortion coefficients (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub k3: f64,
    pub p1: f64,
    pub p2: f64,
}

impl Distortion {
    /// Whether every coefficient is zero (the identity).
    pub fn is_zero(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0 && self.k3 == 0.0 && self.p1 == 0.0 && self.p2 == 0.0
    }

    /// The distorted normalised coordinates of ideal ones `(x, y)`.
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        (
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// The ideal normalised coordinates whose distortion is `(xd, yd)` (Newton), or
    /// `None` when it does not converge.
    pub fn invert(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        if self.is_zero() {
            return Some((xd, yd));
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..30 {
            let (fx, fy) = self.apply(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() < 1e-12 && ey.abs() < 1e-12 {
                return Some((x, y));
            }
            // Jacobian by central differences (the map is smooth and cheap).
            let h = 1e-7;
            let (ax, ay) = self.apply(x + h, y);
            let (bx, by) = self.apply(x - h, y);
            let (cx, cy) = self.apply(x, y + h);
            let (dx, dy) = self.apply(x, y - h);
            let (j11, j21) = ((ax - bx) / (2.0 * h), (ay - by) / (2.0 * h));
            let (j12, j22) = ((cx - dx) / (2.0 * h), (cy - dy) / (2.0 * h));
            let det = j11 * j22 - j12 * j21;
            if !(det.abs() > 1e-12) {
                return None;
            }
            x -= (j22 * ex - j12 * ey) / det;
            y -= (-j21 * ex + j11 * ey) / det;
            if !(x.is_finite() && y.is_finite()) {
                return None;
            }
        }
        let (fx, fy) = self.apply(x, y);
        ((fx - xd).abs() < 1e-9 && (fy - yd).abs() < 1e-9).then_some((x, y))
    }
}

/// The distortion model's normalised coordinates `((u − cx)/fx, (v − cy)/fy)` of a
/// pixel. Camera files have no skew, and the lens model is defined on exactly these
/// differences and quotients; [`Intrinsics::to_calibrated`] is the same map in exact
/// arithmetic, but its closed-form `A⁻¹` carries `cot(π/2) ≈ 6e-17` (not 0) in floating
/// point and orders the operations differently, so it differs in the last bits.
fn to_lens_plane(k: &Intrinsics, p: &Vector2<f64>) -> (f64, f64) {
    ((p.x - k.u0) / k.a, (p.y - k.v0) / k.b)
}

/// The pixel `(fx x + cx, fy y + cy)` of normalised coordinates (the inverse of
/// [`to_lens_plane`]).
fn from_lens_plane(k: &Intrinsics, x: f64, y: f64) -> Vector2<f64> {
    Vector2::new(k.a * x + k.u0, k.b * y + k.v0)
}

/// A camera read from a camera file: the pinhole model, its image size, the lens
/// distortion and the mount on the airframe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// Pinhole intrinsics (no skew) and image size.
    pub pinhole: PinholeCamera,
    /// Lens distortion.
    pub distortion: Distortion,
    /// How the camera sits on the airframe (`[mount]`, default nadir, image top
    /// forward).
    pub mount: CameraMount,
}

impl CameraModel {
    /// Image width (px).
    pub fn width(&self) -> usize {
        self.pinhole.width_px as usize
    }

    /// Image height (px).
    pub fn height(&self) -> usize {
        self.pinhole.height_px as usize
    }

    /// The ideal (undistorted) pixel of an observed pixel, `None` when the inversion
    /// fails (see the module docs).
    pub fn undistort(&self, p: &Vector2<f64>) -> Option<Vector2<f64>> {
        let k = &self.pinhole.intrinsics;
        if self.distortion.is_zero() {
            return Some(*p);
        }
        let (x, y) = to_lens_plane(k, p);
        let (x, y) = self.distortion.invert(x, y)?;
        Some(from_lens_plane(k, x, y))
    }

    /// The observed pixel of an ideal one (the forward lens model).
    pub fn distort(&self, p: &Vector2<f64>) -> Vector2<f64> {
        let k = &self.pinhole.intrinsics;
        let (x, y) = to_lens_plane(k, p);
        let (x, y) = self.distortion.apply(x, y);
        from_lens_plane(k, x, y)
    }

    /// Reads a camera file (format in the module docs).
    pub fn load(path: &Path) -> Result<CameraModel> {
        let bytes = crate::fsio::read_bytes(path)?;
        let text = std::str::from_utf8(&bytes).map_err(|e| {
            Error::format(
                path,
                Location::Byte(e.valid_up_to() as u64),
                FormatKind::BadValue,
                "not UTF-8 text",
            )
        })?;
        Self::parse(text, path)
    }

    /// Parses camera-file text (`path` names the source in errors).
    pub fn parse(text: &str, path: &Path) -> Result<CameraModel> {
        let f: FileToml = parse_toml(text, path)?;
        let c = f.camera;
        SIZE_RANGE.check(path, "camera.width_px", c.width_px as f64)?;
        SIZE_RANGE.check(path, "camera.height_px", c.height_px as f64)?;
        FOCAL_RANGE.check(path, "camera.fx_px", c.fx_px)?;
        FOCAL_RANGE.check(path, "camera.fy_px", c.fy_px)?;
        let (w, h) = (c.width_px as f64, c.height_px as f64);
        Range::closed(0.0, w, "px (0 to width_px)").check(path, "camera.cx_px", c.cx_px)?;
        Range::closed(0.0, h, "px (0 to height_px)").check(path, "camera.cy_px", c.cy_px)?;
        for (key, v) in [
            ("camera.k1", c.k1),
            ("camera.k2", c.k2),
            ("camera.k3", c.k3),
        ] {
            RADIAL_RANGE.check(path, key, v)?;
        }
        for (key, v) in [("camera.p1", c.p1), ("camera.p2", c.p2)] {
            TANGENTIAL_RANGE.check(path, key, v)?;
        }
        let m = f.mount;
        for (key, v) in [
            ("mount.roll_deg", m.roll_deg),
            ("mount.pitch_deg", m.pitch_deg),
            ("mount.yaw_deg", m.yaw_deg),
        ] {
            MOUNT_RANGE.check(path, key, v)?;
        }
        let intrinsics = Intrinsics::new(
            c.fx_px,
            c.fy_px,
            c.cx_px,
            c.cy_px,
            std::f64::consts::FRAC_PI_2,
        )
        .map_err(|e| {
            Error::format(
                path,
                Location::Key("camera".into()),
                FormatKind::BadValue,
                e.to_string(),
            )
        })?;
        Ok(CameraModel {
            pinhole: PinholeCamera {
                intrinsics,
                width_px: w,
                height_px: h,
            },
            distortion: Distortion {
                k1: c.k1,
                k2: c.k2,
                k3: c.k3,
                p1: c.p1,
                p2: c.p2,
            },
            mount: CameraMount::from_degrees(m.roll_deg, m.pitch_deg, m.yaw_deg),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "[camera]\nwidth_px = 4000\nheight_px = 2250\nfx_px = 2340.4\nfy_px = 2340.4\ncx_px = 2000.0\ncy_px = 1125.0\n";

    #[test]
    fn parses_and_refuses() {
        let p = Path::new("cam.toml");
        let c = CameraModel::parse(GOOD, p).unwrap();
        assert_eq!((c.width(), c.height()), (4000, 2250));
        assert!(c.distortion.is_zero());
        let e = CameraModel::parse(&format!("{GOOD}zoom = 2\n"), p).unwrap_err();
        assert!(e.to_string().contains("unknown key"), "{e}");
        let e = CameraModel::parse(&GOOD.replace("2340.4\nfy", "-1\nfy"), p).unwrap_err();
        assert!(e.to_string().contains("camera.fx_px"), "{e}");
        let e = CameraModel::parse(&GOOD.replace("cx_px = 2000.0", "cx_px = 4001"), p).unwrap_err();
        assert!(e.to_string().contains("camera.cx_px"), "{e}");
        let e = CameraModel::parse("[camera]\nwidth_px = 10\n", p).unwrap_err();
        assert!(e.to_string().contains("cam.toml"), "{e}");
    }

    #[test]
    fn mount_table() {
        let p = Path::new("cam.toml");
        assert_eq!(
            CameraModel::parse(GOOD, p).unwrap().mount,
            CameraMount::default()
        );
        let c = CameraModel::parse(&format!("{GOOD}[mount]\npitch_deg = 10.0\n"), p).unwrap();
        assert_eq!(c.mount, CameraMount::from_degrees(0.0, 10.0, 0.0));
        assert_ne!(c.mount, CameraMount::default());
        let e = CameraModel::parse(&format!("{GOOD}[mount]\npitch_deg = 190\n"), p).unwrap_err();
        assert!(e.to_string().contains("mount.pitch_deg"), "{e}");
        let e = CameraModel::parse(&format!("{GOOD}[mount]\ntilt_deg = 1\n"), p).unwrap_err();
        assert!(e.to_string().contains("unknown key"), "{e}");
    }

    #[test]
    fn undistort_inverts_distort() {
        let text = format!("{GOOD}k1 = -0.12\nk2 = 0.05\nk3 = -0.01\np1 = 0.001\np2 = -0.002\n");
        let c = CameraModel::parse(&text, Path::new("cam.toml")).unwrap();
        for &(u, v) in &[
            (0.0, 0.0),
            (4000.0, 2250.0),
            (1234.5, 987.6),
            (2000.0, 1125.0),
        ] {
            let ideal = Vector2::new(u, v);
            let obs = c.distort(&ideal);
            let back = c.undistort(&obs).unwrap();
            assert!((back - ideal).norm() < 1e-6, "{u},{v}: {back:?}");
        }
        // A corner moves by tens of pixels under this distortion.
        assert!((c.distort(&Vector2::new(0.0, 0.0)) - Vector2::new(0.0, 0.0)).norm() > 10.0);
    }
}
