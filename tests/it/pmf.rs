//! Point-mass filter tests, written against the `Backend` trait so the same bodies run
//! on every backend (`backends()` lists those available).

use crate::common::{self, analytic_dem, config, fly, new_filter, replay, rough};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::sync::Arc;
use vtrn::pmf::backend::cpu::CpuBackend;
use vtrn::pmf::{filter, Backend, DiffusionMethod, Filter, Flags, Grid, Measurement, Step};

/// Every backend available in this process (the CPU always, the GPU when an adapter
/// exists, see `common::gpu`).
pub fn backends() -> Vec<Box<dyn Backend>> {
    let mut v: Vec<Box<dyn Backend>> = vec![Box::new(CpuBackend::new())];
    if let Some(g) = common::gpu() {
        v.push(Box::new(g.backend()));
    }
    v
}

pub fn seeded_density(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.random::<f64>()).collect()
}

#[test]
fn planar_terrain_matches_kalman_filter() {
    // h = 500 + 0.08 x − 0.05 y: the update is linear-Gaussian, so the PMF must follow
    // the Kalman filter. The cell-integrated prior and kernels add δ²/12 of variance per
    // axis (Sheppard's correction); the KF below includes those terms, so what remains
    // is discretisation error of order δ²/σ².
    let (gx, gy) = (0.08, -0.05);
    let dem = Arc::new(analytic_dem(
        |x, y| 500.0 + gx * x + gy * y,
        0.0,
        0.0,
        8000.0,
        8000.0,
        50.0,
    ));
    let sigma_alt: f64 = 5.0;
    let q = 4.0f64;
    for mut be in backends() {
        let d = 2.0;
        let mut cfg = config(3000.0, 3000.0, 60.0, d);
        cfg.noise.altimeter_sigma = sigma_alt;
        cfg.noise.odometry_sigma = q.sqrt();
        let mut f = new_filter(&mut be, dem.clone(), &cfg, [3000.0, 3000.0]);
        let mut m = nalgebra::Vector2::new(3000.0, 3000.0);
        let box_var = d * d / 12.0;
        let mut p = nalgebra::Matrix2::new(3600.0 + box_var, 0.0, 0.0, 3600.0 + box_var);
        let g = nalgebra::Vector2::new(gx, gy);
        let truth = nalgebra::Vector2::new(3040.0, 2975.0);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for k in 0..12 {
            let u = if k == 0 {
                nalgebra::Vector2::zeros()
            } else {
                nalgebra::Vector2::new(20.0, 10.0)
            };
            if k > 0 {
                m += u;
                p += nalgebra::Matrix2::new(q + box_var, 0.0, 0.0, q + box_var);
            }
            let y = 500.0 + g.dot(&(truth + u * k as f64)) + rng.random_range(-5.0..5.0);
            let s = (g.transpose() * p * g)[0] + sigma_alt * sigma_alt;
            let kg = p * g / s;
            m += kg * (y - 500.0 - g.dot(&m));
            p -= kg * g.transpose() * p;
            let e = f
                .step(&Step {
                    t: k as f64,
                    shift: [u[0], u[1]],
                    q: None,
                    terrain_height_m: Some(y),
                })
                .unwrap();
            let mm = e.moments;
            assert!(
                (mm.mean[0] - m[0]).abs() < 0.05 * d && (mm.mean[1] - m[1]).abs() < 0.05 * d,
                "step {k}: PMF mean {:?} vs KF {:?}",
                mm.mean,
                m
            );
            for a in 0..2 {
                for b in 0..2 {
                    let tol = 0.01 * (p[(a, a)] * p[(b, b)]).sqrt();
                    assert!(
                        (mm.cov[a][b] - p[(a, b)]).abs() < tol,
                        "step {k} cov[{a}][{b}] PMF {} vs KF {}",
                        mm.cov[a][b],
                        p[(a, b)]
                    );
                }
            }
        }
    }
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn separable_fft_and_direct_agree() {
    // Odd, non-square small grids; diagonal noise: all three paths; correlated: FFT and
    // direct. Tolerance 1e-12 absolute on masses that sum to 1 (rounding only).
    for (nx, ny) in [(17, 17), (31, 21), (45, 19)] {
        let g = Grid::new(nx, ny, 5.0, 4.0, [100.0, -50.0], 0.0).unwrap();
        let d0 = seeded_density(g.len(), nx as u64);
        let run = |method, q| {
            let mut b = CpuBackend::new();
            b.set_density(g, &d0).unwrap();
            b.predict([0.0, 0.0], q, method).unwrap();
            b.read_density().unwrap()
        };
        let q = [[60.0, 0.0], [0.0, 20.0]];
        let s = run(DiffusionMethod::Separable, q);
        let f = run(DiffusionMethod::Fft, q);
        let d = run(DiffusionMethod::Direct, q);
        assert!(
            max_abs_diff(&s, &f) < 1e-12,
            "separable vs fft {}",
            max_abs_diff(&s, &f)
        );
        assert!(
            max_abs_diff(&s, &d) < 1e-12,
            "separable vs direct {}",
            max_abs_diff(&s, &d)
        );
        let qc = [[60.0, 25.0], [25.0, 20.0]];
        let f = run(DiffusionMethod::Fft, qc);
        let d = run(DiffusionMethod::Direct, qc);
        assert!(max_abs_diff(&f, &d) < 1e-12, "fft vs direct (correlated)");
        // And correlation really changes the result.
        assert!(max_abs_diff(&f, &s) > 1e-6);
    }
}

#[test]
fn integer_cell_shift_is_an_index_shift() {
    let g = Grid::new(21, 15, 3.0, 3.0, [0.0, 0.0], 0.0).unwrap();
    let mut d0 = vec![0.0; g.len()];
    // Support away from the borders so nothing leaves the grid.
    for j in 4..10 {
        for i in 5..14 {
            d0[j * 21 + i] = (i * 7 + j * 3) as f64;
        }
    }
    let mut b = CpuBackend::new();
    b.set_density(g, &d0).unwrap();
    let before = b.read_density().unwrap();
    // Shift by (+2, −1) cells without noise, then resample onto the original grid.
    b.predict([6.0, -3.0], [[0.0, 0.0], [0.0, 0.0]], DiffusionMethod::Auto)
        .unwrap();
    assert_eq!(b.grid().center, [6.0, -3.0]);
    b.regrid(g).unwrap();
    let after = b.read_density().unwrap();
    for j in 0..15usize {
        for i in 0..21usize {
            let src = if i >= 2 && j + 1 < 15 {
                before[(j + 1) * 21 + i - 2]
            } else {
                0.0
            };
            assert!((after[j * 21 + i] - src).abs() < 1e-15, "cell ({i},{j})");
        }
    }
}

#[test]
fn zero_time_prediction_is_identity() {
    let g = Grid::new(33, 29, 5.0, 5.0, [10.0, 20.0], 0.4).unwrap();
    let d0 = seeded_density(g.len(), 9);
    for mut b in backends() {
        b.set_density(g, &d0).unwrap();
        let before = b.read_density().unwrap();
        let lost = b
            .predict([0.0, 0.0], [[0.0, 0.0], [0.0, 0.0]], DiffusionMethod::Auto)
            .unwrap();
        assert_eq!(lost, 0.0);
        let after = b.read_density().unwrap();
        assert!(max_abs_diff(&before, &after) < 1e-15);
        assert_eq!(b.grid(), &g);
    }
}

#[test]
fn diffusion_adds_the_process_covariance() {
    // Mean unchanged, covariance grows by Q (+ δ²/12 from cell integration), rotation
    // included (the kernel works in grid axes).
    let g = Grid::new(101, 101, 2.0, 2.0, [0.0, 0.0], 0.3).unwrap();
    let d0 = filter::gaussian_density(&g, [3.0, -2.0], 15.0, 10.0);
    let mut b = CpuBackend::new();
    b.set_density(g, &d0).unwrap();
    let m0 = b.estimate().unwrap();
    let q = [[16.0, 4.0], [4.0, 9.0]];
    b.predict([0.0, 0.0], q, DiffusionMethod::Auto).unwrap();
    let m1 = b.estimate().unwrap();
    let box_map = g.cov_to_map([[4.0 / 12.0, 0.0], [0.0, 4.0 / 12.0]]);
    for a in 0..2 {
        // 1e-6 m: the grid edge at 6.5σ truncates ~1e-10 of the mass.
        assert!(
            (m1.mean[a] - m0.mean[a]).abs() < 1e-6,
            "mean {:?} -> {:?}",
            m0.mean,
            m1.mean
        );
        for c in 0..2 {
            let want = m0.cov[a][c] + q[a][c] + box_map[a][c];
            assert!(
                (m1.cov[a][c] - want).abs() < 1e-3,
                "[{a}][{c}] {} vs {want}",
                m1.cov[a][c]
            );
        }
    }
}

#[test]
fn huge_innovation_stays_finite() {
    // σ = 5 m and a 1000 m innovation: every likelihood underflows in linear space.
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 6000.0, 6000.0, 30.0));
    for mut be in backends() {
        let cfg = config(3000.0, 3000.0, 100.0, 5.0);
        let mut f = new_filter(&mut be, dem.clone(), &cfg, [3000.0, 3000.0]);
        let h = dem.height_at(3000.0, 3000.0);
        let e = f
            .step(&Step {
                t: 0.0,
                shift: [0.0, 0.0],
                q: None,
                terrain_height_m: Some(h + 1000.0 + 900.0),
            })
            .unwrap();
        assert!(e.log_evidence.unwrap().is_finite());
        assert!(e.moments.mean.iter().all(|v| v.is_finite()));
        assert!(e.flags.contains(Flags::LARGE_INNOVATION), "{}", e.flags);
        let d = f.backend_mut().read_density().unwrap();
        assert!(d.iter().all(|v| v.is_finite()));
        assert!((d.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    }
}

#[test]
fn out_of_map_cells_get_zero_mass_and_collapse_is_skipped() {
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 2000.0, 2000.0, 25.0));
    assert_eq!(dem.map_extent().1, 2000.0);
    // The grid straddles the DEM's east edge at x = 2000.
    let g = Grid::new(41, 21, 10.0, 10.0, [2000.0, 1000.0], 0.0).unwrap();
    let mut b = CpuBackend::new();
    b.set_terrain(dem.clone()).unwrap();
    b.set_density(g, &vec![1.0; g.len()]).unwrap();
    let y = dem.height_at(1990.0, 1000.0);
    let out = b
        .update(&Measurement {
            terrain_height_m: y,
            sigma_m: 5.0,
        })
        .unwrap();
    assert!(out.applied);
    let d = b.read_density().unwrap();
    for j in 0..21 {
        for i in 21..41 {
            assert_eq!(d[j * 41 + i], 0.0, "cell ({i},{j}) is outside the map");
        }
    }
    // Entirely outside: skipped, density untouched.
    let g2 = g.translated([5000.0, 0.0]);
    b.set_density(g2, &vec![1.0; g.len()]).unwrap();
    let before = b.read_density().unwrap();
    let out = b
        .update(&Measurement {
            terrain_height_m: y,
            sigma_m: 5.0,
        })
        .unwrap();
    assert!(!out.applied);
    assert_eq!(b.read_density().unwrap(), before);
    // Through the driver: flagged, finite.
    let cfg = config(9000.0, 1000.0, 50.0, 10.0);
    let mut f = new_filter(CpuBackend::new(), dem, &cfg, [9000.0, 1000.0]);
    let e = f
        .step(&Step {
            t: 0.0,
            shift: [0.0, 0.0],
            q: None,
            terrain_height_m: Some(y),
        })
        .unwrap();
    assert!(e.flags.contains(Flags::UPDATE_SKIPPED));
    assert!(e.log_evidence.is_none());
    assert!(e.moments.mean.iter().all(|v| v.is_finite()));
}

