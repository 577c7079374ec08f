//! Absurd values in configs, logs and homography inputs are refused naming the key and
//! its range; decompositions return rotations.

use crate::common;
use nalgebra::{Matrix3, Rotation3, Vector3};
use vtrn::cli::homography;
use vtrn::pmf::config::FilterFile;
use vtrn::vision::decompose::decompose;

/// A filter file with `grid` and `prior` lines.
fn filter_file(name: &str, grid: &str, prior: &str) -> std::path::PathBuf {
    let dir = common::scratch(name);
    let p = dir.join("filter.toml");
    std::fs::write(
        &p,
        format!("[grid]\n{grid}\n[prior]\nx = 0\ny = 0\n{prior}\n"),
    )
    .unwrap();
    p
}

#[test]
fn max_cells_beyond_what_a_backend_holds_is_refused() {
    let p = filter_file("hostile_max_cells", "max_cells = 268435456", "");
    let e = FilterFile::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("grid.max_cells") && e.contains("16777216"),
        "{e}"
    );
    let p = filter_file("hostile_max_cells_ok", "max_cells = 16777216", "");
    assert!(FilterFile::load(&p).is_ok());
}

#[test]
fn tiny_prior_sigma_is_refused() {
    let p = filter_file("hostile_sigma", "", "sigma_x = 1e-300");
    let e = FilterFile::load(&p).unwrap_err().to_string();
    assert!(e.contains("sigma_x") && e.contains("0.001"), "{e}");
}

#[test]
fn huge_odometry_is_refused() {
    let log = b"t,dx,dy,alt,agl\n0,0,0,2000,1500\n1,1e300,0,2000,1500\n";
    let e = vtrn::sensor_log::parse(log, std::path::Path::new("log.csv"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("`dx`") && e.contains("1e5"), "{e}");
}

/// One homography item, with `extra` JSON members appended.
fn item(scale_px: f64, extra: &str) -> String {
    let pts = |o: f64| {
        (0..6)
            .map(|k| {
                let (u, v) = (100.0 + 37.0 * k as f64, 80.0 + 23.0 * (k * k % 7) as f64);
                format!("[{}, {}]", (u + o) * scale_px, v * scale_px)
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    format!(
        r#"{{"K": [[800, 0, 320], [0, 800, 240], [0, 0, 1]], "d": 1000, "p0": [{}], "p1": [{}]{extra}}}"#,
        pts(0.0),
        pts(5.0)
    )
}

#[test]
fn homography_unknown_keys_and_absurd_pixels_are_refused() {
    let path = std::path::Path::new("pairs.json");
    let (json, n) = homography::compute(path, &item(1.0, ""), 0).unwrap();
    assert_eq!(n, 1);
    assert!(json.contains("\"R\""));
    let e = homography::compute(path, &item(1.0, r#", "ransac_treshold_px": 2"#), 0)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("ransac_treshold_px")
            && e.contains("known keys")
            && e.contains("ransac_threshold_px"),
        "{e}"
    );
    // A key with a line break (found by the fuzz harness): still one line.
    let e = homography::compute(path, &item(1.0, r#", "nor\nmal": 1"#), 0)
        .unwrap_err()
        .to_string();
    assert!(!e.contains('\n') && e.contains("nor\\nmal"), "{e}");
    let e = homography::compute(path, &item(1e15, ""), 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("p0") && e.contains("1000000"), "{e}");
    let e = homography::compute(
        path,
        &item(1.0, "").replace("\"d\": 1000", "\"d\": 1e300"),
        0,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("`d`") || e.contains("d:") || e.contains("100000"),
        "{e}"
    );
}

#[test]
fn decompositions_are_rotations_or_refused() {
    let r = Rotation3::from_euler_angles(0.1, -0.2, 0.3).into_inner();
    let n = Vector3::new(0.1, -0.05, 1.0).normalize();
    let t = Vector3::new(0.05, 0.02, -0.01);
    // A slightly noisy homography: every candidate rotation is orthonormal with det 1.
    let mut h = r + t * n.transpose();
    h[(0, 1)] += 1e-9;
    for s in decompose(&h).unwrap() {
        let ortho = (s.r.transpose() * s.r - Matrix3::identity()).abs().max();
        assert!(ortho < 1e-12, "{ortho}");
        assert!((s.r.determinant() - 1.0).abs() < 1e-12);
    }
    // Hopelessly ill-conditioned: refused.
    let bad = Matrix3::from_diagonal(&Vector3::new(1e9, 1.0, 1e-9));
    let e = decompose(&bad).unwrap_err().to_string();
    assert!(e.contains("ill-conditioned"), "{e}");
}
