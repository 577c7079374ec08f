//! Visual odometry with per-feature depths from the DEM: the translation between two
//! frames without the planar-scene assumption of the homography.
//!
//! # Why
//!
//! The homography `H = R + T Nᵀ/d` models the ground as one plane. Over relief the
//! features lie off that plane, their parallax is read as motion, and `T` is biased by
//! an amount that depends on where the camera is (on paper-rough, the 1000 runs share
//! the map and the track, and their mean terminal error was 2.5 m north from it). With
//! a DEM and the camera's position (the navigation solution), the depth of every
//! feature is known and no plane is needed.
//!
//! # What is computed
//!
//! With both attitudes known (AHRS: `R = R2ᵀ R1`, camera axes as in [`super`]):
//!
//! 1. **Inliers**: the MSAC homography of the pair, as the plane solve uses
//!    ([`super::measurement::VoOptions::estimate`]), only to reject outliers (its
//!    threshold of a few pixels is far above the parallax of 3″ relief at 2 km).
//! 2. **Depths**: for each inlier's frame-1 ray `q = (x, y, 1)` (calibrated), the map
//!    direction `r = R_map←cam1 q` and the depth `λ` (camera-1 z, m) at which
//!    `c + λ r` meets the DEM's bilinear surface, `c` the camera's map position: the
//!    fixed point of `g(λ) = (c_z − h(c_xy + λ r_xy)) / (−r_z)` from the nadir height,
//!    which the iteration `λ ← g(λ)` reaches while the terrain slope times the ray's
//!    tangent off nadir, `|g′|`, is below 1 (at 22.5° half field of view, slopes below
//!    ~65°). It is found by Newton's method on `g(λ) − λ` with the bilinear gradient
//!    (2–3 lookups per ray), accepted where `|g′| < 1`; where Newton fails, by the
//!    iteration `λ ← g(λ)` itself; each at most 20 iterations, to 1e-6 of the depth.
//!    A ray that does not converge or meets a void is dropped. The frame-1 point is
//!    `X = λ q`.
//! 3. **Translation**: `X2 = R X + T` must project to the frame-2 pixel `x1 = (u, v)`.
//!    With `Y = R X` and `z2 = Y_z + T_z`, the reprojection error
//!    `e = (u, v) − (Y_xy + T_xy)/z2` is linear in `T` at fixed `z2`:
//!    `z2·e = [−1, 0, u; 0, −1, v] T − (Y_x − u Y_z, Y_y − v Y_z)`. Weighted least
//!    squares in pixels (`M = (∂x/∂p)⁻¹` maps calibrated errors to pixels), re-solved
//!    three times with `z2` from the previous `T` (from `T = 0`); this is the
//!    reprojection least-squares `T` to far below the pixel noise.
//! 4. **Covariance**: `σ_res² (Σ Aᵢᵀ MᵀM Aᵢ / z2ᵢ²)⁻¹` for `T`: `σ_res` the
//!    residuals' RMS, or for a given pixel noise `σ` (both frames)
//!    `σ·√(1 + mean (λ/z2)²)`, since frame 1's noise moves the point across its ray
//!    and reaches frame 2 scaled by the depth ratio; through `Δ = R_map←cam1 (−Rᵀ T)` to the map; plus the
//!    AHRS's relative-rotation noise by central differences of the solve, and the
//!    altimeter term of the plane solve (`Δ/d · σ`, standing in for the camera
//!    altitude's error, which scales every depth).
//!
//! # When it fails
//!
//! Fewer than 4 inliers with depths ([`VisionError::TooFewPoints`]), a singular normal
//! matrix ([`VisionError::Degenerate`]), a near-pure rotation
//! ([`VisionError::NearPureRotation`]), a chained attitude ([`VisionError::InvalidParameter`]:
//! the depths need camera 1's attitude, and the homography's rotation would carry the
//! parallax back in). Its accuracy rests on the position: a horizontal error `δ`
//! changes each depth by about `slope · δ` (0.3 m at 10 % slope and 3 m off, 1.5e-4
//! of 2 km).

use super::camera::Intrinsics;
use super::error::{VResult, VisionError};
use super::linalg::singular_values3;
use super::measurement::{
    check_rotation, inlier_mask, inlier_subset, AttitudeInput, Displacement, VoOptions,
};
use super::vo_covariance::{rotation_noise_cov, solve_cov};
use crate::terrain::Dem;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// The terrain the camera looks at: the DEM and camera 1's map position (m; x, y the
/// navigation estimate, z the flight altitude above the DEM's datum).
#[derive(Debug, Clone, Copy)]
pub struct TerrainView<'a> {
    pub dem: &'a Dem,
    pub camera_map: Vector3<f64>,
}

