//! The vision modules' error type [`VisionError`] and its result alias [`VResult`].
//!
//! A leaf: it names nothing else in the crate, so every vision file (and the crate's
//! [`crate::Error`], which carries it as [`crate::Error::Vision`]) can import it.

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
    /// The frames refute the attitudes a known-attitude pair was solved with
    /// ([`super::attitude_check`]).
    #[error("the frames contradict the attitudes: {why}")]
    AttitudeContradicted { why: String },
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
                | VisionError::AttitudeContradicted { .. }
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
