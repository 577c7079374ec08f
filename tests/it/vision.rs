//! Camera model, features, homography estimation and decomposition, visual odometry,
//! and `vtrn homography`.
//!
//! Synthetic cases follow the paper: 2 km above ground, 45° horizontal field of view,
//! 640 × 480 px, ~30 m baseline, 0.5 px pixel noise.

use crate::common::{self, vtrn};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vtrn::sim::vo_pair::{simulate_displacement, PairSimOptions};
use vtrn::terrain::Dem;
use vtrn::vision::camera::{Attitude, CameraPose, Intrinsics, PinholeCamera};
use vtrn::vision::dead_reckoning::VisualOdometry;
use vtrn::vision::decompose::{decompose, filter_visible, select_solution, HomographySolution};
use vtrn::vision::features::{FeatureField, World};
use vtrn::vision::homography::{
    dlt, estimate, estimate_calibrated, sampson_residual, sampson_residual_derivatives,
    sampson_residual_t_derivatives, sampson_sq, EstimateOptions, RansacOptions,
};
use vtrn::vision::odometry::{
    measure_displacement, measure_displacement_on_plane, AttitudeInput, GroundPlane, VoOptions,
};
use vtrn::vision::terrain_vo::{measure_displacement_with_terrain, TerrainView};
use vtrn::vision::VisionError;

// ---------------------------------------------------------------- fixtures

/// A DEM over [−6 km, 6 km]² with posts every 100 m (121 × 121) and heights `f(x, y)`.
fn dem_from(f: impl Fn(f64, f64) -> f64) -> Dem {
    common::analytic_dem(f, -6000.0, -6000.0, 12_000.0, 12_000.0, 100.0)
}

/// A sloped plane whose posts are exact in f32: `h = 700 + 0.05 x − 0.03 y`
/// (integers at the posts), so the bilinear DEM is exactly planar.
fn sloped_dem() -> Dem {
    dem_from(|x, y| 700.0 + 0.05 * x - 0.03 * y)
}

/// Level ground at 300 m.
fn level_dem() -> Dem {
    dem_from(|_, _| 300.0)
}

/// Rolling terrain: a few hundred metres of relief over kilometres.
fn rough_dem() -> Dem {
    use std::f64::consts::TAU;
    dem_from(|x, y| {
        400.0
            + 60.0 * (TAU * x / 2300.0).sin() * (TAU * y / 1700.0).cos()
            + 25.0 * (TAU * (x + 0.6 * y) / 700.0 + 1.0).sin()
            + 8.0 * (TAU * (y - 0.3 * x) / 260.0).cos()
    })
}

fn camera() -> PinholeCamera {
    PinholeCamera::paper()
}

/// A seeded pair of [`random_pair`] poses (30 m apart) over `dem`, what `world` shows
/// of it with `sigma_px` of pixel noise, and the exact AHRS attitudes of both frames.
fn observed_ahrs_pair(
    seed: u64,
    dem: &Dem,
    world: &World<'_>,
    sigma_px: f64,
) -> (
    CameraPose,
    CameraPose,
    vtrn::vision::features::ObservedPair,
    AttitudeInput,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (a, b) = random_pair(&mut rng, dem, 30.0);
    let obs = world
        .observe_pair(&camera(), &a, &b, sigma_px, &mut rng)
        .unwrap();
    let att = AttitudeInput::Ahrs {
        r_map_from_cam1: a.r_map_from_cam,
        r_map_from_cam2: b.r_map_from_cam,
    };
    (a, b, obs, att)
}

/// Two nadir-camera poses 2 km above the ground below the first: random horizontal
/// position (±1.5 km), heading, roll/pitch within ±3°, a `baseline_m` step in a random
/// horizontal direction with ±1 m of climb, and attitude changes within ±0.5°.
fn random_pair(rng: &mut ChaCha8Rng, dem: &Dem, baseline_m: f64) -> (CameraPose, CameraPose) {
    let x = rng.random_range(-1500.0..1500.0);
    let y = rng.random_range(-1500.0..1500.0);
    let z = dem.height_at(x, y) + 2000.0;
    let a1 = Attitude::from_degrees(
        rng.random_range(-3.0..3.0),
        rng.random_range(-3.0..3.0),
        rng.random_range(0.0..360.0),
    );
    let dir: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    let step = Vector3::new(
        baseline_m * dir.cos(),
        baseline_m * dir.sin(),
        rng.random_range(-1.0..1.0),
    );
    let a2 = Attitude {
        roll: a1.roll + rng.random_range(-0.5f64..0.5).to_radians(),
        pitch: a1.pitch + rng.random_range(-0.5f64..0.5).to_radians(),
        yaw: a1.yaw + rng.random_range(-0.5f64..0.5).to_radians(),
    };
    let p1 = Vector3::new(x, y, z);
    (
        CameraPose::nadir(p1, &a1),
        CameraPose::nadir(p1 + step, &a2),
    )
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Per-pair displacement errors (m) and the mean number of points, over `n` seeded
/// pairs.
struct PairStats {
    errors: Vec<f64>,
    nees: Vec<f64>,
    mean_points: f64,
}

fn pair_stats(dem: &Dem, density: f64, n: usize, opts: &PairSimOptions, seed: u64) -> PairStats {
    let cam = camera();
    let mut errors = Vec::with_capacity(n);
    let mut nees = Vec::with_capacity(n);
    let mut pts = 0usize;
    for k in 0..n as u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(1_000_003).wrapping_add(k));
        let world = World::new(dem, FeatureField::new(seed ^ k, density, 200.0).unwrap()).unwrap();
        let (a, b) = random_pair(&mut rng, dem, 30.0);
        let s = simulate_displacement(&world, &cam, &a, &b, opts, &mut rng).unwrap();
        let e = s.error();
        errors.push(e.norm());
        if let Some(ci) = s.displacement.cov_map.try_inverse() {
            nees.push((e.transpose() * ci * e)[0]);
        }
        pts += s.observed.p0.len();
    }
    PairStats {
        errors,
        nees,
        mean_points: pts as f64 / n as f64,
    }
}

// ---------------------------------------------------------------- camera

#[test]
fn intrinsics_matrix_inverse_and_round_trip() {
    let k = Intrinsics::new(800.0, 760.0, 321.5, 239.0, 88f64.to_radians()).unwrap();
    let a = k.matrix();
    assert!((a * k.inverse() - Matrix3::identity()).abs().max() < 1e-12);
    // Eq. 19: A12 = −a·cot φ, A22 = b / sin φ.
    assert!((a[(0, 1)] + 800.0 / 88f64.to_radians().tan()).abs() < 1e-12);
    assert!((a[(1, 1)] - 760.0 / 88f64.to_radians().sin()).abs() < 1e-12);
    let back = Intrinsics::from_matrix(&(a * 3.0)).unwrap();
    assert!((back.a - k.a).abs() < 1e-9 && (back.b - k.b).abs() < 1e-9);
    assert!((back.phi - k.phi).abs() < 1e-12);
    assert!(Intrinsics::new(-1.0, 1.0, 0.0, 0.0, 1.5).is_err());
    assert!(Intrinsics::new(1.0, 1.0, 0.0, 0.0, 0.0).is_err());

    let cam = PinholeCamera::paper();
    let f = 320.0 / 22.5f64.to_radians().tan();
    assert!(
        (cam.intrinsics.a - f).abs() < 1e-9,
        "a = {}",
        cam.intrinsics.a
    );
    assert_eq!((cam.intrinsics.u0, cam.intrinsics.v0), (320.0, 240.0));
    // The image's left/right edges are ±22.5° off the axis.
    let edge = cam.back_project(&Vector2::new(640.0, 240.0));
    assert!((edge.x.atan2(edge.z).to_degrees() - 22.5).abs() < 1e-9);
    // Project ∘ back-project = identity; behind the camera → None.
    let p = Vector2::new(12.25, 470.5);
    let x = cam.back_project(&p).into_inner() * 1234.0;
    assert!((cam.project(&x).unwrap() - p).norm() < 1e-9);
    assert!(cam.project(&Vector3::new(0.0, 0.0, -5.0)).is_none());
    assert!(cam.project(&Vector3::new(1.0, 1.0, 0.0)).is_none());
    assert!(cam.in_image(&p) && !cam.in_image(&Vector2::new(-0.1, 3.0)));
}