/// Most fixed-point iterations per ray, and the relative change that ends them.
const DEPTH_ITERATIONS: usize = 20;
const DEPTH_TOLERANCE: f64 = 1e-6;

/// The depth (camera-1 z, m) at which the ray `c + λ r` (map frame, `r_z < 0`) meets the
/// DEM surface; `None` when the iteration does not converge or meets a void.
pub fn ray_depth(dem: &Dem, c: &Vector3<f64>, r: &Vector3<f64>) -> Option<f64> {
    DepthSolver::new(dem, c).depth(r)
}

/// [`ray_depth`] for many rays from one camera centre: the DEM's map grid and the
/// height below the centre (where every ray's iteration starts) are looked up once.
struct DepthSolver<'a> {
    dem: &'a Dem,
    grid: crate::terrain::MapGrid,
    c: Vector3<f64>,
    nadir_h: f64,
}

impl<'a> DepthSolver<'a> {
    fn new(dem: &'a Dem, c: &Vector3<f64>) -> Self {
        let grid = dem.map_grid();
        let mut s = DepthSolver {
            dem,
            grid,
            c: *c,
            nadir_h: 0.0,
        };
        s.nadir_h = s.height(c.x, c.y);
        s
    }

    /// `Dem::height_at` with the map grid looked up once (the same arithmetic).
    #[inline]
    fn height(&self, x: f64, y: f64) -> f64 {
        let (col, row) = self.grid.to_grid(x, y);
        self.dem.bilinear(col, row)
    }

    /// Height (m) and map gradient (∂h/∂x, ∂h/∂y) of the bilinear surface.
    #[inline]
    fn height_and_gradient(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let (col, row) = self.grid.to_grid(x, y);
        let (h, dc, dr) = self.dem.bilinear_with_gradient(col, row);
        (h, dc / self.grid.dx, -dr / self.grid.dy)
    }

    /// The depth of ray `r` (module docs, step 2): Newton's method on the fixed point,
    /// then, where that fails (a crease of the bilinear surface that it steps across
    /// back and forth), the fixed-point iteration itself.
    fn depth(&self, r: &Vector3<f64>) -> Option<f64> {
        if !(r.z < 0.0) {
            return None;
        }
        let start = (self.c.z - self.nadir_h) / -r.z;
        self.newton(r, start).or_else(|| self.fixed_point(r, start))
    }

    /// Newton's method on `λ = g(λ) = (c_z − h(c_xy + λ r_xy)) / (−r_z)`:
    /// `λ ← λ + (g − λ) / (1 − g′)`, `g′ = (∇h · r_xy) / r_z`, until the step is below
    /// [`DEPTH_TOLERANCE`] of the depth (quadratic convergence within a cell: 2–3
    /// lookups where the fixed point takes about 6). The root is accepted only where
    /// `|g′| < 1`, the condition under which the fixed-point iteration converges to it
    /// (so the same rays are dropped as by [`Self::fixed_point`]).
    fn newton(&self, r: &Vector3<f64>, start: f64) -> Option<f64> {
        let c = &self.c;
        let mut lambda = start;
        for _ in 0..DEPTH_ITERATIONS {
            if !(lambda.is_finite() && lambda > 0.0) {
                return None;
            }
            let (h, hx, hy) = self.height_and_gradient(c.x + lambda * r.x, c.y + lambda * r.y);
            let g = (c.z - h) / -r.z;
            let slope = (hx * r.x + hy * r.y) / r.z;
            if !(g.is_finite() && slope.abs() < 1.0) {
                return None;
            }
            let next = lambda + (g - lambda) / (1.0 - slope);
            if (next - lambda).abs() <= DEPTH_TOLERANCE * lambda {
                return (next > 0.0).then_some(next);
            }
            lambda = next;
        }
        None
    }

    /// The fixed-point iteration `λ ← g(λ)` from `start`, at most [`DEPTH_ITERATIONS`]
    /// lookups, until the change is below [`DEPTH_TOLERANCE`] of the depth.
    fn fixed_point(&self, r: &Vector3<f64>, start: f64) -> Option<f64> {
        let c = &self.c;
        let mut lambda = start;
        for _ in 0..DEPTH_ITERATIONS {
            if !(lambda.is_finite() && lambda > 0.0) {
                return None;
            }
            let h = self.height(c.x + lambda * r.x, c.y + lambda * r.y);
            let next = (c.z - h) / -r.z;
            if !next.is_finite() {
                return None;
            }
            if (next - lambda).abs() <= DEPTH_TOLERANCE * lambda {
                return (next > 0.0).then_some(next);
            }
            lambda = next;
        }
        None
    }
}