#[test]
fn regrid_preserves_moments_and_refuses_disjoint() {
    let g = Grid::new(201, 161, 2.0, 2.0, [0.0, 0.0], 0.0).unwrap();
    let d0 = filter::gaussian_density(&g, [10.0, -5.0], 20.0, 12.0);
    let mut b = CpuBackend::new();
    b.set_density(g, &d0).unwrap();
    let m0 = b.estimate().unwrap();
    let new = Grid::new(121, 101, 1.5, 1.5, [10.0, -5.0], 0.2).unwrap();
    b.regrid(new).unwrap();
    let m1 = b.estimate().unwrap();
    assert!((m1.mean[0] - m0.mean[0]).abs() < 0.01 && (m1.mean[1] - m0.mean[1]).abs() < 0.01);
    // Bilinear resampling adds a little variance (at most ~δ²/6 per axis).
    assert!(
        (m1.cov[0][0] - m0.cov[0][0]).abs() < 1.0,
        "{} {}",
        m1.cov[0][0],
        m0.cov[0][0]
    );
    assert!((m1.cov[1][1] - m0.cov[1][1]).abs() < 1.0);
    assert!(b.regrid(new.translated([1e5, 0.0])).is_err());
}

#[test]
fn oversized_configuration_refused_before_allocation() {
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 2000.0, 2000.0, 30.0));
    let mut cfg = config(1000.0, 1000.0, 5000.0, 0.5);
    cfg.grid.max_cells = 1 << 20;
    let e = Filter::new(
        CpuBackend::new(),
        dem,
        cfg.tuning(),
        cfg.prior.at([1000.0, 1000.0]),
    )
    .err()
    .expect("must refuse");
    assert!(matches!(e, vtrn::Error::TooLarge { .. }), "{e}");
    assert!(e.to_string().contains("1048576"), "{e}");
}