#[test]
fn nadir_mount_convention() {
    let cam = camera();
    let below = |pose: &CameraPose, dx: f64, dy: f64| -> Vector2<f64> {
        let g = pose.position + Vector3::new(dx, dy, -2000.0);
        cam.project(&pose.to_camera(&g)).unwrap()
    };
    // Level, heading north: R_map←cam = diag(1, −1, −1); north is up in the image.
    let north = CameraPose::nadir(Vector3::new(0.0, 0.0, 2000.0), &Attitude::default());
    assert!(
        (north.r_map_from_cam - Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)))
            .abs()
            .max()
            < 1e-15
    );
    let p = below(&north, 0.0, 100.0); // 100 m north = ahead
    assert!((p.x - 320.0).abs() < 1e-9 && p.y < 240.0, "{p}");
    let p = below(&north, 100.0, 0.0); // east = right
    assert!(p.x > 320.0 && (p.y - 240.0).abs() < 1e-9, "{p}");
    // Heading east: ahead (east) is up, south is right.
    let east = CameraPose::nadir(
        Vector3::new(0.0, 0.0, 2000.0),
        &Attitude::from_degrees(0.0, 0.0, 90.0),
    );
    let p = below(&east, 100.0, 0.0);
    assert!((p.x - 320.0).abs() < 1e-9 && p.y < 240.0, "{p}");
    let p = below(&east, 0.0, -100.0);
    assert!(p.x > 320.0 && (p.y - 240.0).abs() < 1e-9, "{p}");
    // Right wing down: the optical axis swings left, the nadir point moves right.
    let rolled = CameraPose::nadir(
        Vector3::new(0.0, 0.0, 2000.0),
        &Attitude::from_degrees(5.0, 0.0, 0.0),
    );
    let p = below(&rolled, 0.0, 0.0);
    assert!(p.x > 320.0 + 60.0 && (p.y - 240.0).abs() < 1e-6, "{p}");
    // Nose up: the axis swings forward, the nadir point moves down (backwards).
    let pitched = CameraPose::nadir(
        Vector3::new(0.0, 0.0, 2000.0),
        &Attitude::from_degrees(0.0, 5.0, 0.0),
    );
    let p = below(&pitched, 0.0, 0.0);
    assert!(p.y > 240.0 + 60.0 && (p.x - 320.0).abs() < 1e-6, "{p}");
    // Round trip of the attitude through the camera rotation.
    let att = Attitude::from_degrees(2.5, -4.0, 137.0);
    let back = Attitude::from_nadir_camera_to_map(&att.nadir_camera_to_map());
    assert!((back.roll - att.roll).abs() < 1e-12);
    assert!((back.pitch - att.pitch).abs() < 1e-12);
    assert!((back.yaw - att.yaw).abs() < 1e-12);
    // The relative motion convention: X2 = R X1 + T.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (a, b) = random_pair(&mut rng, &level_dem(), 30.0);
    let (r, t) = a.relative_to(&b);
    let xm = Vector3::new(10.0, -20.0, 300.0);
    assert!((b.to_camera(&xm) - (r * a.to_camera(&xm) + t)).norm() < 1e-9);
}

// ---------------------------------------------------------------- features

#[test]
fn features_are_lazy_deterministic_and_dense_as_asked() {
    let dem = rough_dem();
    let field = FeatureField::paper(42);
    let all = field
        .features_in(&dem, -1000.0, 1000.0, -800.0, 900.0)
        .unwrap();
    // The same points from two overlapping queries in another order.
    let mut parts = field.features_in(&dem, 0.0, 1000.0, -800.0, 900.0).unwrap();
    parts.extend(
        field
            .features_in(&dem, -1000.0, 0.0, -800.0, 900.0)
            .unwrap(),
    );
    parts.sort_by_key(|f| f.id);
    parts.dedup_by_key(|f| f.id);
    let mut all_sorted = all.clone();
    all_sorted.sort_by_key(|f| f.id);
    assert_eq!(parts, all_sorted);
    // On the surface, and a Poisson count near the density.
    for f in &all {
        assert!((dem.height_at(f.position.x, f.position.y) - f.position.z).abs() < 1e-9);
    }
    let expect = FeatureField::PAPER_DENSITY * 2000.0 * 1700.0;
    let got = all.len() as f64;
    assert!(
        (got - expect).abs() < 5.0 * expect.sqrt(),
        "{got} vs {expect}"
    );
    // Another seed, other points.
    let other = FeatureField::paper(43)
        .features_in(&dem, -1000.0, 1000.0, -800.0, 900.0)
        .unwrap();
    assert!(other.len() != all.len() || other[0].position != all[0].position);
    assert!(FeatureField::new(1, -1.0, 200.0).is_err());
    assert!(FeatureField::new(1, 1e-3, 0.0).is_err());
}

#[test]
fn visibility_in_both_frames() {
    let dem = rough_dem();
    let world = World::new(&dem, FeatureField::paper(7)).unwrap();
    let cam = camera();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (a, b) = random_pair(&mut rng, &dem, 30.0);
    let seen = world.visible(&cam, &a).unwrap();
    // ~1000 points at the paper's density.
    assert!(seen.len() > 700 && seen.len() < 1400, "{}", seen.len());
    for (f, p) in &seen {
        assert!(cam.in_image(p));
        assert!(a.to_camera(&f.position).z > 0.0);
    }
    // The footprint misses nothing: a denser brute-force check over a larger area.
    let big = world
        .features
        .features_in(&dem, -4000.0, 4000.0, -4000.0, 4000.0)
        .unwrap();
    let brute = big
        .iter()
        .filter(|f| {
            cam.project(&a.to_camera(&f.position))
                .is_some_and(|p| cam.in_image(&p))
        })
        .count();
    assert_eq!(brute, seen.len());
    // A pair: noise-free pixels are the projections, seen in both.
    let obs = world.observe_pair(&cam, &a, &b, 0.0, &mut rng).unwrap();
    assert!(obs.p0.len() > 600);
    for i in 0..obs.p0.len() {
        let q0 = cam.project(&a.to_camera(&obs.points[i])).unwrap();
        let q1 = cam.project(&b.to_camera(&obs.points[i])).unwrap();
        assert!((q0 - obs.p0[i]).norm() < 1e-9 && (q1 - obs.p1[i]).norm() < 1e-9);
        assert!(cam.in_image(&obs.p1[i]));
    }
    // Noise of σ px: the sample σ of the pixel errors.
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let noisy = world.observe_pair(&cam, &a, &b, 0.5, &mut rng).unwrap();
    let s2: f64 = (0..noisy.p0.len())
        .map(|i| (noisy.p0[i] - obs.p0[i]).norm_squared())
        .sum::<f64>()
        / (2.0 * noisy.p0.len() as f64);
    assert!((s2.sqrt() - 0.5).abs() < 0.05, "σ = {}", s2.sqrt());
}

// ---------------------------------------------------------------- OpenCV vectors

fn opencv() -> Option<serde_json::Value> {
    let p = common::data_file("opencv_test_vectors.json")?;
    Some(serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap())
}

fn m3(v: &serde_json::Value) -> Matrix3<f64> {
    let mut m = Matrix3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            m[(r, c)] = v[r][c].as_f64().unwrap();
        }
    }
    m
}

