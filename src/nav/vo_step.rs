//! The VO step of one frame pair inside the navigator: the DEM-depth solve at the
//! filter's estimate with the position's uncertainty in its covariance, else the
//! plane solve at the altimeter's range.
//!
//! # Which solve
//!
//! 1. **Inliers** once: the MSAC homography of the pair ([`VoOptions::estimate`],
//!    seeded per pair) rejects the outliers; every solve below runs on its inliers
//!    with RANSAC off, so the solves and their perturbations see the same points.
//! 2. **Terrain** ([`measure_displacement_with_terrain`]), when camera 1's altitude is
//!    known: each inlier's depth from the DEM along its ray, cast from camera 1 at
//!    `c = (x̂, ŷ, alt)`, `(x̂, ŷ)` the filter's posterior mean at frame 1. It is
//!    refused (→ 3) when fewer than `min_inliers` rays meet the DEM (outside the map,
//!    voids), when the solve fails, or when it cannot be repeated at the position's
//!    spread (below). Its scale noise is the altitude's ([`PairContext::altitude_sigma_m`]),
//!    not the radar altimeter's: the depths come from the DEM and the altitude.
//! 3. **Plane** ([`measure_displacement`], AHRS attitudes, level ground at the
//!    altimeter's vertical range below camera 1, bias removed), when the range is
//!    known. Over relief it reads parallax as motion; it is the fallback.
//!
//! # The position's uncertainty (terrain solve)
//!
//! The depths, and so the step `Δ(c)`, depend on the position `c` they are cast from.
//! With the posterior covariance `P` at frame 1 the step's error gains `J δ`, `δ` the
//! position error and `J = ∂Δ_xy/∂c_xy`, whose covariance is `J P Jᵀ` (a slope of g
//! changes a depth by about g·|δ|: at 30° and 100 m off, 58 m of 2000, a 3 % scale
//! error on the step). With the eigen-decomposition `P = Σᵢ λᵢ eᵢ eᵢᵀ`,
//! `J P Jᵀ = Σᵢ gᵢ gᵢᵀ` with `gᵢ = √λᵢ · J eᵢ`, and `J eᵢ` is taken by central
//! differences of the same solve at `c ± sᵢ eᵢ`, `sᵢ = max(√λᵢ, 1 m)`: over the
//! posterior's own spread rather than infinitesimally, since `Δ(c)` is far from
//! linear over rough relief at 100 m (a one-sided difference where one side fails;
//! neither → the terrain solve is refused). The term is added to the solve's own
//! covariance (pixel noise from the residuals or as given, the altimeter term).
//!
//! It treats `J δ` as independent of the filter's position error, which it is not (it
//! is a function of it: the exact propagation `(I + J) P (I + J)ᵀ` has the cross terms
//! `J P + P Jᵀ`, which a grid filter's shift-and-diffuse prediction cannot represent);
//! the term therefore widens the prediction by what the position error adds to the
//! step without modelling that the step's error follows the position's.
//!
//! # Floors
//!
//! Both solves' own covariances (pixel noise from the residuals, independent per
//! feature) shrink as 1/√n with the features; two errors do not.
//! - **Terrain**: a sub-pixel tracking offset shared by every feature of the pair (the
//!   front end's interpolation, the renderer's or the lens's blur: not independent per
//!   corner) moves the whole image, as a rotation of `σ/f` rad would; at range `d` it
//!   is a step error of `d·σ/f` per axis. [`PairContext::track_floor_px`] is that σ
//!   (default [`DEFAULT_TRACK_FLOOR_PX`]), added to the covariance and the process
//!   noise as `(d σ/f)²·I` (`d` the mean depth). Measured without it (rendered
//!   paper-rough-render frames, exact attitudes, 40 pairs, `examples/nav_vo_nees.rs`):
//!   VO NEES 23.6, median step error 0.024 m at 2 km; the default floor is the one
//!   that brings the mean to 2 on those pairs.
//! - **Plane**: over relief the homography's one plane reads the parallax as motion,
//!   a scale and direction error that grows with the relief in the footprint, which
//!   the plane solve cannot see. [`PairContext::plane_scale_sigma`] (default
//!   [`DEFAULT_PLANE_SCALE_SIGMA`]) adds `(s·|Δ|)²·I`. Measured without it (same
//!   pairs): VO NEES 108.6, median step error 0.75 m of 30 m (2.5 %); the default is
//!   the scale error that brings the mean to about 2 there.
//!
//! # Attitude noise
//!
//! [`VoOptions::ahrs_sigma_deg`] enters the step's reported covariance ([`Solved::cov`])
//! in both solves: per step the relative-rotation error is real. The process noise
//! given to the filter ([`Solved::q`]) leaves it out of the terrain solve: frame k's
//! attitude error enters steps k and k + 1 with opposite signs and telescopes to a
//! bounded offset (`d·σ_θ`), not a random walk, so counting it per step overstates the
//! filter's growth (measured in the simulator, 200 runs of paper-rough: NEES 0.56 with
//! it, 2.09 without). The plane solve keeps it in `q`, standing in for its parallax
//! bias, which does accumulate along the track.