#[test]
fn rough_terrain_converges_and_is_consistent() {
    // 40 seeded flights over rough analytic terrain: the filter converges well below
    // the prior σ (100 m) and its covariance is consistent: the mean NEES of the final
    // error, χ²(2) with mean 2 for a consistent filter, lies within [1, 3.5] (the mean
    // of 40 χ²(2) draws has a standard deviation of 0.32).
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 8000.0, 8000.0, 30.0));
    let mut nees = Vec::new();
    let mut finals = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    for run in 0..40u64 {
        let truth0 = [3000.0, 2000.0];
        let off = Normal::new(0.0, 100.0).unwrap();
        let prior = [
            truth0[0] + off.sample(&mut rng),
            truth0[1] + off.sample(&mut rng),
        ];
        let rows = fly(&dem, truth0, [0.0, 30.0], 40, 3.0, 5.0, 0.7, 1000 + run);
        let cfg = config(prior[0], prior[1], 100.0, 5.0);
        let est = replay(CpuBackend::new(), &dem, &cfg, &rows);
        let e = est.last().unwrap();
        let t = rows.last().unwrap().truth.unwrap();
        let ex = e.moments.mean[0] - t[0];
        let ey = e.moments.mean[1] - t[1];
        let c = e.moments.cov;
        let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
        nees.push((c[1][1] * ex * ex - 2.0 * c[0][1] * ex * ey + c[0][0] * ey * ey) / det);
        finals.push(ex.hypot(ey));
        assert!(est
            .iter()
            .all(|e| e.moments.mean.iter().all(|v| v.is_finite())));
    }
    let mean_nees = nees.iter().sum::<f64>() / nees.len() as f64;
    finals.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let median = finals[finals.len() / 2];
    eprintln!("rough analytic terrain, 40 runs: median final error {median:.2} m, mean NEES {mean_nees:.2}");
    assert!(median < 15.0, "median final error {median} m");
    assert!((1.0..3.5).contains(&mean_nees), "mean NEES {mean_nees}");
}