fn v3(v: &serde_json::Value) -> Vector3<f64> {
    Vector3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

fn pts(v: &serde_json::Value) -> Vec<Vector2<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| Vector2::new(p[0].as_f64().unwrap(), p[1].as_f64().unwrap()))
        .collect()
}

/// Index of the candidate equal to (R, t, n) within `tol` (max-abs), if any.
fn find_solution(
    sols: &[HomographySolution],
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    n: &Vector3<f64>,
    tol: f64,
) -> Option<usize> {
    sols.iter().position(|s| {
        (s.r - r).abs().max() < tol
            && (s.t_over_d - t).abs().max() < tol
            && (s.n - n).abs().max() < tol
    })
}

#[test]
fn opencv_decomposition_regression() {
    let Some(v) = opencv() else { return };
    let c = &v["decomp_regression"];
    let k = m3(&c["K"]);
    let g = m3(&c["H"]);
    let h = k.try_inverse().unwrap() * g * k;
    let sols = decompose(&h).unwrap();
    assert_eq!(sols.len(), 4);
    let expected = find_solution(
        &sols,
        &m3(&c["R_expected"]),
        &v3(&c["t_expected"]),
        &v3(&c["n_expected"]),
        1e-6,
    );
    assert!(
        expected.is_some(),
        "the regression solution is not among ours: {sols:?}"
    );
    // All four of OpenCV's candidates, each matched once.
    let mut seen = [false; 4];
    for s in c["cv2_solutions"].as_array().unwrap() {
        let i = find_solution(&sols, &m3(&s["R"]), &v3(&s["t"]), &v3(&s["n"]), 1e-6)
            .unwrap_or_else(|| panic!("OpenCV candidate {s} not found"));
        assert!(!seen[i]);
        seen[i] = true;
    }
    for s in &sols {
        assert!((s.r.determinant() - 1.0).abs() < 1e-12);
        assert!((s.r.transpose() * s.r - Matrix3::identity()).abs().max() < 1e-12);
        assert!((s.n.norm() - 1.0).abs() < 1e-12);
        // Each candidate reproduces H/σ₂.
        let hn = h / vtrn::vision::homography::singular_values3(&h)[1];
        assert!((s.r + s.t_over_d * s.n.transpose() - hn).abs().max() < 1e-12);
    }
}

#[test]
fn opencv_issue_4978_rotations_are_proper() {
    let Some(v) = opencv() else { return };
    let c = &v["issue_4978"];
    let h = m3(&c["H"]); // K = I
    let sols = decompose(&h).unwrap();
    assert_eq!(sols.len(), 4);
    for s in &sols {
        assert!(
            (s.r.determinant() - 1.0).abs() < 1e-9,
            "det R = {}",
            s.r.determinant()
        );
    }
    for s in c["cv2_solutions"].as_array().unwrap() {
        assert!(
            find_solution(&sols, &m3(&s["R"]), &v3(&s["t"]), &v3(&s["n"]), 1e-6).is_some(),
            "OpenCV candidate {s} not found in {sols:?}"
        );
    }
}

#[test]
fn opencv_visible_refpoints_filter() {
    let Some(v) = opencv() else { return };
    let c = &v["filter_test"];
    let rotations: Vec<Matrix3<f64>> = c["rotations_row_major"]
        .as_array()
        .unwrap()
        .iter()
        .map(m3)
        .collect();
    let normals: Vec<Vector3<f64>> = c["normals"].as_array().unwrap().iter().map(v3).collect();
    let prev = pts(&c["prev_rectified_points"]);
    let curr = pts(&c["curr_rectified_points"]);
    let mask: Vec<bool> = c["points_mask"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_u64().unwrap() != 0)
        .collect();
    assert_eq!(
        filter_visible(&rotations, &normals, &prev, &curr, Some(&mask)),
        vec![0, 2]
    );
    assert_eq!(
        filter_visible(&rotations, &normals, &prev, &curr, None),
        vec![0]
    );

    // Our own pipeline on the masked (inlier) points: the same two physical solutions
    // survive our decomposition (our order differs; matched by value).
    let (mut x0, mut x1) = (Vec::new(), Vec::new());
    for i in 0..prev.len() {
        if mask[i] {
            x0.push(prev[i]);
            x1.push(curr[i]);
        }
    }
    let est =
        estimate_calibrated(&x0, &x1, &Matrix2::identity(), &EstimateOptions::default()).unwrap();
    let sols = decompose(&est.h).unwrap();
    let rs: Vec<_> = sols.iter().map(|s| s.r).collect();
    let ns: Vec<_> = sols.iter().map(|s| s.n).collect();
    let ours = filter_visible(&rs, &ns, &x0, &x1, None);
    assert_eq!(ours.len(), 2, "{ours:?}");
    for (theirs, &k) in [0usize, 2].iter().zip(&ours) {
        let dr = (rs[k] - rotations[*theirs]).abs().max();
        let dn = (ns[k] - normals[*theirs]).abs().max();
        eprintln!(
            "filter_test: our candidate {k} ↔ OpenCV's {theirs}: |ΔR| = {dr:.2e}, |Δn| = {dn:.2e}"
        );
        assert!(dr < 1e-2 && dn < 2e-2, "ΔR {dr}, Δn {dn}");
    }
}

#[test]
fn opencv_ekcase_ransac_and_not_normalized_dlt() {
    let Some(v) = opencv() else { return };
    // EKcase: RANSAC with a 0.01 threshold finds ≥ 10 inliers with transfer error ≤ 0.01.
    let c = &v["EKcase"];
    let (p1, p2) = (pts(&c["pt1"]), pts(&c["pt2"]));
    let k = Intrinsics::new(1.0, 1.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2).unwrap();
    let opts = EstimateOptions {
        ransac: Some(RansacOptions {
            threshold_px: 0.01,
            ..RansacOptions::default()
        }),
        min_inliers: 4,
        ..EstimateOptions::default()
    };
    let est = estimate(&p1, &p2, &k, &opts).unwrap();
    let g = est.pixel_homography(&k);
    let mut worst: f64 = 0.0;
    for i in 0..p1.len() {
        if est.inliers[i] {
            let q = g * Vector3::new(p1[i].x, p1[i].y, 1.0);
            let e = (Vector2::new(q.x / q.z, q.y / q.z) - p2[i]).abs().max();
            worst = worst.max(e);
        }
    }
    eprintln!(
        "EKcase: {} inliers (OpenCV {}), worst transfer error {worst:.2e}",
        est.n_inliers, c["cv2_ninliers"]
    );
    assert!(est.n_inliers >= 10 && worst <= 0.01);
    let cv = m3(&c["cv2_H"]);
    assert!((g - cv).abs().max() < 1e-2 * cv.abs().max(), "{g} vs {cv}");

    // not_normalized: the exact homography of 5 points (its H₃₃ is 0).
    let c = &v["not_normalized"];
    // The reference is printed to 8 digits; the exact answer is ∝ [[4,0,4],[1,1,0],[−2,0,0]].
    let h = dlt(&pts(&c["p1"]), &pts(&c["p2"])).unwrap();
    let r = m3(&c["ref"]);
    let exact = Matrix3::new(4.0, 0.0, 4.0, 1.0, 1.0, 0.0, -2.0, 0.0, 0.0);
    let unit = |m: Matrix3<f64>| m / m.norm();
    let (h, r, exact) = (unit(h), unit(r), unit(exact));
    let h = if h.dot(&r) < 0.0 { -h } else { h };
    assert!((h - r).abs().max() < 1e-8, "{h} vs {r}");
    assert!((h - exact).abs().max() < 1e-12, "{h} vs {exact}");
}

// ---------------------------------------------------------------- accuracy