use crate::error::Result;
use crate::terrain::Dem;
use crate::vision::camera::Intrinsics;
use crate::vision::error::VisionError;
use crate::vision::frontend::PairStatus;
use crate::vision::measurement::{inlier_mask, inlier_subset};
use crate::vision::odometry::{measure_displacement, AttitudeInput, Displacement, VoOptions};
use crate::vision::terrain_vo::{measure_displacement_with_terrain, TerrainView};
use nalgebra::{Matrix2, Matrix3, SymmetricEigen, Vector2, Vector3};

/// Which solve gave a navigator step's displacement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VoMethod {
    /// Per-feature DEM depths at the filter's estimate.
    Terrain,
    /// The homography plane at the altimeter's range.
    Plane,
    /// No measurement: the last displacement repeated with a large variance.
    Repeated,
}

impl VoMethod {
    /// The name written in outputs: `terrain`, `plane` or `repeated`.
    pub fn name(&self) -> &'static str {
        match self {
            VoMethod::Terrain => "terrain",
            VoMethod::Plane => "plane",
            VoMethod::Repeated => "repeated",
        }
    }
}

/// Default shared tracking offset of the terrain solve (px, 1σ; module docs): 0.006 px,
/// 0.016 m per axis at 2 km with a 772 px focal length; what makes the mean VO NEES 2
/// on the measured pairs with exact attitudes (module docs).
pub const DEFAULT_TRACK_FLOOR_PX: f64 = 0.006;
/// Default relative scale error of the plane solve (1σ; module docs): 2 % of the step,
/// what makes the mean VO NEES about 2 on the measured pairs over relief.
pub const DEFAULT_PLANE_SCALE_SIGMA: f64 = 0.02;

/// Smallest perturbation of the position for the Jacobian (m).
pub const MIN_POSITION_STEP_M: f64 = 1.0;

/// What the solve knows of a pair besides its correspondences.
#[derive(Debug, Clone, Copy)]
pub struct PairContext<'a> {
    pub dem: &'a Dem,
    pub intrinsics: &'a Intrinsics,
    /// `R_map←cam` of frames 1 and 2.
    pub r_map_from_cam1: Matrix3<f64>,
    pub r_map_from_cam2: Matrix3<f64>,
    /// The filter's posterior mean at frame 1 (map, m) and its covariance (m²).
    pub position: [f64; 2],
    pub position_cov: [[f64; 2]; 2],
    /// Camera 1's altitude above the DEM datum (m), for the terrain solve, and its
    /// noise (m, 1σ), which replaces [`VoOptions::altimeter_sigma_m`] (the plane
    /// solve's range noise) in the terrain solve's covariance.
    pub altitude_m: Option<f64>,
    pub altitude_sigma_m: f64,
    /// The terrain solve's floor (px, 1σ): a tracking offset shared by every feature
    /// of the pair (module docs).
    pub track_floor_px: f64,
    /// The plane solve's relative scale error (1σ, a fraction of the step; module docs).
    pub plane_scale_sigma: f64,
    /// The altimeter's vertical range below camera 1, bias removed (m, > 0), for the
    /// plane solve.
    pub range_m: Option<f64>,
}

/// A solved step (horizontal, map frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solved {
    pub method: VoMethod,
    /// Displacement frame 1 → frame 2 (m).
    pub delta: [f64; 2],
    /// Its covariance (m², the module docs' terms).
    pub cov: [[f64; 2]; 2],
    /// The process noise for the filter (m²; `cov` without the terrain solve's
    /// attitude term, see the module docs).
    pub q: [[f64; 2]; 2],
    /// Correspondences the solve used (with depths, for the terrain solve).
    pub inliers: usize,
}

/// Why a pair gave no step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unsolved {
    /// The pair cannot be solved (the status of the last solve tried).
    Pair(PairStatus),
    /// Neither camera 1's altitude nor the altimeter's range is known: nothing scales
    /// the step.
    NoRange,
}