#[test]
fn same_numbers_on_one_and_two_threads() {
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 6000.0, 6000.0, 30.0));
    let rows = fly(&dem, [2500.0, 2000.0], [10.0, 25.0], 25, 3.0, 5.0, 0.7, 5);
    let cfg = config(2550.0, 1960.0, 100.0, 4.0);
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| replay(CpuBackend::new(), &dem, &cfg, &rows))
    };
    let a = run(1);
    let b = run(2);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.moments.mean, y.moments.mean);
        assert_eq!(x.moments.cov, y.moments.cov);
        assert_eq!(x.log_evidence, y.log_evidence);
    }
}

#[test]
fn replay_cli_on_real_terrain() {
    // Säntis (rough): fly 60 s north over the real HGT and replay through the binary.
    let Some(hgt) = common::data_file("N47E009.hgt") else {
        return;
    };
    let dem = vtrn::terrain::io::open(&hgt).unwrap();
    let f = *dem.frame().unwrap();
    let (x0, y0) = f.to_local(47.24, 9.34);
    let rows = fly(&dem, [x0, y0], [0.0, 30.0], 60, 3.0, 5.0, 0.7, 77);
    let dir = common::scratch("replay_cli");
    let log = dir.join("log.csv");
    vtrn::sensor_log::write(&log, &rows).unwrap();
    let cfg = dir.join("filter.toml");
    std::fs::write(
        &cfg,
        "[prior]\nlat = 47.2405\nlon = 9.3395\nsigma_x = 100.0\nsigma_y = 100.0\n[grid]\nspacing = 5.0\n[noise]\nodometry_sigma = 3.0\n",
    )
    .unwrap();
    let out = dir.join("est.csv");
    let o = common::vtrn_replay("cpu", &hgt, &log, &cfg, &out);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("error vs truth"), "{stdout}");
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("t,x,y,var_x,cov_xy,var_y,map_x,map_y,log_evidence,cells,flags"));
    assert!(header.contains(",lat,lon"));
    let last: Vec<&str> = text.lines().last().unwrap().split(',').collect();
    let cols: Vec<&str> = header.split(',').collect();
    let err: f64 = last[cols.iter().position(|c| *c == "err_m").unwrap()]
        .parse()
        .unwrap();
    assert_eq!(text.lines().count(), rows.len() + 1);
    assert!(err < 30.0, "final error {err} m over Säntis");
    // A bad log is refused with its line and column, and no output is written.
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "t,dx,dy,alt,agl\n0,0,0,3000,1000\n1,x,0,3000,1000\n").unwrap();
    let out2 = dir.join("est2.csv");
    let o = common::vtrn_replay("cpu", &hgt, &bad, &cfg, &out2);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("line 3, column `dx`"), "{err}");
    assert!(!out2.exists());
}