/// The weighted normal equations of the translation at depths `z2` (one per point):
/// `(Σ AᵀMᵀMA/z2², Σ AᵀMᵀM b/z2²)` with `A = [−1, 0, u; 0, −1, v]` and
/// `b = (Y_x − u Y_z, Y_y − v Y_z)`, `ys` the rotated points `Y = R X`.
fn normal_equations(
    ys: &[Vector3<f64>],
    x1: &[Vector2<f64>],
    z2: &[f64],
    mtm: &Matrix2<f64>,
) -> (Matrix3<f64>, Vector3<f64>) {
    // Written out on arrays: the products and sums of nalgebra's `Aᵀ·MᵀM·w`, `·A` and
    // `·b`, term by term in the same order (bit-identical, the zero and −1 entries of
    // `A` multiplied as they are), without its generic loops.
    let m = [[mtm[(0, 0)], mtm[(0, 1)]], [mtm[(1, 0)], mtm[(1, 1)]]];
    let mut ata = [[0.0f64; 3]; 3];
    let mut atb = [0.0f64; 3];
    for ((y, b1), &z) in ys.iter().zip(x1).zip(z2) {
        let (u, v) = (b1.x, b1.y);
        let a = [[-1.0, 0.0], [0.0, -1.0], [u, v]]; // Aᵀ, 3 × 2
        let b = [y.x - u * y.z, y.y - v * y.z];
        let w = 1.0 / (z * z);
        let am: [[f64; 2]; 3] = std::array::from_fn(|i| {
            std::array::from_fn(|j| (a[i][0] * m[0][j] + a[i][1] * m[1][j]) * w)
        });
        for i in 0..3 {
            for j in 0..3 {
                ata[i][j] += am[i][0] * a[j][0] + am[i][1] * a[j][1];
            }
            atb[i] += am[i][0] * b[0] + am[i][1] * b[1];
        }
    }
    (
        Matrix3::from_fn(|i, j| ata[i][j]),
        Vector3::new(atb[0], atb[1], atb[2]),
    )
}

/// Reprojection least-squares `T` (see the module docs, step 3) from the rotated
/// points `ys = R X`, with its final normal matrix and depths in frame 2; `None` when
/// singular.
fn solve_translation(
    ys: &[Vector3<f64>],
    x1: &[Vector2<f64>],
    mtm: &Matrix2<f64>,
) -> Option<(Vector3<f64>, Matrix3<f64>, Vec<f64>)> {
    let mut t = Vector3::zeros();
    let mut z2: Vec<f64> = ys.iter().map(|y| y.z).collect();
    let mut ata = Matrix3::zeros();
    for _ in 0..3 {
        let (a, b) = normal_equations(ys, x1, &z2, mtm);
        t = a.cholesky()?.solve(&b);
        ata = a;
        z2 = ys.iter().map(|y| y.z + t.z).collect();
        if z2.iter().any(|z| !(*z > 0.0)) {
            return None;
        }
    }
    Some((t, ata, z2))
}

/// Both cameras' camera-to-map rotations of an AHRS attitude input, checked; a chained
/// input is refused (see the module docs).
fn ahrs_attitudes(attitude: &AttitudeInput) -> VResult<(Matrix3<f64>, Matrix3<f64>)> {
    let AttitudeInput::Ahrs {
        r_map_from_cam1: r_mc1,
        r_map_from_cam2: r_mc2,
    } = *attitude
    else {
        return Err(VisionError::param(
            "attitude",
            "per-feature terrain depths need both frames' attitudes (an AHRS), not a chained one",
        ));
    };
    check_rotation(&r_mc1, "camera-1 attitude")?;
    check_rotation(&r_mc2, "camera-2 attitude")?;
    Ok((r_mc1, r_mc2))
}

/// The frame-1 points `X = λ q` of the calibrated inliers `x0` from their DEM depths
/// (module docs, step 2), with their frame-2 points `x1`; rays without a depth are
/// dropped.
fn points_from_depths(
    view: &TerrainView<'_>,
    r_mc1: &Matrix3<f64>,
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
) -> (Vec<Vector3<f64>>, Vec<Vector2<f64>>) {
    let solver = DepthSolver::new(view.dem, &view.camera_map);
    let mut pts = Vec::with_capacity(x0.len());
    let mut kept = Vec::with_capacity(x0.len());
    for (a, b) in x0.iter().zip(x1) {
        let q = Vector3::new(a.x, a.y, 1.0);
        if let Some(l) = solver.depth(&(r_mc1 * q)) {
            pts.push(q * l);
            kept.push(*b);
        }
    }
    (pts, kept)
}