/// A step, a pair that gives none, or (the outer error) a bug or bad configuration.
pub type Outcome = std::result::Result<Solved, Unsolved>;

/// The step of the pair `p0 ↔ p1` (undistorted px; see the module docs).
pub fn solve(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    ctx: &PairContext<'_>,
    opts: &VoOptions,
) -> Result<Outcome> {
    let k = ctx.intrinsics;
    let mask = match inlier_mask(
        p0,
        p1,
        k,
        &k.calibrate_points(p0),
        &k.calibrate_points(p1),
        opts,
    ) {
        Ok(m) => m,
        Err(e) => return unsolved(e),
    };
    let (p0, p1) = (inlier_subset(p0, &mask), inlier_subset(p1, &mask));
    let mut fixed = *opts;
    fixed.estimate.ransac = None;
    let att = AttitudeInput::Ahrs {
        r_map_from_cam1: ctx.r_map_from_cam1,
        r_map_from_cam2: ctx.r_map_from_cam2,
    };
    let mut status = None;
    if let Some(alt) = ctx.altitude_m {
        let at_altitude = VoOptions {
            altimeter_sigma_m: ctx.altitude_sigma_m,
            ..fixed
        };
        match terrain_step(&p0, &p1, ctx, alt, &att, &at_altitude)? {
            Ok(s) => return Ok(Ok(s)),
            Err(s) => status = Some(s),
        }
    }
    let Some(range) = ctx.range_m else {
        return Ok(Err(status.map_or(Unsolved::NoRange, Unsolved::Pair)));
    };
    match measure_displacement(&p0, &p1, k, range, &att, &fixed) {
        Ok(d) => {
            let scale = ctx.plane_scale_sigma * d.delta_map.x.hypot(d.delta_map.y);
            let cov = add_isotropic(horizontal(&d.cov_map), scale * scale);
            Ok(finite(Solved {
                method: VoMethod::Plane,
                delta: [d.delta_map.x, d.delta_map.y],
                cov,
                q: cov,
                inliers: d.n_inliers,
            }))
        }
        Err(e) => unsolved(e),
    }
}

/// A pair failure for a degenerate-pair error ([`VisionError::is_degenerate_pair`]);
/// any other vision error is a bug or a bad configuration and is returned.
fn unsolved<T>(e: VisionError) -> Result<std::result::Result<T, Unsolved>> {
    match PairStatus::of_error(&e) {
        Some(s) => Ok(Err(Unsolved::Pair(s))),
        None => Err(e.into()),
    }
}

/// `s` when every number in it is finite, else a degenerate pair (no NaN leaves).
fn finite(s: Solved) -> Outcome {
    let all = s
        .delta
        .iter()
        .chain(s.cov.iter().flatten())
        .chain(s.q.iter().flatten());
    if all.copied().all(f64::is_finite) {
        Ok(s)
    } else {
        Err(Unsolved::Pair(PairStatus::Degenerate))
    }
}

/// `c + v·I`.
fn add_isotropic(c: [[f64; 2]; 2], v: f64) -> [[f64; 2]; 2] {
    [[c[0][0] + v, c[0][1]], [c[1][0], c[1][1] + v]]
}

/// The horizontal block of a map covariance.
fn horizontal(c: &Matrix3<f64>) -> [[f64; 2]; 2] {
    [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]]
}