#[test]
fn a_filter_locked_on_a_wrong_mode_reacquires() {
    // Converge, then force a confident density 335 m off the truth (a false lock):
    // the next readings no cell explains within 5σ, the driver re-acquires around its
    // estimate with the prior's spread, and the filter converges back to the truth.
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 8000.0, 8000.0, 30.0));
    let rows = fly(&dem, [3000.0, 2000.0], [0.0, 30.0], 60, 1.0, 5.0, 0.7, 9);
    for reacquire in [true, false] {
        let mut cfg = config(3000.0, 2000.0, 100.0, 5.0);
        cfg.noise.odometry_sigma = 1.0;
        cfg.grid.reacquire = reacquire;
        let mut f = new_filter(CpuBackend::new(), dem.clone(), &cfg, [3000.0, 2000.0]);
        let mut flags = Flags::default();
        let mut last = None;
        for (k, r) in rows.iter().enumerate() {
            if k == 20 {
                let t = r.truth.unwrap();
                let wrong = [t[0] + 300.0, t[1] - 150.0];
                let g = Grid::new(41, 41, 5.0, 5.0, wrong, 0.0).unwrap();
                f.backend_mut()
                    .set_density(g, &filter::gaussian_density(&g, wrong, 8.0, 8.0))
                    .unwrap();
            }
            let e = f
                .step(&Step {
                    t: r.t,
                    shift: [r.dx, r.dy],
                    q: None,
                    terrain_height_m: r.terrain_height(0.7),
                })
                .unwrap();
            flags.insert(e.flags);
            last = Some(e);
        }
        let e = last.unwrap();
        let t = rows.last().unwrap().truth.unwrap();
        let err = (e.moments.mean[0] - t[0]).hypot(e.moments.mean[1] - t[1]);
        if reacquire {
            assert!(flags.contains(Flags::REACQUIRED), "{flags}");
            assert!(err < 20.0, "after re-acquisition the error is {err} m");
        } else {
            assert!(!flags.contains(Flags::REACQUIRED));
            assert!(
                err > 100.0,
                "without re-acquisition the false lock should persist ({err} m)"
            );
        }
    }
}

#[test]
fn extreme_process_noise_neither_panics_nor_allocates_without_bound() {
    // Kernels are cut at the grid's extent: q = 1e8 m² (σ = 10 km on a 100 m grid)
    // spreads the mass beyond the grid, q = 1e300 is finite too; neither may panic.
    let g = Grid::new(21, 21, 5.0, 5.0, [0.0, 0.0], 0.0).unwrap();
    for q in [1e8, 1e300] {
        for method in [
            DiffusionMethod::Auto,
            DiffusionMethod::Fft,
            DiffusionMethod::Direct,
        ] {
            let mut b = CpuBackend::new();
            b.set_density(g, &filter::gaussian_density(&g, [0.0, 0.0], 10.0, 10.0))
                .unwrap();
            match b.predict([0.0, 0.0], [[q, 0.0], [0.0, q]], method) {
                Ok(lost) => {
                    assert!(lost > 0.99, "{method:?} q={q}: lost {lost}");
                    assert!(b.read_density().unwrap().iter().all(|v| v.is_finite()));
                }
                Err(e) => assert!(matches!(e, vtrn::Error::Numerical { .. }), "{e}"),
            }
        }
    }
}