/// The sum of squared reprojection residuals in pixels (`mi` maps calibrated errors to
/// pixels) of the rotated points `ys` moved by `t`, at the frame-2 depths `z2`.
fn residual_cost(
    ys: &[Vector3<f64>],
    x1: &[Vector2<f64>],
    z2: &[f64],
    t: &Vector3<f64>,
    mi: &Matrix2<f64>,
) -> f64 {
    ys.iter()
        .zip(x1)
        .zip(z2)
        .map(|((y, b), &z)| {
            let y = y + t;
            let e = mi * Vector2::new(b.x - y.x / z, b.y - y.y / z);
            e.norm_squared()
        })
        .sum()
}

/// The residual's noise per axis (px): frame 2's pixel noise, and frame 1's moving the
/// point across its ray, which reaches frame 2 scaled by the depth ratio λ/z2 (≈ 1):
/// σ_res² = σ²·(1 + mean (λ/z2)²) for a given pixel σ; the residuals' own RMS (from
/// their sum of squares `cost`) already holds both.
fn residual_sigma(opts: &VoOptions, pts: &[Vector3<f64>], z2: &[f64], cost: f64) -> f64 {
    let m = pts.len();
    match opts.pixel_sigma_px {
        Some(s) => {
            let k2 = pts
                .iter()
                .zip(z2)
                .map(|(x, z)| (x.z / z).powi(2))
                .sum::<f64>()
                / m as f64;
            s * (1.0 + k2).sqrt()
        }
        None if m > 2 => (cost / (2 * m - 3) as f64).sqrt(),
        None => 0.0,
    }
}

