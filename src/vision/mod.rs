//! Camera model, ground features and homography visual odometry (VO).
//!
//! The pipeline of one frame pair, in the order of the modules:
//!
//! 1. [`camera`]: the pinhole intrinsics `A` (the paper's eq. 19), projection and
//!    back-projection, and the nadir mount (vehicle attitude → camera-to-map rotation).
//!    [`mount`]: the airframe's attitude as autopilots report it (Euler angles or a
//!    quaternion, NED) and the camera's mount on it, without gimbal lock at nadir.
//! 2. [`features`]: static 3-D points on the DEM surface, generated lazily per map tile
//!    from a seed, seen in two frames with Gaussian pixel noise (the simulator's camera).
//! 3. [`homography`]: the DLT on calibrated, Hartley-normalised coordinates (the
//!    Kronecker form `x0ᵀ ⊗ x̂1`, 3 rows per point), an optional Levenberg–Marquardt
//!    refinement of the Sampson error in pixels, and a seeded MSAC wrapper.
//! 4. [`mod@decompose`]: the up-to-4 candidates `{R, T/d, N}` of `H = R + T Nᵀ / d`
//!    (Ma et al., *An Invitation to 3-D Vision*, §5.3), the positive-depth filter and
//!    selection by the known ground normal.
//! 5. [`odometry`]: metric translation from the radar altimeter, the camera-centre
//!    displacement in the map frame with its covariance, attitude chained from the
//!    homography rotations or taken from an AHRS. Its inputs and output
//!    ([`AttitudeInput`], [`VoOptions`], [`Displacement`]) and the steps it shares with
//!    6 are in [`measurement`].
//! 6. [`terrain_vo`]: the alternative to the plane of 5 when a DEM is at hand: each
//!    feature's depth from the DEM along its ray, and the translation by reprojection
//!    least squares (no planar-scene assumption, no parallax bias over relief).
//! 7. [`dead_reckoning`]: [`VisualOdometry`], the camera advanced by one measurement of
//!    5 or 6 per frame pair.
//!
//! [`linalg`] holds the small matrix helpers and [`mod@error`] the [`VisionError`] every
//! step returns. A simulated frame pair measured end to end is
//! [`crate::sim::vo_pair`].
//!
//! Real camera frames (`vtrn vo`) come in through the image front end:
//! [`mod@image`] (PNG/JPEG/TIFF → luminance, pyramids), [`camera_file`] (the camera
//! TOML, lens distortion), [`detect`] (Shi–Tomasi with spread), [`describe`] (steered
//! BRIEF, ratio test + cross-check), [`track`] (pyramidal Lucas–Kanade,
//! forward–backward check), [`frontend`] (a pair → correspondences, the method chosen
//! per pair) and [`pair`] (correspondences → the camera's motion).
//!
//! # Frames and conventions
//!
//! - **Map**: x east, y north, z up, metres (see [`crate::terrain`]).
//! - **Camera**: x right, y down (image rows grow along y), z along the optical axis.
//!   A camera-frame point `X` projects to the pixel `p = A · X / X_z`.
//! - **Two frames**: `X2 = R X1 + T` maps camera-1 coordinates to camera-2 coordinates;
//!   `T` is in metres in the camera-2 frame. The ground plane is `Nᵀ X1 = d`, `N` the
//!   unit normal in camera-1 coordinates pointing **from the camera to the ground**
//!   (for a nadir camera `N ≈ (0, 0, 1)` and `d` is the height above the plane), so
//!   `X2 = H X1` with `H = R + T Nᵀ / d`.
//! - **Calibrated coordinates**: `x = A⁻¹ p` (homogeneous, `x_z = 1`). The homography of
//!   pixels is `G = A H A⁻¹`, so `H = A⁻¹ G A`. Every `H` this module returns is the
//!   calibrated one, scaled so that its second singular value is 1 and signed so that
//!   `x1ᵀ H x0 > 0` (positive depth).
//! - **Displacement**: camera 2's centre in camera-1 coordinates is `C = −Rᵀ T`; in the
//!   map it is `R_map←cam1 · C`.
//!
//! # Errors
//!
//! Degenerate input is reported as a [`VisionError`] (too few points, non-finite values,
//! collinear points, a rank-deficient system, a near-pure rotation, no candidate with
//! positive depth); `?` carries it into [`crate::Error::Vision`].

// `!(a > b)` is deliberate throughout: it is also true when a value is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod attitude_check;
pub mod camera;
pub mod camera_file;
pub mod dead_reckoning;
pub mod decompose;
pub mod describe;
pub mod detect;
pub mod error;
pub mod features;
pub mod frontend;
pub mod homography;
pub mod image;
pub mod linalg;
pub mod measurement;
pub mod mount;
pub mod odometry;
pub mod pair;
mod plane_ahrs;
mod plane_chained;
pub mod terrain_vo;
pub mod track;
mod vo_covariance;

pub use camera::{Attitude, CameraPose, Intrinsics, PinholeCamera};
pub use dead_reckoning::VisualOdometry;
pub use decompose::{decompose, select_solution, HomographySolution};
pub use error::{VResult, VisionError};
pub use features::{Feature, FeatureField, World};
pub use homography::{estimate, EstimateOptions, HomographyEstimate, RansacOptions};
pub use linalg::skew;
pub use measurement::{AttitudeInput, Displacement, VoOptions};
pub use mount::{AirframeAttitude, CameraMount};
pub use odometry::measure_displacement;
