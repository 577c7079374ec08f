//! Visual odometry: from a frame pair to the camera's displacement in the map.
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

use super::camera::{CameraPose, Intrinsics, PinholeCamera};
use super::decompose::{decompose, select_solution, HomographySolution};
use super::features::{ObservedPair, World};
use super::homography::{estimate, EstimateOptions, HomographyEstimate, Matrix9, Vector9};
use super::error::{VResult, VisionError};
use nalgebra::{Matrix2, Matrix3, Rotation3, Vector2, Vector3};
use rand_distr::{Distribution, StandardNormal};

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
    fn r_map_from_cam1(&self) -> &Matrix3<f64> {
        match self {
            AttitudeInput::Chained { r_map_from_cam1 } => r_map_from_cam1,
            AttitudeInput::Ahrs {
                r_map_from_cam1, ..
            } => r_map_from_cam1,
        }
    }
}

/// Options of [`measure_displacement`].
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
    /// Covariance of `delta_map` (m²), see the module docs.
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

pub(crate) fn calibrate(k: &Intrinsics, p: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    let kinv = k.inverse();
    p.iter()
        .map(|p| {
            let x = kinv * Vector3::new(p.x, p.y, 1.0);
            Vector2::new(x.x / x.z, x.y / x.z)
        })
        .collect()
}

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

/// The map displacement and camera-2 attitude of a candidate and a plane distance.
fn map_motion(
    r_mc1: &Matrix3<f64>,
    sol: &HomographySolution,
    d: f64,
) -> (Vector3<f64>, Vector3<f64>, Matrix3<f64>) {
    let t = sol.t_over_d * d;
    let c = -(sol.r.transpose() * t);
    (r_mc1 * c, t, r_mc1 * sol.r.transpose())
}

/// The plane distance `d = h · Nᵀ down` (see the module docs).
fn plane_distance(agl_m: f64, n: &Vector3<f64>, down: &Vector3<f64>) -> VResult<f64> {
    let c = n.dot(down);
    if !(c > 0.1) {
        return Err(VisionError::NoValidSolution {
            why: format!(
                "plane normal is {:.1}° from the vertical",
                c.clamp(-1.0, 1.0).acos().to_degrees()
            ),
        });
    }
    Ok(agl_m * c)
}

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
/// replace the level normal and the vertical range, so a tilted footprint no longer
/// lengthens every step by 1/cos(tilt); chained, the homography's own normal is kept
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

/// `a (JᵀJ)⁻¹ aᵀ σ² + g gᵀ`: a solve's normal matrix `JᵀJ` (per unit pixel variance)
/// with pixel noise `σ`, mapped to the map by `a = ∂Δ/∂t`, plus a rank-one scale term
/// `g` (the altimeter's). A singular `JᵀJ` gives an enormous (not infinite) variance.
pub(crate) fn solve_cov(
    a: &Matrix3<f64>,
    jtj: &Matrix3<f64>,
    sigma: f64,
    g: &Vector3<f64>,
) -> Matrix3<f64> {
    let cov_t = jtj
        .try_inverse()
        .map(|i| i * sigma * sigma)
        .unwrap_or_else(|| Matrix3::from_diagonal_element(f64::MAX.sqrt()));
    a * cov_t * a.transpose() + g * g.transpose()
}