/// The terrain solve with the position term (module docs); `Err(status)` when it is
/// refused.
fn terrain_step(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    ctx: &PairContext<'_>,
    alt: f64,
    att: &AttitudeInput,
    opts: &VoOptions,
) -> Result<std::result::Result<Solved, PairStatus>> {
    let at = |c: [f64; 2], o: &VoOptions| -> std::result::Result<Displacement, VisionError> {
        let view = TerrainView {
            dem: ctx.dem,
            camera_map: Vector3::new(c[0], c[1], alt),
        };
        measure_displacement_with_terrain(p0, p1, ctx.intrinsics, &view, att, o)
    };
    let no_ahrs = VoOptions {
        ahrs_sigma_deg: 0.0,
        ..*opts
    };
    let pair =
        |e: VisionError| -> Result<PairStatus> { PairStatus::of_error(&e).ok_or_else(|| e.into()) };
    let d = match at(ctx.position, &no_ahrs) {
        Ok(d) if d.n_inliers >= opts.estimate.min_inliers => d,
        Ok(_) => return Ok(Err(PairStatus::TooFewMatches)),
        Err(e) => return pair(e).map(Err),
    };
    let cov_full = if opts.ahrs_sigma_deg > 0.0 {
        match at(ctx.position, opts) {
            Ok(d) => d.cov_map,
            Err(e) => return pair(e).map(Err),
        }
    } else {
        d.cov_map
    };
    let delta = [d.delta_map.x, d.delta_map.y];
    let step = |c: [f64; 2]| {
        at(c, &no_ahrs)
            .ok()
            .map(|d| Vector2::new(d.delta_map.x, d.delta_map.y))
    };
    let Some(jpj) = position_term(step, ctx.position, &ctx.position_cov, delta) else {
        return Ok(Err(PairStatus::TooFewMatches));
    };
    let floor = d.d_m * ctx.track_floor_px / ctx.intrinsics.a;
    let add = |c: [[f64; 2]; 2]| {
        let m = Matrix2::new(c[0][0], c[0][1], c[1][0], c[1][1])
            + jpj
            + Matrix2::identity() * (floor * floor);
        let m = 0.5 * (m + m.transpose());
        [[m[(0, 0)], m[(0, 1)]], [m[(1, 0)], m[(1, 1)]]]
    };
    let s = Solved {
        method: VoMethod::Terrain,
        delta,
        cov: add(horizontal(&cov_full)),
        q: add(horizontal(&d.cov_map)),
        inliers: d.n_inliers,
    };
    Ok(finite(s).map_err(|_| PairStatus::Degenerate))
}

/// `J P Jᵀ` by differences of `step` (the horizontal step cast from a position) along
/// the eigenvectors of `p` at `c` (module docs); `delta` is the step at `c`. `None`
/// when both sides of an axis fail.
pub fn position_term(
    step: impl Fn([f64; 2]) -> Option<Vector2<f64>>,
    c: [f64; 2],
    p: &[[f64; 2]; 2],
    delta: [f64; 2],
) -> Option<Matrix2<f64>> {
    let pm = Matrix2::new(
        p[0][0],
        0.5 * (p[0][1] + p[1][0]),
        0.5 * (p[0][1] + p[1][0]),
        p[1][1],
    );
    let eig = SymmetricEigen::new(pm);
    let d0 = Vector2::new(delta[0], delta[1]);
    let mut out = Matrix2::zeros();
    for i in 0..2 {
        let sigma = eig.eigenvalues[i].max(0.0).sqrt();
        if sigma <= 0.0 {
            continue;
        }
        let s = sigma.max(MIN_POSITION_STEP_M);
        let e = eig.eigenvectors.column(i) * s;
        let fp = step([c[0] + e.x, c[1] + e.y]);
        let fm = step([c[0] - e.x, c[1] - e.y]);
        let je = match (fp, fm) {
            (Some(a), Some(b)) => (a - b) / (2.0 * s),
            (Some(a), None) => (a - d0) / s,
            (None, Some(b)) => (d0 - b) / s,
            (None, None) => return None,
        };
        let g = je * sigma;
        out += g * g.transpose();
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// For a linear step `Δ(c) = A c` the term is exactly `A P Aᵀ`, whatever the
    /// perturbation size (central differences are exact on a linear map).
    #[test]
    fn position_term_of_a_linear_step_is_a_p_at() {
        let a = Matrix2::new(0.01, -0.02, 0.005, 0.03);
        let p = [[400.0, 120.0], [120.0, 100.0]];
        let step = |c: [f64; 2]| Some(a * Vector2::new(c[0], c[1]));
        let c = [10.0, -5.0];
        let d = a * Vector2::new(c[0], c[1]);
        let got = position_term(step, c, &p, [d.x, d.y]).unwrap();
        let pm = Matrix2::new(p[0][0], p[0][1], p[1][0], p[1][1]);
        let want = a * pm * a.transpose();
        assert!(
            (got - want).abs().max() < 1e-12 * want.abs().max(),
            "{got} {want}"
        );
        // One-sided where one side fails: still exact for a linear step.
        let half = |c: [f64; 2]| (c[0] > 0.0).then(|| a * Vector2::new(c[0], c[1]));
        let got = position_term(half, [0.5, 0.0], &p, [0.5 * a[(0, 0)], 0.5 * a[(1, 0)]]).unwrap();
        assert!((got - want).abs().max() < 1e-9, "{got} {want}");
        assert!(position_term(|_| None, c, &p, [0.0, 0.0]).is_none());
    }
}