/// The displacement of the camera between two frames from pixel correspondences
/// `p0 ↔ p1` (intrinsics `k`), both attitudes (AHRS) and the terrain (see the module
/// docs for the method, its covariance and its failures).
pub fn measure_displacement_with_terrain(
    p0: &[Vector2<f64>],
    p1: &[Vector2<f64>],
    k: &Intrinsics,
    view: &TerrainView<'_>,
    attitude: &AttitudeInput,
    opts: &VoOptions,
) -> VResult<Displacement> {
    opts.validate()?;
    let (r_mc1, r_mc2) = ahrs_attitudes(attitude)?;
    if !view.camera_map.iter().all(|v| v.is_finite()) {
        return Err(VisionError::NonFinite {
            what: "camera position".into(),
            index: 0,
        });
    }
    let x0_all = k.calibrate_points(p0);
    let x1_all = k.calibrate_points(p1);
    let mask = inlier_mask(p0, p1, k, &x0_all, &x1_all, opts)?;
    let (x0, x1) = (inlier_subset(&x0_all, &mask), inlier_subset(&x1_all, &mask));
    let (pts, x1) = points_from_depths(view, &r_mc1, &x0, &x1);
    let m = pts.len();
    if m < 4 {
        return Err(VisionError::TooFewPoints { got: m, need: 4 });
    }
    let r = r_mc2.transpose() * r_mc1;
    let mi = k
        .inverse_jacobian()
        .try_inverse()
        .ok_or_else(|| VisionError::param("intrinsics", "singular pixel Jacobian"))?;
    let mtm = mi.transpose() * mi;
    let degenerate = || VisionError::Degenerate {
        why: "the translation's normal matrix is singular".into(),
    };
    let rotate = |r: &Matrix3<f64>| -> Vec<Vector3<f64>> { pts.iter().map(|x| r * x).collect() };
    let ys = rotate(&r);
    let (t, ata, z2) = solve_translation(&ys, &x1, &mtm).ok_or_else(degenerate)?;
    let d = pts.iter().map(|x| x.z).sum::<f64>() / m as f64;
    if t.norm() / d < opts.min_t_over_d {
        return Err(VisionError::NearPureRotation {
            t_over_d: t.norm() / d,
            min: opts.min_t_over_d,
        });
    }
    let cost = residual_cost(&ys, &x1, &z2, &t, &mi);
    let sigma = residual_sigma(opts, &pts, &z2, cost);
    let to_map = |r: &Matrix3<f64>, t: &Vector3<f64>| r_mc1 * (-(r.transpose() * t));
    let delta = to_map(&r, &t);
    let a = -(r_mc1 * r.transpose()); // ∂Δ/∂T
    let mut cov = solve_cov(&a, &ata, sigma, &(delta / d * opts.altimeter_sigma_m));
    // The AHRS's relative-rotation noise, by central differences of the weighted solve
    // at fixed depths.
    cov += rotation_noise_cov(opts.ahrs_sigma_deg, &r, |rq| {
        let (na, nb) = normal_equations(&rotate(rq), &x1, &z2, &mtm);
        na.cholesky().map(|c| to_map(rq, &c.solve(&nb)))
    });
    let n = r_mc1.transpose() * Vector3::new(0.0, 0.0, -1.0);
    let h = r + t / d * n.transpose();
    let h = h / singular_values3(&h)[1];
    Ok(Displacement {
        delta_map: delta,
        cov_map: 0.5 * (cov + cov.transpose()),
        r,
        t,
        n,
        d_m: d,
        r_map_from_cam2: r_mc2,
        n_inliers: m,
        rms_px: (cost / m as f64).sqrt(),
        h,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3x2;

    /// The normal equations as nalgebra forms them (what `normal_equations` writes out).
    fn normal_equations_nalgebra(
        ys: &[Vector3<f64>],
        x1: &[Vector2<f64>],
        z2: &[f64],
        mtm: &Matrix2<f64>,
    ) -> (Matrix3<f64>, Vector3<f64>) {
        let mut ata = Matrix3::zeros();
        let mut atb = Vector3::zeros();
        for ((y, b1), &z) in ys.iter().zip(x1).zip(z2) {
            let (u, v) = (b1.x, b1.y);
            let a = Matrix3x2::new(-1.0, 0.0, 0.0, -1.0, u, v);
            let b = Vector2::new(y.x - u * y.z, y.y - v * y.z);
            let amtm = a * mtm * (1.0 / (z * z));
            ata += amtm * a.transpose();
            atb += amtm * b;
        }
        (ata, atb)
    }

    #[test]
    fn written_out_normal_equations_equal_nalgebras_bit_for_bit() {
        let ys: Vec<Vector3<f64>> = (0..50)
            .map(|k| {
                let t = k as f64 * 0.37;
                Vector3::new(t.sin() * 300.0, t.cos() * 250.0 - 7.0, 2000.0 + 13.0 * t)
            })
            .collect();
        let x1: Vec<Vector2<f64>> = (0..50)
            .map(|k| Vector2::new((k as f64 * 0.11).sin() * 0.3, (k as f64 * 0.07).cos() * 0.2))
            .collect();
        let z2: Vec<f64> = ys.iter().map(|y| y.z + 3.5).collect();
        let mtm = Matrix2::new(1.3e6, 2.5e3, 2.5e3, 1.1e6);
        let (a, b) = normal_equations(&ys, &x1, &z2, &mtm);
        let (a2, b2) = normal_equations_nalgebra(&ys, &x1, &z2, &mtm);
        assert!(
            a.iter()
                .zip(a2.iter())
                .all(|(p, q)| p.to_bits() == q.to_bits()),
            "{a} {a2}"
        );
        assert!(
            b.iter()
                .zip(b2.iter())
                .all(|(p, q)| p.to_bits() == q.to_bits()),
            "{b} {b2}"
        );
    }

    #[test]
    fn newton_depth_meets_the_surface_and_agrees_with_the_fixed_point() {
        let dem = crate::terrain::synth::generate(
            crate::terrain::synth::Preset::Rough,
            3000.0,
            3000.0,
            30.0,
            3,
        )
        .unwrap();
        let (xa, xb, ya, yb) = dem.map_extent();
        let c = Vector3::new((xa + xb) / 2.0, (ya + yb) / 2.0, 2500.0);
        let s = DepthSolver::new(&dem, &c);
        for k in 0..40 {
            let t = k as f64 * 0.41;
            let r = Vector3::new(0.35 * t.cos(), 0.35 * t.sin(), -1.0);
            let start = (c.z - s.nadir_h) / -r.z;
            let n = s.newton(&r, start).expect("a converging ray");
            let f = s.fixed_point(&r, start).expect("a contracting ray");
            // The ray's point lies on the surface, and the fixed point (tolerance 1e-6
            // of the depth, linear convergence) is within a few tolerances of it.
            let h = s.height(c.x + n * r.x, c.y + n * r.y);
            assert!((c.z + n * r.z - h).abs() < 1e-6, "{k}: {n} {h}");
            assert!((n - f).abs() < 1e-5 * n, "{k}: newton {n}, fixed point {f}");
            assert_eq!(s.depth(&r), Some(n));
        }
        assert_eq!(s.depth(&Vector3::new(0.1, 0.0, 0.5)), None);
    }
}