/// The covariance (m²) that an AHRS's attitude noise of `sigma_deg` per frame and axis
/// adds to a displacement `f(R)` computed from the relative rotation `R = R2ᵀ R1`: both
/// attitudes err independently, so the relative rotation errs by `σ√2` per axis;
/// propagated by central differences (step 1e-6 rad) of `f` about `R`. Zero for
/// `sigma_deg = 0`; an axis where `f` fails on either side adds nothing.
pub(crate) fn rotation_noise_cov(
    sigma_deg: f64,
    r: &Matrix3<f64>,
    f: impl Fn(&Matrix3<f64>) -> Option<Vector3<f64>>,
) -> Matrix3<f64> {
    let mut cov = Matrix3::zeros();
    if !(sigma_deg > 0.0) {
        return cov;
    }
    let s_rel = sigma_deg.to_radians() * std::f64::consts::SQRT_2;
    let eps = 1e-6;
    for q in 0..3 {
        let mut w = Vector3::zeros();
        w[q] = eps;
        let rp = Rotation3::new(w).matrix() * r;
        let rm = Rotation3::new(-w).matrix() * r;
        if let (Some(fp), Some(fm)) = (f(&rp), f(&rm)) {
            let g = (fp - fm) / (2.0 * eps) * s_rel;
            cov += g * g.transpose();
        }
    }
    cov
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

pub(crate) fn inlier_subset(x: &[Vector2<f64>], mask: &[bool]) -> Vec<Vector2<f64>> {
    x.iter()
        .zip(mask)
        .filter(|(_, &m)| m)
        .map(|(p, _)| *p)
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn chained(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    k: &Intrinsics,
    agl_m: f64,
    r_mc1: &Matrix3<f64>,
    down: &Vector3<f64>,
    est: &HomographyEstimate,
    opts: &VoOptions,
) -> VResult<Displacement> {
    let x0 = inlier_subset(&calibrate(k, p0), &est.inliers);
    let x1 = inlier_subset(&calibrate(k, p1), &est.inliers);
    let sols = decompose(&est.h)?;
    let idx = select_solution(&sols, &x0, &x1, Some(down))?;
    let sol = sols[idx];
    let tn = sol.t_over_d.norm();
    if tn < opts.min_t_over_d {
        return Err(VisionError::NearPureRotation {
            t_over_d: tn,
            min: opts.min_t_over_d,
        });
    }
    let d = plane_distance(agl_m, &sol.n, down)?;
    let (delta, t, r_mc2) = map_motion(r_mc1, &sol, d);

    // Covariance: Δ as a function of the homography entries, by central differences,
    // following the candidate nearest to the selected one.
    let f = |h: &Matrix3<f64>| -> Option<Vector3<f64>> {
        let cands = decompose(h).ok()?;
        let near = cands.iter().min_by(|a, b| {
            let da = (a.n - sol.n).norm() + (a.r - sol.r).norm();
            let db = (b.n - sol.n).norm() + (b.r - sol.r).norm();
            da.partial_cmp(&db).unwrap_or(std::cmp::Ordering::Equal)
        })?;
        let d = agl_m * near.n.dot(down);
        Some(map_motion(r_mc1, near, d).0)
    };
    let sigma = opts.pixel_sigma_px.or(est.sigma_px).unwrap_or(0.0);
    let mut jac = nalgebra::SMatrix::<f64, 3, 9>::zeros();
    let hv = Vector9::from_iterator(est.h.transpose().iter().copied());
    let eps = 1e-6 * hv.norm();
    let mut ok = true;
    for q in 0..9 {
        let mut hp = hv;
        let mut hm = hv;
        hp[q] += eps;
        hm[q] -= eps;
        let to_m = |v: &Vector9| Matrix3::from_row_slice(v.as_slice());
        match (f(&to_m(&hp)), f(&to_m(&hm))) {
            (Some(a), Some(b)) => jac.set_column(q, &((a - b) / (2.0 * eps))),
            _ => ok = false,
        }
    }
    let cov_h: Matrix9 = est.cov_h_per_px2 * (sigma * sigma);
    let mut cov = if ok {
        jac * cov_h * jac.transpose()
    } else {
        Matrix3::from_diagonal_element(f64::MAX.sqrt())
    };
    let dd = delta / d * opts.altimeter_sigma_m;
    cov += dd * dd.transpose();
    Ok(Displacement {
        delta_map: delta,
        cov_map: 0.5 * (cov + cov.transpose()),
        r: sol.r,
        t,
        n: sol.n,
        d_m: d,
        r_map_from_cam2: r_mc2,
        n_inliers: est.n_inliers,
        rms_px: est.rms_px,
        h: est.h,
    })
}

/// Linear least squares for `t = T/d` with `H = R + t nᵀ` known up to `t`: the rows
/// of `x1 × ((R + t nᵀ) x0) = 0`, `e1 = v·y3 − y2 + s(v t3 − t2)` and
/// `e2 = y1 − u·y3 + s(t1 − u t3)` with `y = R x0`, `s = n·x0`. The normal matrix
/// `AᵀA` does not depend on `R` and `Aᵀb` is linear in it (`Aᵀb = M vec(R)`, `M`
/// 3 × 9, `vec` row-major), so both are accumulated once and [`LinearT::solve`] costs
/// O(1) per rotation (the AHRS covariance solves for six perturbed rotations).
struct LinearT {
    chol: nalgebra::Cholesky<f64, nalgebra::U3>,
    m: nalgebra::SMatrix<f64, 3, 9>,
}

impl LinearT {
    /// `None` when `AᵀA` is singular (fewer than 2 points, or degenerate geometry).
    fn new(n: &Vector3<f64>, x0: &[Vector2<f64>], x1: &[Vector2<f64>]) -> Option<LinearT> {
        let mut ata = Matrix3::zeros();
        let mut m = nalgebra::SMatrix::<f64, 3, 9>::zeros();
        for (a, b) in x0.iter().zip(x1) {
            let xa = Vector3::new(a.x, a.y, 1.0);
            let s = n.dot(&xa);
            let (u, v) = (b.x, b.y);
            let rho1 = Vector3::new(0.0, -s, s * v);
            let rho2 = Vector3::new(s, 0.0, -s * u);
            ata += rho1 * rho1.transpose() + rho2 * rho2.transpose();
            // rhs1 = −(v·y3 − y2) = Σ_j (R_1j − v R_2j) x_j,
            // rhs2 = −(y1 − u·y3) = Σ_j (u R_2j − R_0j) x_j.
            for j in 0..3 {
                let c1 = rho1 * xa[j];
                let c2 = rho2 * xa[j];
                let mut col = |k: usize, c: Vector3<f64>| {
                    let mut mc = m.column_mut(k);
                    mc += c;
                };
                col(3 + j, c1);
                col(6 + j, -v * c1 + u * c2);
                col(j, -c2);
            }
        }
        Some(LinearT {
            chol: ata.cholesky()?,
            m,
        })
    }

    /// The least-squares `t` for rotation `r`.
    fn solve(&self, r: &Matrix3<f64>) -> Vector3<f64> {
        let vec_r = nalgebra::SVector::<f64, 9>::from_iterator(r.transpose().iter().copied());
        self.chol.solve(&(self.m * vec_r))
    }
}

/// Sampson residuals' normal equations for `t` (3 parameters): `H = R + t nᵀ`, with
/// the exact Jacobian ([`super::homography::sampson_residual_t_derivatives`]).
fn t_normal_equations(
    r: &Matrix3<f64>,
    n: &Vector3<f64>,
    t: &Vector3<f64>,
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    jp: &Matrix2<f64>,
) -> (Matrix3<f64>, Vector3<f64>, f64) {
    let h = r + t * n.transpose();
    let mut jtj = Matrix3::zeros();
    let mut jtr = Vector3::zeros();
    let mut cost = 0.0;
    for (a, b) in x0.iter().zip(x1) {
        let (res, dr) = super::homography::sampson_residual_t_derivatives(&h, n, a, b, jp);
        cost += res[0] * res[0] + res[1] * res[1];
        let j1 = Vector3::new(dr[0][0], dr[1][0], dr[2][0]);
        let j2 = Vector3::new(dr[0][1], dr[1][1], dr[2][1]);
        jtj += j1 * j1.transpose() + j2 * j2.transpose();
        jtr += j1 * res[0] + j2 * res[1];
    }
    (jtj, jtr, cost)
}

/// `t = T/d` by linear least squares then Gauss–Newton on the Sampson error; returns
/// `t`, `JᵀJ`, the cost and the linear solve (reused for the covariance).
fn solve_t(
    r: &Matrix3<f64>,
    n: &Vector3<f64>,
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    jp: &Matrix2<f64>,
) -> VResult<(Vector3<f64>, Matrix3<f64>, f64, LinearT)> {
    let linear = LinearT::new(n, x0, x1).ok_or(VisionError::Degenerate {
        why: "T/d least squares is singular".into(),
    })?;
    let mut t = linear.solve(r);
    let (mut jtj, mut jtr, mut cost) = t_normal_equations(r, n, &t, x0, x1, jp);
    for _ in 0..10 {
        let Some(step) = jtj.cholesky().map(|c| c.solve(&(-jtr))) else {
            break;
        };
        // The Gauss–Newton model's decrease, −Jᵀr·step (= Jᵀr (JᵀJ)⁻¹ Jᵀr): when it is
        // below 1e-12 of the cost the step is far below the solution's uncertainty, and
        // it is not taken (saves one evaluation of the normal equations per pair).
        if !(-jtr.dot(&step) > 1e-12 * cost) {
            break;
        }
        let cand = t + step;
        let (j2, r2, c2) = t_normal_equations(r, n, &cand, x0, x1, jp);
        if !(c2 < cost) {
            break;
        }
        let rel = (cost - c2) / cost.max(1e-300);
        t = cand;
        jtj = j2;
        jtr = r2;
        cost = c2;
        if rel < 1e-12 {
            break;
        }
    }
    Ok((t, jtj, cost, linear))
}

/// The AHRS solve for the plane `nᵀ X1 = d_m` (camera-1 axes; `n` a unit normal
/// towards the ground, `d_m` the perpendicular distance, m).
#[allow(clippy::too_many_arguments)]
fn ahrs(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    k: &Intrinsics,
    d_m: f64,
    r_mc1: &Matrix3<f64>,
    r_mc2: &Matrix3<f64>,
    plane_n: &Vector3<f64>,
    opts: &VoOptions,
) -> VResult<Displacement> {
    let x0_all = calibrate(k, p0);
    let x1_all = calibrate(k, p1);
    let mask = inlier_mask(p0, p1, k, &x0_all, &x1_all, opts)?;
    let x0 = inlier_subset(&x0_all, &mask);
    let x1 = inlier_subset(&x1_all, &mask);
    let m = x0.len();
    if m < 4 {
        return Err(VisionError::TooFewPoints { got: m, need: 4 });
    }
    let r = r_mc2.transpose() * r_mc1;
    let n = *plane_n;
    let jp = k.inverse_jacobian();
    let (t_over_d, jtj, cost, linear) = solve_t(&r, &n, &x0, &x1, &jp)?;
    let tn = t_over_d.norm();
    if tn < opts.min_t_over_d {
        return Err(VisionError::NearPureRotation {
            t_over_d: tn,
            min: opts.min_t_over_d,
        });
    }
    let sol = HomographySolution { r, t_over_d, n };
    let d = d_m;
    let (delta, t, _) = map_motion(r_mc1, &sol, d);
    // Covariance: pixel noise through t, the altimeter, and the AHRS's relative rotation.
    let sigma = opts
        .pixel_sigma_px
        .or_else(|| (m > 3).then(|| (cost / (2 * m - 3) as f64).sqrt()))
        .unwrap_or(0.0);
    let a = -(r_mc1 * r.transpose()) * d; // ∂Δ/∂t
    let mut cov = solve_cov(&a, &jtj, sigma, &(delta / d * opts.altimeter_sigma_m));
    // R = R2ᵀ R1 with independent errors in both. Propagated through the linear solve
    // (its normal matrix does not depend on R, so each solve is one 3 × 9 product).
    cov += rotation_noise_cov(opts.ahrs_sigma_deg, &r, |rq| {
        let sol = HomographySolution {
            r: *rq,
            t_over_d: linear.solve(rq),
            n,
        };
        Some(map_motion(r_mc1, &sol, d).0)
    });
    let h = r + t_over_d * n.transpose();
    let h = h / super::homography::singular_values3(&h)[1];
    Ok(Displacement {
        delta_map: delta,
        cov_map: 0.5 * (cov + cov.transpose()),
        r,
        t,
        n,
        d_m: d,
        r_map_from_cam2: *r_mc2,
        n_inliers: m,
        rms_px: (cost / m as f64).sqrt(),
        h,
    })
}

/// Dead reckoning from visual odometry alone: the position and attitude of the camera
/// advanced by one [`measure_displacement`] per frame pair.
#[derive(Debug, Clone, PartialEq)]
pub struct VisualOdometry {
    /// Estimated camera centre (map, m).
    pub position: Vector3<f64>,
    /// Estimated camera-to-map rotation (chained between AHRS-less steps).
    pub r_map_from_cam: Matrix3<f64>,
    /// Sum of the steps' covariances (m²): the dead-reckoning covariance ignoring the
    /// attitude-error growth.
    pub cov_map: Matrix3<f64>,
    /// Steps taken.
    pub steps: usize,
    pub options: VoOptions,
}

impl VisualOdometry {
    /// Starts at a known camera centre and attitude.
    pub fn new(position: Vector3<f64>, r_map_from_cam: Matrix3<f64>, options: VoOptions) -> Self {
        VisualOdometry {
            position,
            r_map_from_cam,
            cov_map: Matrix3::zeros(),
            steps: 0,
            options,
        }
    }

    /// Advances by the frame pair `p0 ↔ p1` with the altimeter's range below camera 1.
    /// With `ahrs = Some((R_map←cam1, R_map←cam2))` the attitudes are the AHRS's;
    /// otherwise camera 1's is the current estimate and camera 2's is chained. On error
    /// the state is unchanged.
    pub fn step(
        &mut self,
        p0: &[Vector2<f64>],
        p1: &[Vector2<f64>],
        k: &Intrinsics,
        agl_m: f64,
        ahrs: Option<(Matrix3<f64>, Matrix3<f64>)>,
    ) -> VResult<Displacement> {
        let att = self.attitude_input(ahrs);
        let d = measure_displacement(p0, p1, k, agl_m, &att, &self.options)?;
        self.advance(d)
    }

    /// [`VisualOdometry::step`] over a known ground plane (see
    /// [`measure_displacement_on_plane`]) instead of level ground below the range.
    pub fn step_on_plane(
        &mut self,
        p0: &[Vector2<f64>],
        p1: &[Vector2<f64>],
        k: &Intrinsics,
        plane: &GroundPlane,
        ahrs: Option<(Matrix3<f64>, Matrix3<f64>)>,
    ) -> VResult<Displacement> {
        let att = self.attitude_input(ahrs);
        let d = measure_displacement_on_plane(p0, p1, k, plane, &att, &self.options)?;
        self.advance(d)
    }

    /// [`VisualOdometry::step`] with per-feature depths from a DEM (see
    /// [`super::terrain_vo::measure_displacement_with_terrain`]); AHRS attitudes only.
    pub fn step_with_terrain(
        &mut self,
        p0: &[Vector2<f64>],
        p1: &[Vector2<f64>],
        k: &Intrinsics,
        view: &super::terrain_vo::TerrainView<'_>,
        ahrs: Option<(Matrix3<f64>, Matrix3<f64>)>,
    ) -> VResult<Displacement> {
        let att = self.attitude_input(ahrs);
        let d = super::terrain_vo::measure_displacement_with_terrain(
            p0,
            p1,
            k,
            view,
            &att,
            &self.options,
        )?;
        self.advance(d)
    }

    fn attitude_input(&self, ahrs: Option<(Matrix3<f64>, Matrix3<f64>)>) -> AttitudeInput {
        match ahrs {
            Some((r1, r2)) => AttitudeInput::Ahrs {
                r_map_from_cam1: r1,
                r_map_from_cam2: r2,
            },
            None => AttitudeInput::Chained {
                r_map_from_cam1: self.r_map_from_cam,
            },
        }
    }

    fn advance(&mut self, d: Displacement) -> VResult<Displacement> {
        self.position += d.delta_map;
        // Re-orthonormalise the chained attitude so rounding cannot accumulate.
        self.r_map_from_cam = *Rotation3::from_matrix(&d.r_map_from_cam2).matrix();
        self.cov_map += d.cov_map;
        self.steps += 1;
        Ok(d)
    }
}

/// How [`simulate_displacement`] senses a frame pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairSimOptions {
    /// Pixel noise (px, 1σ per coordinate, ≥ 0). Default 0.5 (the paper).
    pub sigma_px: f64,
    /// Altimeter range noise (m, 1σ, ≥ 0) added to the true range. Default 0.
    pub altimeter_sigma_m: f64,
    /// Altimeter bias (m) added to the true range. Default 0.
    pub altimeter_bias_m: f64,
    /// `None` (default): chained attitude, camera 1's true attitude given. `Some(σ)`:
    /// AHRS attitudes for both frames, each the truth rotated by independent Gaussian
    /// angles of σ degrees per axis (σ ≥ 0).
    pub ahrs_sigma_deg: Option<f64>,
    /// The estimator's options.
    pub vo: VoOptions,
}

impl Default for PairSimOptions {
    fn default() -> Self {
        PairSimOptions {
            sigma_px: 0.5,
            altimeter_sigma_m: 0.0,
            altimeter_bias_m: 0.0,
            ahrs_sigma_deg: None,
            vo: VoOptions::default(),
        }
    }
}

/// A simulated frame pair and what the odometry made of it.
#[derive(Debug, Clone)]
pub struct SimulatedPair {
    /// The correspondences (with pixel noise) and the true points.
    pub observed: ObservedPair,
    /// True displacement of the camera centre (map, m).
    pub truth_delta_map: Vector3<f64>,
    /// True vertical range from camera 1 to the terrain below (m).
    pub agl_true_m: f64,
    /// Range given to the estimator (m).
    pub agl_measured_m: f64,
    /// The attitudes given to the estimator.
    pub attitude: AttitudeInput,
    /// The measurement.
    pub displacement: Displacement,
}

impl SimulatedPair {
    /// Error of the measured displacement (m, map frame).
    pub fn error(&self) -> Vector3<f64> {
        self.displacement.delta_map - self.truth_delta_map
    }
}

/// A small rotation by Gaussian angles of `sigma_rad` per axis, applied in the map
/// frame on the left: `exp(ω̂) · r`.
fn perturb<R: rand::Rng + ?Sized>(r: &Matrix3<f64>, sigma_rad: f64, rng: &mut R) -> Matrix3<f64> {
    if sigma_rad == 0.0 {
        return *r;
    }
    let mut g = || -> f64 { StandardNormal.sample(rng) };
    let w = Vector3::new(g(), g(), g()) * sigma_rad;
    Rotation3::new(w).matrix() * r
}

/// Simulates one frame pair of a camera over `world` at `pose1` then `pose2` and
/// measures it: the features seen in both frames with pixel noise, the altimeter's
/// range below camera 1 (truth + bias + noise), the attitudes (camera 1's truth for
/// chained attitude, or noisy AHRS attitudes for both), then
/// [`measure_displacement`]. The random draws, in order: the pixel noise (see
/// [`World::observe_pair`]), the altimeter noise, the AHRS noise of frame 1 then 2.
///
/// This is the sensor model the flight simulation uses for the VO input `u_t`.
/// Errors: the observation's and the measurement's errors, and a camera centre whose
/// ground height is not defined (outside the DEM or over a void).
pub fn simulate_displacement<R: rand::Rng + ?Sized>(
    world: &World<'_>,
    camera: &PinholeCamera,
    pose1: &CameraPose,
    pose2: &CameraPose,
    opts: &PairSimOptions,
    rng: &mut R,
) -> VResult<SimulatedPair> {
    for (what, v) in [
        ("altimeter sigma", opts.altimeter_sigma_m),
        ("AHRS sigma", opts.ahrs_sigma_deg.unwrap_or(0.0)),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(VisionError::param(
                what,
                format!("{v}: must be finite and ≥ 0"),
            ));
        }
    }
    if !opts.altimeter_bias_m.is_finite() {
        return Err(VisionError::param("altimeter bias", "must be finite"));
    }
    let observed = world.observe_pair(camera, pose1, pose2, opts.sigma_px, rng)?;
    let ground = world.dem.height_at(pose1.position.x, pose1.position.y);
    if !ground.is_finite() {
        return Err(VisionError::param(
            "camera position",
            "no terrain height below camera 1 (outside the DEM or a void)",
        ));
    }
    let agl_true_m = pose1.position.z - ground;
    let noise: f64 = if opts.altimeter_sigma_m > 0.0 {
        let z: f64 = StandardNormal.sample(rng);
        z * opts.altimeter_sigma_m
    } else {
        0.0
    };
    let agl_measured_m = agl_true_m + opts.altimeter_bias_m + noise;
    let attitude = match opts.ahrs_sigma_deg {
        None => AttitudeInput::Chained {
            r_map_from_cam1: pose1.r_map_from_cam,
        },
        Some(s) => {
            let s = s.to_radians();
            let r1 = perturb(&pose1.r_map_from_cam, s, rng);
            let r2 = perturb(&pose2.r_map_from_cam, s, rng);
            AttitudeInput::Ahrs {
                r_map_from_cam1: r1,
                r_map_from_cam2: r2,
            }
        }
    };
    let displacement = measure_displacement(
        &observed.p0,
        &observed.p1,
        &camera.intrinsics,
        agl_measured_m,
        &attitude,
        &opts.vo,
    )?;
    Ok(SimulatedPair {
        truth_delta_map: pose2.position - pose1.position,
        observed,
        agl_true_m,
        agl_measured_m,
        attitude,
        displacement,
    })
}