#[test]
fn a_refused_prediction_leaves_the_state_unchanged() {
    let g = Grid::new(201, 201, 5.0, 5.0, [0.0, 0.0], 0.0).unwrap();
    let mut b = CpuBackend::new();
    b.set_density(g, &filter::gaussian_density(&g, [0.0, 0.0], 50.0, 50.0))
        .unwrap();
    let before = b.read_density().unwrap();
    // Correlated noise with the separable method, and the O(N²) oracle on 40 401 cells.
    assert!(b
        .predict(
            [30.0, 0.0],
            [[9.0, 4.0], [4.0, 9.0]],
            DiffusionMethod::Separable
        )
        .is_err());
    assert!(b
        .predict(
            [30.0, 0.0],
            [[9.0, 0.0], [0.0, 9.0]],
            DiffusionMethod::Direct
        )
        .is_err());
    assert_eq!(b.grid(), &g);
    assert_eq!(b.read_density().unwrap(), before);
}

#[test]
fn a_shrinking_regrid_keeps_a_weak_mode_that_may_still_win() {
    // A tight main mode and, 200 m east, a weak one of weight w. The moments see only
    // the main mode, so the driver wants a grid of ±~45 m. A weak mode holding more
    // than SHRINK_MAX_CUT of the mass must survive (later readings may favour it);
    // one holding less may be cut, and the grid then does shrink.
    let dem = Arc::new(analytic_dem(
        |_, _| 500.0,
        -2000.0,
        -2000.0,
        4000.0,
        4000.0,
        50.0,
    ));
    for mut b in backends() {
        for w in [1e-4, 1e-9] {
            let name = b.name();
            let mut cfg = config(0.0, 0.0, 100.0, 5.0);
            cfg.noise.odometry_sigma = 0.0;
            let mut f = new_filter(&mut b, dem.clone(), &cfg, [0.0, 0.0]);
            let g = *f.backend_mut().grid();
            let main = filter::gaussian_density(&g, [0.0, 0.0], 8.0, 8.0);
            let weak = filter::gaussian_density(&g, [200.0, 0.0], 8.0, 8.0);
            let d: Vec<f64> = main
                .iter()
                .zip(&weak)
                .map(|(m, k)| (1.0 - w) * m + w * k)
                .collect();
            f.backend_mut().set_density(g, &d).unwrap();
            let span0 = (g.nx - 1) as f64 * g.dx;
            let mut flags = Flags::default();
            for k in 0..40 {
                let e = f
                    .step(&Step {
                        t: k as f64,
                        shift: [0.0, 0.0],
                        q: Some([[1e-6, 0.0], [0.0, 1e-6]]),
                        terrain_height_m: None,
                    })
                    .unwrap();
                flags.insert(e.flags);
            }
            let g = *f.backend_mut().grid();
            let d = f.backend_mut().read_density().unwrap();
            let total: f64 = d.iter().sum();
            let near_weak: f64 = d
                .iter()
                .enumerate()
                .filter(|(k, _)| {
                    let p = g.cell_to_map(k % g.nx, k / g.nx);
                    (p[0] - 200.0).hypot(p[1]) < 40.0
                })
                .map(|(_, v)| v)
                .sum::<f64>()
                / total;
            if w > filter::SHRINK_MAX_CUT {
                assert!(
                    (near_weak / w - 1.0).abs() < 0.2,
                    "{name}: the weak mode holds {near_weak:e} of the mass, was {w:e}"
                );
            } else {
                assert!(flags.contains(Flags::REGRIDDED), "{name}: {flags}");
                // The span shrinks (an adaptive grid may hold more, finer cells).
                let span = (g.nx - 1) as f64 * g.dx;
                assert!(span * 2.0 < span0, "{name}: span {span} m of {span0} m");
                assert!(near_weak < 1e-6, "{name}: {near_weak:e}");
            }
        }
    }
}