#[test]
fn noise_free_pairs_recover_t_exactly() {
    let cam = camera();
    for (name, dem) in [("sloped plane", sloped_dem()), ("level plane", level_dem())] {
        let world = World::new(&dem, FeatureField::new(5, 1e-4, 200.0).unwrap()).unwrap();
        let mut worst: f64 = 0.0;
        let mut worst_r: f64 = 0.0;
        for k in 0..25u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(100 + k);
            let (a, b) = random_pair(&mut rng, &dem, 30.0);
            let opts = PairSimOptions {
                sigma_px: 0.0,
                ..PairSimOptions::default()
            };
            let s = simulate_displacement(&world, &cam, &a, &b, &opts, &mut rng).unwrap();
            let (r_true, t_true) = a.relative_to(&b);
            worst = worst
                .max(s.error().norm())
                .max((s.displacement.t - t_true).norm());
            worst_r = worst_r.max((s.displacement.r - r_true).abs().max());
            assert!(
                (s.displacement.r_map_from_cam2 - b.r_map_from_cam)
                    .abs()
                    .max()
                    < 1e-9
            );
        }
        eprintln!("noise-free {name}: worst |ΔT| = {worst:.2e} m, worst |ΔR| = {worst_r:.2e}");
        assert!(worst < 1e-6, "{name}: {worst}");
        assert!(worst_r < 1e-9, "{name}: {worst_r}");
    }
    // AHRS mode on level ground is exact too.
    let dem = level_dem();
    let world = World::new(&dem, FeatureField::new(5, 1e-4, 200.0).unwrap()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (a, b) = random_pair(&mut rng, &dem, 30.0);
    let opts = PairSimOptions {
        sigma_px: 0.0,
        ahrs_sigma_deg: Some(0.0),
        ..PairSimOptions::default()
    };
    let s = simulate_displacement(&world, &cam, &a, &b, &opts, &mut rng).unwrap();
    eprintln!("noise-free AHRS: |ΔT| = {:.2e} m", s.error().norm());
    assert!(s.error().norm() < 1e-6);
}

#[test]
fn noisy_pairs_error_statistics() {
    let dem = level_dem();
    let n_pairs = 200;
    let chained = PairSimOptions::default();
    let ahrs = PairSimOptions {
        ahrs_sigma_deg: Some(0.0),
        ..PairSimOptions::default()
    };
    let d100 = 100.0 / 2.0e6; // ≈ 100 points in the ~2 km² footprint
    let d1000 = 1000.0 / 2.0e6;
    let mut s100 = pair_stats(&dem, d100, n_pairs, &chained, 1);
    let mut s1000 = pair_stats(&dem, d1000, n_pairs, &chained, 2);
    let mut a100 = pair_stats(&dem, d100, n_pairs, &ahrs, 3);
    let mut a1000 = pair_stats(&dem, d1000, n_pairs, &ahrs, 4);
    // A noisy AHRS (0.01° per axis per frame, known to the covariance) and a 5 m
    // altimeter.
    let noisy_ahrs = PairSimOptions {
        ahrs_sigma_deg: Some(0.01),
        altimeter_sigma_m: 5.0,
        vo: VoOptions {
            ahrs_sigma_deg: 0.01,
            altimeter_sigma_m: 5.0,
            ..VoOptions::default()
        },
        ..PairSimOptions::default()
    };
    let mut n100 = pair_stats(&dem, d100, n_pairs, &noisy_ahrs, 5);
    let m100 = median(&mut s100.errors);
    let m1000 = median(&mut s1000.errors);
    let am100 = median(&mut a100.errors);
    let am1000 = median(&mut a1000.errors);
    let nm100 = median(&mut n100.errors);
    let nees = |s: &PairStats| s.nees.iter().sum::<f64>() / s.nees.len() as f64;
    eprintln!(
        "0.5 px noise, {n_pairs} pairs, median |ΔT|: homography {m100:.2} m ({:.0} pts), \
         {m1000:.2} m ({:.0} pts), ratio {:.2}; exact AHRS {am100:.3} m / {am1000:.3} m; \
         AHRS 0.01° + altimeter 5 m {nm100:.3} m (100 pts); mean NEES (3 dof) \
         {:.2} / {:.2} / {:.2} / {:.2} / {:.2}",
        s100.mean_points,
        s1000.mean_points,
        m100 / m1000,
        nees(&s100),
        nees(&s1000),
        nees(&a100),
        nees(&a1000),
        nees(&n100),
    );
    assert!((80.0..125.0).contains(&s100.mean_points));
    assert!((800.0..1250.0).contains(&s1000.mean_points));
    assert!(
        (1.5..8.0).contains(&m100),
        "median {m100} m with ~100 points"
    );
    let ratio = m100 / m1000;
    assert!((2.0..5.0).contains(&ratio), "ratio {ratio}");
    assert!(am100 < 1.5 && am100 < 0.3 * m100, "AHRS {am100} m");
    assert!(am1000 < am100);
    assert!(nm100 > am100 && nm100 < 0.5 * m100, "noisy AHRS {nm100} m");
    // The covariance is consistent: mean NEES near 3.
    for s in [&s100, &s1000, &a100, &a1000, &n100] {
        let m = nees(s);
        assert!((1.5..5.0).contains(&m), "mean NEES {m}");
    }
}

#[test]
fn ransac_rejects_planted_outliers() {
    let dem = sloped_dem();
    let cam = camera();
    let world = World::new(&dem, FeatureField::new(21, 1e-4, 200.0).unwrap()).unwrap();
    for seed in 0..5u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(500 + seed);
        let (a, b) = random_pair(&mut rng, &dem, 30.0);
        let obs = world.observe_pair(&cam, &a, &b, 0.5, &mut rng).unwrap();
        let n = obs.p0.len();
        let mut p1 = obs.p1.clone();
        let mut truth = vec![true; n];
        for i in 0..n {
            if rng.random_range(0.0..1.0) < 0.2 {
                loop {
                    let q =
                        Vector2::new(rng.random_range(0.0..640.0), rng.random_range(0.0..480.0));
                    if (q - obs.p1[i]).norm() > 20.0 {
                        p1[i] = q;
                        break;
                    }
                }
                truth[i] = false;
            }
        }
        let n_out = truth.iter().filter(|t| !**t).count();
        let r1 = a.r_map_from_cam;
        let agl = a.position.z - dem.height_at(a.position.x, a.position.y);
        let att = AttitudeInput::Chained {
            r_map_from_cam1: r1,
        };
        let robust = VoOptions {
            estimate: EstimateOptions {
                ransac: Some(RansacOptions {
                    threshold_px: 3.0,
                    seed,
                    ..RansacOptions::default()
                }),
                ..EstimateOptions::default()
            },
            ..VoOptions::default()
        };
        let with = measure_displacement(&obs.p0, &p1, &cam.intrinsics, agl, &att, &robust).unwrap();
        let clean: Vec<usize> = (0..n).filter(|&i| truth[i]).collect();
        let c0: Vec<_> = clean.iter().map(|&i| obs.p0[i]).collect();
        let c1: Vec<_> = clean.iter().map(|&i| obs.p1[i]).collect();
        let without =
            measure_displacement(&c0, &c1, &cam.intrinsics, agl, &att, &VoOptions::default())
                .unwrap();
        let diff = (with.delta_map - without.delta_map).norm();
        eprintln!(
            "RANSAC: {n} points, {n_out} outliers, {} inliers, |ΔT| vs outlier-free {diff:.2e} m",
            with.n_inliers
        );
        assert_eq!(with.n_inliers, n - n_out);
        assert!(diff < 1e-6, "{diff}");
        // Without RANSAC the outliers ruin it.
        let naive = measure_displacement(
            &obs.p0,
            &p1,
            &cam.intrinsics,
            agl,
            &att,
            &VoOptions::default(),
        );
        if let Ok(d) = naive {
            assert!((d.delta_map - without.delta_map).norm() > 10.0);
        }
    }
}

// ---------------------------------------------------------------- degeneracies

