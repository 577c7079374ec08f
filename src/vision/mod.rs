//! Camera model, ground features and homography visual odometry (VO).
//!
//! The pipeline of one frame pair, in the order of the modules:
//!
//! 1. [`camera`]: the pinhole intrinsics `A` (the paper's eq. 19), projection and
//!    back-projection, and the nadir mount (vehicle attitude → camera-to-map rotation).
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
//!    homography rotations or taken from an AHRS, and a frame-pair simulator.
//! 6. [`terrain_vo`]: the alternative to the plane of 5 when a DEM is at hand: each
//!    feature's depth from the DEM along its ray, and the translation by reprojection
//!    least squares (no planar-scene assumption, no parallax bias over relief).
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

pub mod camera;
pub mod camera_file;
pub mod decompose;
pub mod describe;
pub mod detect;
pub mod features;
pub mod frontend;
pub mod homography;
pub mod image;
pub mod odometry;
pub mod pair;
pub mod terrain_vo;
pub mod track;

pub use camera::{Attitude, CameraPose, Intrinsics, PinholeCamera};
pub use decompose::{decompose, select_solution, HomographySolution};
pub use features::{Feature, FeatureField, World};
pub use homography::{estimate, EstimateOptions, HomographyEstimate, RansacOptions};
pub use odometry::{
    measure_displacement, simulate_displacement, AttitudeInput, Displacement, PairSimOptions,
    SimulatedPair, VisualOdometry, VoOptions,
};

/// What can go wrong between correspondences and a displacement.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum VisionError {
    /// Fewer correspondences than the estimator needs.
    #[error("{got} point correspondences, need at least {need}")]
    TooFewPoints { got: usize, need: usize },
    /// The two point lists differ in length.
    #[error("{p0} points in frame 0 but {p1} in frame 1")]
    LengthMismatch { p0: usize, p1: usize },
    /// A coordinate (or a matrix entry) is NaN or infinite.
    #[error("non-finite value in {what} (index {index})")]
    NonFinite { what: String, index: usize },
    /// All points of one frame lie on (or very near) one line: no homography is defined.
    #[error("the points of frame {frame} are collinear (spread ratio {ratio:.3e})")]
    Collinear { frame: usize, ratio: f64 },
    /// The DLT system has more than one null vector (e.g. repeated points).
    #[error("degenerate correspondences: the DLT system is rank-deficient ({why})")]
    Degenerate { why: String },
    /// The motion is (nearly) a pure rotation: `T/d` is too small to be measured.
    #[error("near-pure rotation: |T/d| = {t_over_d:.3e} is below {min:.3e} (baseline too short for the height)")]
    NearPureRotation { t_over_d: f64, min: f64 },
    /// No decomposition candidate puts the points in front of both cameras.
    #[error("no homography decomposition has positive depth for the points ({why})")]
    NoValidSolution { why: String },
    /// Robust estimation found too few inliers.
    #[error("{inliers} inliers of {total} correspondences, need at least {need}")]
    TooFewInliers {
        inliers: usize,
        total: usize,
        need: usize,
    },
    /// A parameter is out of its valid range.
    #[error("invalid {what}: {why}")]
    InvalidParameter { what: String, why: String },
    /// A matrix that must be invertible is not.
    #[error("singular matrix: {what}")]
    Singular { what: String },
}

impl VisionError {
    /// Whether the error says only that this frame pair cannot give a displacement (too
    /// few or degenerate correspondences, too few inliers, near-pure rotation, no
    /// physically valid decomposition, a singular normalisation from coincident
    /// points): a flight counts and flags such a pair and dead-reckons over it. Every
    /// other error (mismatched lists, non-finite values, invalid parameters) is a bug
    /// or a bad configuration and must stop the caller.
    pub fn is_degenerate_pair(&self) -> bool {
        matches!(
            self,
            VisionError::TooFewPoints { .. }
                | VisionError::Collinear { .. }
                | VisionError::Degenerate { .. }
                | VisionError::NearPureRotation { .. }
                | VisionError::NoValidSolution { .. }
                | VisionError::TooFewInliers { .. }
                | VisionError::Singular { .. }
        )
    }

    pub(crate) fn param(what: impl Into<String>, why: impl Into<String>) -> Self {
        VisionError::InvalidParameter {
            what: what.into(),
            why: why.into(),
        }
    }
}

/// Short alias for results of this module.
pub type VResult<T> = std::result::Result<T, VisionError>;

/// The skew-symmetric matrix `v̂` with `v̂ w = v × w`.
#[inline]
pub fn skew(v: &nalgebra::Vector3<f64>) -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}