#[test]
fn fft_lengths_are_7_smooth_and_close() {
    use vtrn::pmf::backend::cpu::next_smooth;
    assert_eq!(next_smooth(211), 216); // a prime: Rader's algorithm avoided
    assert_eq!(next_smooth(1), 1);
    assert_eq!(next_smooth(1024), 1024);
    for n in 1..5000usize {
        let m = next_smooth(n);
        let mut r = m;
        for p in [2, 3, 5, 7] {
            while r.is_multiple_of(p) {
                r /= p;
            }
        }
        assert!(m >= n && r == 1, "{n} -> {m}");
        assert!(n < 8 || (m as f64) <= 1.3 * n as f64, "{n} -> {m}");
        // No smaller smooth number was skipped.
        assert!((n..m).all(|k| next_smooth(k) == m));
    }
}

#[test]
fn auto_stencil_equals_fft_and_direct_for_small_correlated_kernels() {
    // `auto` applies a small correlated kernel as a direct 2-D stencil; it must compute
    // the same linear convolution as the FFT path and the O(N²) oracle.
    let g = Grid::new(41, 37, 5.0, 5.0, [0.0, 0.0], 0.0).unwrap();
    let d0 = filter::gaussian_density(&g, [12.0, -7.0], 30.0, 20.0);
    let q = [[40.0, 18.0], [18.0, 25.0]]; // m², correlated: σ ≈ 1.3 × 1 cells
    let run = |method| {
        let mut b = CpuBackend::new();
        b.set_density(g, &d0).unwrap();
        b.predict([3.0, -2.0], q, method).unwrap();
        b.read_density().unwrap()
    };
    let (auto, fft, direct) = (
        run(DiffusionMethod::Auto),
        run(DiffusionMethod::Fft),
        run(DiffusionMethod::Direct),
    );
    let peak = direct.iter().copied().fold(0.0, f64::max);
    for k in 0..auto.len() {
        assert!(
            (auto[k] - direct[k]).abs() <= 1e-12 * peak,
            "cell {k}: stencil vs direct"
        );
        assert!(
            (fft[k] - direct[k]).abs() <= 1e-12 * peak,
            "cell {k}: fft vs direct"
        );
    }
    // The stencil leaves no FFT round-off floor: the far corner of a narrow density
    // stays exactly representable (non-negative), and the mass is the oracle's.
    assert!(auto.iter().all(|&v| v >= 0.0));
    let (sa, sd) = (auto.iter().sum::<f64>(), direct.iter().sum::<f64>());
    assert!((sa - sd).abs() <= 1e-13, "{sa} vs {sd}");
}