#[test]
fn degenerate_inputs_are_typed_errors() {
    let k = camera().intrinsics;
    let o = EstimateOptions {
        min_inliers: 4,
        ..EstimateOptions::default()
    };
    let sq = |s: f64| -> Vec<Vector2<f64>> {
        vec![
            Vector2::new(100.0, 100.0),
            Vector2::new(500.0, 120.0),
            Vector2::new(480.0, 400.0),
            Vector2::new(90.0, 380.0),
            Vector2::new(300.0 + s, 250.0),
        ]
    };
    let p = sq(0.0);
    let q: Vec<_> = p.iter().map(|v| v + Vector2::new(3.0, -2.0)).collect();
    assert!(matches!(
        estimate(&p[..3], &q[..3], &k, &o),
        Err(VisionError::TooFewPoints { got: 3, need: 4 })
    ));
    assert!(matches!(
        estimate(&p, &q[..4], &k, &o),
        Err(VisionError::LengthMismatch { p0: 5, p1: 4 })
    ));
    let mut bad = q.clone();
    bad[2].y = f64::NAN;
    match estimate(&p, &bad, &k, &o) {
        Err(VisionError::NonFinite { what, index }) => {
            assert_eq!((what.as_str(), index), ("p1", 2))
        }
        other => panic!("{other:?}"),
    }
    let line: Vec<_> = (0..6)
        .map(|i| Vector2::new(50.0 + 80.0 * i as f64, 30.0 + 60.0 * i as f64))
        .collect();
    let line1: Vec<_> = line.iter().map(|v| v + Vector2::new(1.0, 1.0)).collect();
    assert!(matches!(
        estimate(&line, &line1, &k, &o),
        Err(VisionError::Collinear { frame: 0, .. })
    ));
    // Three of four collinear: no unique homography.
    let tri = vec![
        Vector2::new(100.0, 100.0),
        Vector2::new(200.0, 200.0),
        Vector2::new(300.0, 300.0),
        Vector2::new(400.0, 100.0),
    ];
    let tri1: Vec<_> = tri.iter().map(|v| v + Vector2::new(2.0, 0.0)).collect();
    assert!(matches!(
        estimate(&tri, &tri1, &k, &o),
        Err(VisionError::Degenerate { .. })
    ));
    // The same point repeated.
    let rep = vec![Vector2::new(10.0, 10.0); 6];
    assert!(matches!(
        estimate(&rep, &rep, &k, &o),
        Err(VisionError::Collinear { .. })
    ));

    // Near-pure rotation: the camera turns in place (decompose sees no baseline), and
    // a 0.5 m step at 2 km is below the default |T/d| floor of 1e-3.
    let dem = level_dem();
    let cam = camera();
    let world = World::new(&dem, FeatureField::new(3, 1e-4, 200.0).unwrap()).unwrap();
    let c = Vector3::new(0.0, 0.0, 2300.0);
    let a = CameraPose::nadir(c, &Attitude::from_degrees(1.0, 0.0, 10.0));
    let b = CameraPose::nadir(c, &Attitude::from_degrees(1.5, 0.3, 11.0));
    let opts = PairSimOptions {
        sigma_px: 0.0,
        ..PairSimOptions::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let e = simulate_displacement(&world, &cam, &a, &b, &opts, &mut rng).unwrap_err();
    assert!(matches!(e, VisionError::NearPureRotation { .. }), "{e:?}");
    let b2 = CameraPose::nadir(
        c + Vector3::new(0.5, 0.0, 0.0),
        &Attitude::from_degrees(1.0, 0.0, 10.0),
    );
    let e = simulate_displacement(&world, &cam, &a, &b2, &opts, &mut rng).unwrap_err();
    assert!(matches!(e, VisionError::NearPureRotation { .. }), "{e:?}");
    // The AHRS path reports it too.
    let ahrs = PairSimOptions {
        sigma_px: 0.0,
        ahrs_sigma_deg: Some(0.0),
        ..PairSimOptions::default()
    };
    let e = simulate_displacement(&world, &cam, &a, &b2, &ahrs, &mut rng).unwrap_err();
    assert!(matches!(e, VisionError::NearPureRotation { .. }), "{e:?}");
    // decompose itself on an exact rotation.
    let r = *nalgebra::Rotation3::from_euler_angles(0.01, 0.02, 0.3).matrix();
    assert!(matches!(
        decompose(&r),
        Err(VisionError::NearPureRotation { .. })
    ));
    assert!(matches!(
        decompose(&(r * f64::NAN)),
        Err(VisionError::NonFinite { .. })
    ));
    // Converts into the crate's error.
    let e: vtrn::Error = VisionError::TooFewPoints { got: 1, need: 4 }.into();
    assert!(e.to_string().contains("need at least 4"));
}

#[test]
fn selection_uses_positive_depth_and_the_normal_hint() {
    let dem = sloped_dem();
    let cam = camera();
    let world = World::new(&dem, FeatureField::new(8, 1e-4, 200.0).unwrap()).unwrap();
    let mut min_angle: f64 = 180.0;
    let mut single = 0;
    for k in 0..40u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(900 + k);
        let (a, b) = random_pair(&mut rng, &dem, 30.0);
        let obs = world.observe_pair(&cam, &a, &b, 0.5, &mut rng).unwrap();
        let est = estimate(
            &obs.p0,
            &obs.p1,
            &cam.intrinsics,
            &EstimateOptions::default(),
        )
        .unwrap();
        let sols = decompose(&est.h).unwrap();
        let kinv = cam.intrinsics.inverse();
        let cal = |p: &Vector2<f64>| {
            let x = kinv * Vector3::new(p.x, p.y, 1.0);
            Vector2::new(x.x, x.y)
        };
        let x0: Vec<_> = obs.p0.iter().map(cal).collect();
        let x1: Vec<_> = obs.p1.iter().map(cal).collect();
        let rs: Vec<_> = sols.iter().map(|s| s.r).collect();
        let ns: Vec<_> = sols.iter().map(|s| s.n).collect();
        let vis = filter_visible(&rs, &ns, &x0, &x1, None);
        assert!(!vis.is_empty() && vis.len() <= 2, "{vis:?}");
        if vis.len() == 1 {
            single += 1;
        }
        let hint = a.down_in_camera();
        let sel = select_solution(&sols, &x0, &x1, Some(&hint)).unwrap();
        assert!(vis.contains(&sel));
        // The true plane normal in camera 1: the sloped plane's downward normal.
        let n_map = Vector3::new(0.05, -0.03, -1.0).normalize();
        let n_true = a.r_map_from_cam.transpose() * n_map;
        // Within a few degrees (0.5 px noise, ~200 points).
        assert!(
            sols[sel].n.dot(&n_true) > 0.99,
            "{}",
            sols[sel].n.dot(&n_true)
        );
        // The other candidate whose normal faces the camera's side: far from the ground
        // normal, so the hint alone would pick correctly too.
        for (o, s) in sols.iter().enumerate() {
            if o != sel && s.n.dot(&hint) > 0.0 {
                min_angle = min_angle.min(s.n.dot(&hint).clamp(-1.0, 1.0).acos().to_degrees());
            }
        }
    }
    eprintln!(
        "selection: positive depth alone left one candidate in {single} of 40 pairs; \
         the wrong candidate's normal is ≥ {min_angle:.1}° from the vertical"
    );
    assert!(min_angle > 30.0);
    assert!(single >= 30);
}

// ---------------------------------------------------------------- dead reckoning

/// Gently rolling terrain: ±20 m of relief.
fn gentle_dem() -> Dem {
    dem_from(|x, y| {
        400.0 + 15.0 * (x / 900.0).sin() * (y / 700.0).cos() + 5.0 * ((x + y) / 250.0).sin()
    })
}

/// Dead reckoning over `dem`: 100 frames at 30 m/s and 1 Hz, south to north at 2300 m
/// (x = −1200 m + 400 m · (seed mod 7)),
/// attitude wandering by ±1°. Returns the horizontal errors after each frame (chained
/// attitude), the final horizontal error with an exact AHRS, and the predicted 1σ
/// (sum of the step covariances).
fn dead_reckon(dem: &Dem, seed: u64) -> (Vec<f64>, f64, f64) {
    let cam = camera();
    let frames = 100;
    let world = World::new(dem, FeatureField::paper(1000 + seed)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(77 + seed);
    // Each seed flies its own track, 400 m apart.
    let x0 = -1200.0 + 400.0 * (seed % 7) as f64;
    let poses: Vec<CameraPose> = (0..=frames)
        .map(|k| {
            let att = Attitude::from_degrees(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            CameraPose::nadir(Vector3::new(x0, -1500.0 + 30.0 * k as f64, 2300.0), &att)
        })
        .collect();
    let mut vo = VisualOdometry::new(
        poses[0].position,
        poses[0].r_map_from_cam,
        VoOptions::default(),
    );
    let mut vo_ahrs = vo.clone();
    let mut errs = Vec::with_capacity(frames);
    for k in 0..frames {
        let (a, b) = (&poses[k], &poses[k + 1]);
        let obs = world.observe_pair(&cam, a, b, 0.5, &mut rng).unwrap();
        let agl = a.position.z - dem.height_at(a.position.x, a.position.y);
        vo.step(&obs.p0, &obs.p1, &cam.intrinsics, agl, None)
            .unwrap();
        vo_ahrs
            .step(
                &obs.p0,
                &obs.p1,
                &cam.intrinsics,
                agl,
                Some((a.r_map_from_cam, b.r_map_from_cam)),
            )
            .unwrap();
        errs.push((vo.position - b.position).xy().norm());
    }
    let ahrs = (vo_ahrs.position - poses[frames].position).xy().norm();
    let sigma = (vo.cov_map[(0, 0)] + vo.cov_map[(1, 1)]).sqrt();
    (errs, ahrs, sigma)
}

#[test]
fn vision_only_dead_reckoning_drifts() {
    let seeds = 6u64;
    let bumpy = dem_from(|x, y| {
        400.0 + 6.0 * (x / 60.0).sin() * (y / 80.0).cos() + 4.0 * ((x - y) / 50.0).sin()
    });
    let mut mean_at10 = Vec::new();
    for (name, dem) in [
        ("bumpy (±10 m, ~350 m wavelength)", &bumpy),
        ("gentle (±20 m, ~5 km wavelength)", &gentle_dem()),
        ("rolling (±90 m)", &rough_dem()),
    ] {
        let (mut at10, mut at50, mut at100, mut ahrs100) = (0.0, 0.0, 0.0, 0.0);
        for seed in 0..seeds {
            let (errs, ahrs, sigma) = dead_reckon(dem, seed);
            eprintln!(
                "dead reckoning, {name}, seed {seed}: horizontal error after 10 frames {:.1} m, 50: {:.1} m, \
                 100: {:.1} m (predicted 1σ {sigma:.1} m); with an exact AHRS {ahrs:.1} m",
                errs[9], errs[49], errs[99]
            );
            at10 += errs[9] / seeds as f64;
            at50 += errs[49] / seeds as f64;
            at100 += errs[99] / seeds as f64;
            ahrs100 += ahrs / seeds as f64;
        }
        eprintln!(
            "dead reckoning, {name}, mean over {seeds} seeds: 10 frames {at10:.1} m, 50: {at50:.1} m, \
             100: {at100:.1} m; exact AHRS, 100 frames: {ahrs100:.1} m"
        );
        if mean_at10.is_empty() {
            // Unbounded drift: the error grows with the distance flown.
            assert!(at100 > 1.5 * at10, "{at10} → {at50} → {at100}");
            assert!(ahrs100 < 0.5 * at100);
        }
        mean_at10.push(at10);
    }
    // Over rougher terrain the plane model's error dominates (metres per frame,
    // correlated along the track, so it need not grow monotonically).
    assert!(mean_at10[2] > 2.0 * mean_at10[0], "{mean_at10:?}");
}

#[test]
fn sampson_distance_is_in_pixels() {
    // A pure 3 px shift in frame 1: under the identity homography the Sampson distance
    // of each point is 3/√2 px (the error is shared between the two images).
    let k = camera().intrinsics;
    let p0 = [Vector2::new(100.0, 50.0), Vector2::new(400.0, 300.0)];
    let x0: Vec<_> = p0
        .iter()
        .map(|p| {
            let x = k.to_calibrated(p);
            Vector2::new(x.x, x.y)
        })
        .collect();
    let x1: Vec<_> = p0
        .iter()
        .map(|p| {
            let x = k.to_calibrated(&(p + Vector2::new(3.0, 0.0)));
            Vector2::new(x.x, x.y)
        })
        .collect();
    for e2 in sampson_sq(&Matrix3::identity(), &x0, &x1, &k.inverse_jacobian()) {
        assert!(
            (e2.sqrt() - 3.0 / 2f64.sqrt()).abs() < 1e-9,
            "{}",
            e2.sqrt()
        );
    }
}

#[test]
fn sampson_derivatives_match_central_differences() {
    // The analytic derivatives that the homography refinement and the AHRS T/d solve
    // use, against central differences (step 1e-6, truncation error ~1e-12 relative)
    // on random homographies near a 2 km nadir pair, in random directions; the value
    // must be the residual itself, bit for bit.
    let k = camera().intrinsics;
    let jp = k.inverse_jacobian();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut worst = 0.0f64;
    for _ in 0..200 {
        let mut h = Matrix3::identity();
        h.iter_mut()
            .for_each(|v| *v += 0.02 * (rng.random::<f64>() - 0.5));
        let a = Vector2::new(
            0.4 * (rng.random::<f64>() - 0.5),
            0.3 * (rng.random::<f64>() - 0.5),
        );
        let b = a + Vector2::new(0.01 * rng.random::<f64>(), 0.01 * rng.random::<f64>());
        let dirs: [Matrix3<f64>; 4] =
            std::array::from_fn(|_| Matrix3::from_fn(|_, _| rng.random::<f64>() - 0.5));
        let (r, dr) = sampson_residual_derivatives(&h, &dirs, &a, &b, &jp);
        assert_eq!(r, sampson_residual(&h, &a, &b, &jp));
        for (d, g) in dirs.iter().zip(&dr) {
            let eps = 1e-6;
            let rp = sampson_residual(&(h + d * eps), &a, &b, &jp);
            let rm = sampson_residual(&(h - d * eps), &a, &b, &jp);
            for c in 0..2 {
                let num = (rp[c] - rm[c]) / (2.0 * eps);
                let scale = num.abs().max(1.0);
                worst = worst.max((g[c] - num).abs() / scale);
            }
        }
    }
    assert!(worst < 1e-6, "worst relative error {worst:e}");
    // The closed form for H = R + t nᵀ equals the general one along e_q nᵀ.
    for _ in 0..200 {
        let r =
            nalgebra::Rotation3::new(Vector3::from_fn(|_, _| 0.05 * (rng.random::<f64>() - 0.5)));
        let n =
            Vector3::new(0.1 * rng.random::<f64>(), -0.1 * rng.random::<f64>(), 1.0).normalize();
        let t = Vector3::from_fn(|_, _| 0.02 * (rng.random::<f64>() - 0.5));
        let h = r.matrix() + t * n.transpose();
        let a = Vector2::new(
            0.4 * (rng.random::<f64>() - 0.5),
            0.3 * (rng.random::<f64>() - 0.5),
        );
        let b = a + Vector2::new(0.01 * rng.random::<f64>(), 0.01 * rng.random::<f64>());
        let dirs: [Matrix3<f64>; 3] = std::array::from_fn(|q| Vector3::ith(q, 1.0) * n.transpose());
        let (r0, general) = sampson_residual_derivatives(&h, &dirs, &a, &b, &jp);
        let (r1, closed) = sampson_residual_t_derivatives(&h, &n, &a, &b, &jp);
        assert_eq!(r0, r1);
        for (g, c) in general.iter().zip(&closed) {
            for k in 0..2 {
                assert!(
                    (g[k] - c[k]).abs() <= 1e-9 * g[k].abs().max(1.0),
                    "{g:?} vs {c:?}"
                );
            }
        }
    }
    // A degenerate correspondence (J Jᵀ singular: H = 0) gives the large residual and
    // zero derivatives, never NaN.
    let (r, dr) = sampson_residual_derivatives(
        &Matrix3::zeros(),
        &[Matrix3::identity()],
        &Vector2::new(0.1, 0.1),
        &Vector2::new(0.1, 0.1),
        &jp,
    );
    assert!(r.iter().all(|v| v.is_finite() && *v > 1e3), "{r:?}");
    assert_eq!(dr, [[0.0, 0.0]]);
}

// ---------------------------------------------------------------- CLI

fn pair_json(seed: u64, n_outliers: usize) -> (serde_json::Value, Vector3<f64>) {
    let dem = level_dem();
    let cam = camera();
    let world = World::new(&dem, FeatureField::new(seed, 5e-5, 200.0).unwrap()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (a, b) = random_pair(&mut rng, &dem, 30.0);
    let obs = world.observe_pair(&cam, &a, &b, 0.0, &mut rng).unwrap();
    let mut p1 = obs.p1.clone();
    for q in p1.iter_mut().take(n_outliers) {
        *q += Vector2::new(40.0, -35.0);
    }
    let (_, t) = a.relative_to(&b);
    let d = a.position.z - 300.0;
    let k = cam.intrinsics.matrix();
    let mut v = serde_json::json!({
        "K": [[k[(0,0)], k[(0,1)], k[(0,2)]], [k[(1,0)], k[(1,1)], k[(1,2)]], [0.0, 0.0, 1.0]],
        "d": d, // the level plane's distance along its normal = the height above it
        "normal_hint": [a.down_in_camera().x, a.down_in_camera().y, a.down_in_camera().z],
        "p0": obs.p0.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>(),
        "p1": p1.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>(),
    });
    if n_outliers > 0 {
        v["ransac_threshold_px"] = serde_json::json!(1.0);
    }
    (v, t)
}

/// Runs `vtrn homography --input <input> --out <out>`.
fn vtrn_homography(input: &std::path::Path, out: &std::path::Path) -> std::process::Output {
    vtrn(&[
        "homography",
        "--input",
        common::s(input),
        "--out",
        common::s(out),
    ])
}

/// Writes `json` to `input`, runs `vtrn homography` on it into `out`, asserts success
/// and returns the JSON it wrote.
fn homography_cli(
    input: &std::path::Path,
    out: &std::path::Path,
    json: &serde_json::Value,
) -> serde_json::Value {
    std::fs::write(input, json.to_string()).unwrap();
    let o = vtrn_homography(input, out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
}

#[test]
fn cli_homography_round_trip() {
    let dir = common::scratch("vision_cli_round_trip");
    // One object → one object.
    let (single, t_true) = pair_json(1, 0);
    let input = dir.join("one.json");
    let out = dir.join("one_out.json");
    let r = homography_cli(&input, &out, &single);
    assert!(r.is_object());
    let sel = r["selected"].as_u64().unwrap() as usize;
    let sols = r["solutions"].as_array().unwrap();
    assert!((2..=4).contains(&sols.len()) && sel < sols.len());
    let t = v3(&r["T"]);
    assert!((t - t_true).norm() < 1e-6, "{t} vs {t_true}");
    assert_eq!(
        r["inliers"].as_u64().unwrap() as usize,
        single["p0"].as_array().unwrap().len()
    );
    let h = m3(&r["H"]);
    assert!((vtrn::vision::homography::singular_values3(&h)[1] - 1.0).abs() < 1e-12);
    // An array (one item with outliers and RANSAC) → an array.
    let (a, ta) = pair_json(2, 0);
    let (b, tb) = pair_json(3, 10);
    let input = dir.join("many.json");
    let out = dir.join("many_out.json");
    let r = homography_cli(&input, &out, &serde_json::json!([a, b]));
    let items = r.as_array().unwrap();
    assert_eq!(items.len(), 2);
    assert!((v3(&items[0]["T"]) - ta).norm() < 1e-6);
    assert!(
        (v3(&items[1]["T"]) - tb).norm() < 1e-6,
        "{} vs {tb}",
        items[1]["T"]
    );
    assert_eq!(
        items[1]["inliers"].as_u64().unwrap() as usize,
        b["p0"].as_array().unwrap().len() - 10
    );
    // --help explains the format.
    let o = vtrn(&["homography", "--help"]);
    let help = String::from_utf8_lossy(&o.stdout);
    assert!(
        help.contains("normal_hint")
            && help.contains("t_over_d")
            && help.contains("ransac_threshold_px")
    );
}

#[test]
fn cli_homography_bad_input_names_item_and_field() {
    let dir = common::scratch("vision_cli_bad_input");
    let (good, _) = pair_json(4, 0);
    let cases: Vec<(&str, serde_json::Value, &str)> = vec![
        (
            "missing d",
            {
                let mut v = good.clone();
                v.as_object_mut().unwrap().remove("d");
                v
            },
            "item 1, field `d`",
        ),
        (
            "3 points",
            {
                let mut v = good.clone();
                v["p0"] = serde_json::json!(v["p0"].as_array().unwrap()[..3]);
                v["p1"] = serde_json::json!(v["p1"].as_array().unwrap()[..3]);
                v
            },
            "item 1, field `p0`",
        ),
        (
            "NaN as string",
            {
                let mut v = good.clone();
                v["p1"][2][0] = serde_json::json!("NaN");
                v
            },
            "item 1, field `p1`",
        ),
        (
            "length mismatch",
            {
                let mut v = good.clone();
                v["p1"].as_array_mut().unwrap().pop();
                v
            },
            "item 1, field `p1`",
        ),
        (
            "K not 3×3",
            {
                let mut v = good.clone();
                v["K"] = serde_json::json!([[1, 0], [0, 1]]);
                v
            },
            "item 1, field `K`",
        ),
        (
            "collinear",
            {
                let mut v = good.clone();
                let line: Vec<[f64; 2]> =
                    (0..8).map(|i| [10.0 * i as f64, 5.0 * i as f64]).collect();
                v["p0"] = serde_json::json!(line);
                v["p1"] = serde_json::json!(line);
                v
            },
            "item 1",
        ),
    ];
    for (name, bad, expect) in cases {
        let input = dir.join("bad.json");
        let out = dir.join("never.json");
        std::fs::write(&input, serde_json::json!([good, bad]).to_string()).unwrap();
        let o = vtrn_homography(&input, &out);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{name}: succeeded");
        assert!(err.contains(expect), "{name}: {err}");
        assert!(!out.exists(), "{name}: output written");
    }
    // Not JSON at all.
    let input = dir.join("garbage.json");
    std::fs::write(&input, "{ nope").unwrap();
    let out = dir.join("never.json");
    let o = vtrn_homography(&input, &out);
    assert!(!o.status.success() && !out.exists());
}

/// The VO's relief bias: with an AHRS the VO solves `T/d` against a known
/// plane. On tilted ground the level plane below the vertical range is wrong by the
/// tilt (each step too long by 1/cos and bent off its direction); the ground plane that
/// `sim::flight::footprint_plane` fits to the DEM over the footprint recovers `T`
/// exactly on planar ground, and matches the plane's true normal and distance.
#[test]
fn a_known_ground_plane_removes_the_tilt_bias() {
    let dem = sloped_dem(); // h = 700 + 0.05 x − 0.03 y: a 3.3° tilt
    let cam = camera();
    let world = World::new(&dem, FeatureField::new(5, 1e-4, 200.0).unwrap()).unwrap();
    let g: Vector3<f64> = Vector3::new(0.05, -0.03, -1.0);
    let normal = g / g.norm();
    let (tan_h, tan_v) = (
        0.5 * 640.0 / cam.intrinsics.a,
        0.5 * 480.0 / cam.intrinsics.b,
    );
    let (mut worst_level, mut worst_plane): (f64, f64) = (0.0, 0.0);
    for k in 0..10u64 {
        let (a, b, obs, att) = observed_ahrs_pair(300 + k, &dem, &world, 0.0);
        let truth = b.position - a.position;
        let (x, y, z) = (a.position.x, a.position.y, a.position.z);
        let agl = z - dem.height_at(x, y);
        let opts = VoOptions::default();
        let level =
            measure_displacement(&obs.p0, &obs.p1, &cam.intrinsics, agl, &att, &opts).unwrap();
        // The footprint's heading does not matter on a plane.
        let fitted: GroundPlane =
            vtrn::sim::flight::footprint_plane(&dem, [x, y], z, 0.3, tan_h, tan_v)
                .expect("a plane over the footprint");
        assert!(
            (fitted.normal_map - normal).norm() < 1e-6,
            "{:?}",
            fitted.normal_map
        );
        let exact_d = agl * normal.z.abs(); // the vertical range times cos(tilt)
        assert!(
            (fitted.distance_m - exact_d).abs() < 1e-6 * exact_d,
            "{} vs {exact_d}",
            fitted.distance_m
        );
        let on_plane =
            measure_displacement_on_plane(&obs.p0, &obs.p1, &cam.intrinsics, &fitted, &att, &opts)
                .unwrap();
        worst_level = worst_level.max((level.delta_map - truth).norm());
        worst_plane = worst_plane.max((on_plane.delta_map - truth).norm());
    }
    eprintln!(
        "tilted plane, AHRS: worst |ΔT| level {worst_level:.3} m, known plane {worst_plane:.2e} m"
    );
    assert!(worst_plane < 1e-6, "{worst_plane}");
    assert!(
        worst_level > 0.01,
        "the level model should err on tilted ground: {worst_level}"
    );
    // A plane that is not a plane is refused, naming it.
    let bad = GroundPlane {
        normal_map: Vector3::new(1.0, 0.0, 0.0),
        distance_m: 2000.0,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (a, b) = random_pair(&mut rng, &dem, 30.0);
    let obs = world.observe_pair(&cam, &a, &b, 0.0, &mut rng).unwrap();
    let att = AttitudeInput::Ahrs {
        r_map_from_cam1: a.r_map_from_cam,
        r_map_from_cam2: b.r_map_from_cam,
    };
    let e = measure_displacement_on_plane(
        &obs.p0,
        &obs.p1,
        &cam.intrinsics,
        &bad,
        &att,
        &VoOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("ground plane"), "{e}");
}

#[test]
fn terrain_depths_remove_the_parallax_bias_over_relief() {
    // Over rough relief the footprint plane leaves a parallax bias in T; with each
    // feature's depth from the DEM (the true position given) the noise-free
    // translation is exact.
    let dem = rough_dem();
    let cam = camera();
    let world = World::new(&dem, FeatureField::new(9, 2e-4, 200.0).unwrap()).unwrap();
    let (tan_h, tan_v) = (
        0.5 * 640.0 / cam.intrinsics.a,
        0.5 * 480.0 / cam.intrinsics.b,
    );
    let opts = VoOptions::default();
    let (mut worst_plane, mut worst_depth): (f64, f64) = (0.0, 0.0);
    for k in 0..10u64 {
        let (a, b, obs, att) = observed_ahrs_pair(700 + k, &dem, &world, 0.0);
        let truth = b.position - a.position;
        let (x, y, z) = (a.position.x, a.position.y, a.position.z);
        let plane = vtrn::sim::flight::footprint_plane(&dem, [x, y], z, 0.3, tan_h, tan_v)
            .expect("a plane over the footprint");
        let on_plane =
            measure_displacement_on_plane(&obs.p0, &obs.p1, &cam.intrinsics, &plane, &att, &opts)
                .unwrap();
        let view = TerrainView {
            dem: &dem,
            camera_map: a.position,
        };
        let depth = measure_displacement_with_terrain(
            &obs.p0,
            &obs.p1,
            &cam.intrinsics,
            &view,
            &att,
            &opts,
        )
        .unwrap();
        assert!(depth.n_inliers >= obs.p0.len() * 9 / 10);
        worst_plane = worst_plane.max((on_plane.delta_map - truth).norm());
        worst_depth = worst_depth.max((depth.delta_map - truth).norm());
    }
    eprintln!(
        "rough relief, AHRS: worst |ΔT| plane {worst_plane:.3} m, depths {worst_depth:.2e} m"
    );
    // The depths converge to 1e-6 relative (2 mm at 2 km), which bounds the error.
    assert!(worst_depth < 1e-3, "{worst_depth}");
    assert!(
        worst_plane > 0.05,
        "the plane should err over relief: {worst_plane}"
    );

    // With 0.5 px of pixel noise the reported covariance matches the error (the AHRS
    // term off): the mean squared error over 200 pairs, per axis, within 25 % of the
    // mean reported variance.
    let (mut se, mut var) = (0.0, 0.0);
    for k in 0..200u64 {
        let (a, b, obs, att) = observed_ahrs_pair(2000 + k, &dem, &world, 0.5);
        let view = TerrainView {
            dem: &dem,
            camera_map: a.position,
        };
        let noisy = VoOptions {
            pixel_sigma_px: Some(0.5),
            ..VoOptions::default()
        };
        let d = measure_displacement_with_terrain(
            &obs.p0,
            &obs.p1,
            &cam.intrinsics,
            &view,
            &att,
            &noisy,
        )
        .unwrap();
        let e = d.delta_map - (b.position - a.position);
        se += e.x * e.x + e.y * e.y;
        var += d.cov_map[(0, 0)] + d.cov_map[(1, 1)];
    }
    let ratio = se / var;
    eprintln!("terrain VO: mean squared error / reported variance = {ratio:.3}");
    assert!((0.75..1.25).contains(&ratio), "{ratio}");

    // Bad input: a chained attitude and a non-finite position are errors that say why.
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (a, b) = random_pair(&mut rng, &dem, 30.0);
    let obs = world.observe_pair(&cam, &a, &b, 0.0, &mut rng).unwrap();
    let view = TerrainView {
        dem: &dem,
        camera_map: a.position,
    };
    let chained = AttitudeInput::Chained {
        r_map_from_cam1: a.r_map_from_cam,
    };
    let e = measure_displacement_with_terrain(
        &obs.p0,
        &obs.p1,
        &cam.intrinsics,
        &view,
        &chained,
        &opts,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("attitude"), "{e}");
    let att = AttitudeInput::Ahrs {
        r_map_from_cam1: a.r_map_from_cam,
        r_map_from_cam2: b.r_map_from_cam,
    };
    let nowhere = TerrainView {
        dem: &dem,
        camera_map: Vector3::new(f64::NAN, 0.0, 2000.0),
    };
    let e =
        measure_displacement_with_terrain(&obs.p0, &obs.p1, &cam.intrinsics, &nowhere, &att, &opts)
            .unwrap_err()
            .to_string();
    assert!(e.contains("camera position"), "{e}");
    // Far off the DEM no ray finds a height: too few points, not a wrong answer.
    let off = TerrainView {
        dem: &dem,
        camera_map: Vector3::new(1e6, 1e6, 2000.0),
    };
    assert!(matches!(
        measure_displacement_with_terrain(&obs.p0, &obs.p1, &cam.intrinsics, &off, &att, &opts),
        Err(VisionError::TooFewPoints { .. })
    ));
}