#[test]
fn slow_configurations_are_warned_with_their_cost() {
    let mut cfg = vtrn::pmf::FilterConfig::default();
    assert!(
        cfg.slow_warnings([100.0, 100.0]).is_empty(),
        "the defaults are not slow"
    );
    cfg.grid.min_cells = 4097;
    // More than max_cells allows: refused, naming both keys.
    let e = cfg
        .validate(std::path::Path::new("f.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("grid.min_cells") && e.contains("grid.max_cells"),
        "{e}"
    );
    // Even at the largest max_cells (4096²): 4097² cells are too many. 4095 fits, slowly.
    cfg.grid.max_cells = 1 << 24;
    assert!(cfg.validate(std::path::Path::new("f.toml")).is_err());
    cfg.grid.min_cells = 4095;
    cfg.validate(std::path::Path::new("f.toml")).unwrap();
    let w = cfg.slow_warnings([100.0, 100.0]);
    assert!(
        w.len() == 1
            && w[0].contains("grid.min_cells = 4095")
            && w[0].contains("s per filter step"),
        "{w:?}"
    );
    let mut cfg = vtrn::pmf::FilterConfig::default();
    cfg.noise.odometry_sigma = 1000.0;
    let w = cfg.slow_warnings([100.0, 100.0]);
    assert!(
        w.len() == 1 && w[0].contains("odometry_sigma = 1000") && w[0].contains("kernel"),
        "{w:?}"
    );
}

/// An adaptive grid refines as the posterior narrows (spacing σ/sigma_cells,
/// never below `min_spacing`, never finer with more cells than the prior grid) and coarsens again
/// as it widens (here: readings stop and a noisy odometry spreads it), back to at
/// most the configured spacing; a fixed grid keeps its spacing. The same on both
/// backends, to the moments' precision.
#[test]
fn adaptive_spacing_follows_the_posterior_on_both_backends() {
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 8000.0, 8000.0, 30.0));
    let rows = fly(&dem, [3000.0, 2000.0], [0.0, 30.0], 70, 1.0, 5.0, 0.7, 7);
    let mut traces: Vec<Vec<(f64, f64, usize)>> = Vec::new();
    for mut be in backends() {
        let mut cfg = config(3050.0, 1960.0, 100.0, 5.0);
        cfg.noise.odometry_sigma = 1.0;
        assert!(cfg.grid.adaptive, "adaptive is the default");
        let mut f = new_filter(&mut be, dem.clone(), &cfg, [3050.0, 1960.0]);
        let prior_cells = f.backend_mut().grid().len();
        let mut trace = Vec::new();
        for (k, r) in rows.iter().enumerate() {
            // Readings for 40 steps, then none and an odometry of 5 m per step: the
            // posterior widens to ~27 m.
            let y = (k < 40).then(|| r.alt - (r.agl.unwrap() - 0.7));
            let q = (k >= 40).then_some([[25.0, 0.0], [0.0, 25.0]]);
            f.step(&Step {
                t: r.t,
                shift: [r.dx, r.dy],
                q,
                terrain_height_m: y,
            })
            .unwrap();
            let g = *f.backend_mut().grid();
            assert!(g.dx >= cfg.grid.min_spacing && g.dy >= cfg.grid.min_spacing);
            assert!(g.dx <= 5.0 + 1e-12 && g.dy <= 5.0 + 1e-12, "{g:?}");
            // Finer than configured only within the prior grid's cell count (up to the
            // rounding to odd counts; a grid that must grow beyond it does so at the
            // configured spacing).
            assert!(
                g.len() <= prior_cells + 2 * (g.nx + g.ny) || g.dx.min(g.dy) >= 5.0 - 1e-12,
                "{} cells > prior {prior_cells} at {} × {} m",
                g.len(),
                g.dx,
                g.dy
            );
            trace.push((g.dx, g.dy, g.len()));
        }
        let finest = trace.iter().map(|t| t.0.max(t.1)).fold(f64::MAX, f64::min);
        assert!(
            finest < 1.5,
            "the grid never refined below 1.5 m: {trace:?}"
        );
        let last = trace.last().unwrap();
        assert!(
            last.0.min(last.1) > 2.0 * finest,
            "no coarsening after the readings stopped: {trace:?}"
        );
        traces.push(trace);

        // A fixed grid keeps its 5 m.
        cfg.grid.adaptive = false;
        let mut f = new_filter(CpuBackend::new(), dem.clone(), &cfg, [3050.0, 1960.0]);
        for r in &rows[..40] {
            f.step(&Step {
                t: r.t,
                shift: [r.dx, r.dy],
                q: None,
                terrain_height_m: Some(r.alt - (r.agl.unwrap() - 0.7)),
            })
            .unwrap();
            let g = *f.backend_mut().grid();
            assert_eq!((g.dx, g.dy), (5.0, 5.0));
        }
    }
    if let [c, g] = &traces[..] {
        for (k, (a, b)) in c.iter().zip(g).enumerate() {
            assert_eq!(a.2, b.2, "step {k}: cells differ between backends");
            assert!(
                (a.0 / b.0 - 1.0).abs() < 1e-6 && (a.1 / b.1 - 1.0).abs() < 1e-6,
                "step {k}"
            );
        }
    }
}

/// The adaptive-grid keys are range-checked, each error naming its key.
#[test]
fn adaptive_grid_keys_are_checked() {
    let p = std::path::Path::new("f.toml");
    let mut cfg = vtrn::pmf::FilterConfig::default();
    assert!(cfg.validate(p).is_ok());
    cfg.grid.min_spacing = 6.0; // coarser than spacing = 5
    let e = cfg.validate(p).unwrap_err().to_string();
    assert!(
        e.contains("grid.min_spacing") && e.contains("grid.spacing"),
        "{e}"
    );
    cfg.grid.min_spacing = 0.001;
    let e = cfg.validate(p).unwrap_err().to_string();
    assert!(e.contains("grid.min_spacing"), "{e}");
    cfg.grid.min_spacing = 0.5;
    for bad in [0.5, 51.0, f64::NAN] {
        cfg.grid.sigma_cells = bad;
        let e = cfg.validate(p).unwrap_err().to_string();
        assert!(e.contains("grid.sigma_cells"), "{bad}: {e}");
    }
}
