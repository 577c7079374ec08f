//! `[altimeter]`: the outlier mixture and the offset plane in the update on both
//! backends (CPU f64 against the GPU's f32 ports, and against the GPU when an adapter
//! exists), outlier rejection by a whole filter, the one-sided component, and the
//! offset recovered on a planar map where a Kalman filter on (x, y, b) is exact.

use crate::common::{self, analytic_dem, rough};
use nalgebra::{Matrix3, RowVector3, Vector3};
use std::sync::Arc;
use vtrn::pmf::altimetry::{LikelihoodTerms, Outlier, Plane};
use vtrn::pmf::backend::cpu::CpuBackend;
use vtrn::pmf::backend::gpu::PortBackend;
use vtrn::pmf::config::{AltimeterConfig, FilterConfig};
use vtrn::pmf::{filter, Backend, Filter, Grid, Measurement, Prior, Step};
use vtrn::terrain::Dem;

/// A smooth bump on `g` with a deterministic ripple, normalised and rounded to f32 (so
/// that both backends start from the same masses).
fn bumpy_density(g: &Grid) -> Vec<f64> {
    let bump = filter::gaussian_density(
        g,
        g.offset_to_map(0.1 * g.nx as f64 * g.dx, 0.05 * g.ny as f64 * g.dy),
        0.25 * g.nx as f64 * g.dx,
        0.2 * g.ny as f64 * g.dy,
    );
    let mut d: Vec<f64> = bump
        .iter()
        .enumerate()
        .map(|(k, b)| b * (1.2 + (k as f64 * 0.37).sin()))
        .collect();
    let s: f64 = d.iter().sum();
    d.iter_mut().for_each(|v| *v = ((*v / s) as f32) as f64);
    d
}

/// The terms of the parity cases: a tilted plane and a one- or two-sided component.
fn terms(one_sided: bool, s: f64, centre: [f64; 2]) -> LikelihoodTerms {
    LikelihoodTerms {
        plane: Plane {
            value: 12.5,
            anchor: [centre[0] - 30.0, centre[1] + 20.0],
            gradient: [0.03, -0.02],
        },
        outlier: Some(Outlier::new(0.1, 60.0, one_sided, s)),
    }
}

/// The update with `t` on `b` and on the CPU from the same density; returns (largest
/// |Δ| relative to the CPU's largest mass, |Δ log-evidence|).
fn update_gap(
    b: &mut dyn Backend,
    g: Grid,
    dem: &Arc<Dem>,
    t: &LikelihoodTerms,
    y: f64,
) -> (f64, f64) {
    let d0 = bumpy_density(&g);
    let mut c = CpuBackend::new();
    let m = Measurement {
        terrain_height_m: y,
        sigma_m: 5.0,
    };
    let mut out = Vec::new();
    for be in [&mut c as &mut dyn Backend, b] {
        be.set_terrain(dem.clone()).unwrap();
        be.set_density(g, &d0).unwrap();
        be.set_likelihood(t).unwrap();
        let o = be.update(&m).unwrap();
        assert!(o.applied);
        out.push((be.read_density().unwrap(), o.log_evidence));
    }
    let mx = out[0].0.iter().fold(0.0f64, |a, &v| a.max(v));
    let gap = out[0]
        .0
        .iter()
        .zip(&out[1].0)
        .map(|(a, b)| (a - b).abs() / mx)
        .fold(0.0, f64::max);
    (gap, (out[0].1 - out[1].1).abs())
}

/// The parity cases on `b`: both shapes of the component, an unrotated and a rotated
/// grid, a reading 25 m short of the terrain near the bump (inside the one-sided
/// support for some cells, outside for others).
fn parity(b: &mut dyn Backend) -> (f64, f64) {
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 8000.0, 6000.0, 30.0));
    let mut worst = (0.0f64, 0.0f64);
    for rot in [0.0, 0.5] {
        let g = Grid::new(121, 101, 5.0, 4.0, [4000.3, 3000.7], rot).unwrap();
        let y = dem.height_at(g.center[0] + 30.0, g.center[1] - 20.0) + 25.0;
        for one_sided in [true, false] {
            let t = terms(one_sided, 25.0, g.center);
            let (d, e) = update_gap(b, g, &dem, &t, y);
            worst = (worst.0.max(d), worst.1.max(e));
        }
    }
    worst
}

#[test]
fn mixture_and_plane_update_ports_match_cpu() {
    // The f32 port of loglik.wgsl against the f64 CPU update. The f32 residual carries
    // a few ulps of the heights (~1e-4 m near ±1000 m) and of the plane's steps times
    // cell offsets up to 60: through ∂ℓ/∂r = r/S ≤ 0.4/m at 2σ, ≲ 4e-5 in ℓ at worst;
    // the erfc approximation is the same formula in f32 (~1e-7) and log(1 + x) in f32
    // adds ~1e-7: 2e-5 of the largest mass (measured ~1e-6); the evidence as in the
    // plain update (f32 tree sums: 1e-5, measured ~1e-7).
    let mut b = PortBackend::new();
    let (d, e) = parity(&mut b);
    eprintln!("ALTIMETRY parity ports vs cpu f64: density {d:.2e}, evidence {e:.2e}");
    assert!(d < 2e-5, "density gap {d}");
    assert!(e < 1e-5, "evidence gap {e}");
}

#[test]
fn mixture_and_plane_update_gpu_matches_cpu() {
    let Some(gpu) = common::gpu() else { return };
    let mut b = gpu.backend();
    let (d, e) = parity(&mut b);
    eprintln!("ALTIMETRY parity gpu vs cpu f64: density {d:.2e}, evidence {e:.2e}");
    assert!(d < 2e-5, "density gap {d}");
    assert!(e < 1e-5, "evidence gap {e}");
}

#[test]
fn plain_terms_change_nothing_and_the_plane_shifts_the_reading() {
    // The plain terms give today's update bit for bit; a constant plane b equals the
    // reading lowered by b.
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 8000.0, 6000.0, 30.0));
    let g = Grid::new(61, 61, 5.0, 5.0, [4000.0, 3000.0], 0.0).unwrap();
    let d0 = bumpy_density(&g);
    let y = dem.height_at(4010.0, 2990.0);
    let run = |t: Option<LikelihoodTerms>, y: f64| {
        let mut c = CpuBackend::new();
        c.set_terrain(dem.clone()).unwrap();
        c.set_density(g, &d0).unwrap();
        if let Some(t) = t {
            c.set_likelihood(&t).unwrap();
        }
        c.update(&Measurement {
            terrain_height_m: y,
            sigma_m: 5.0,
        })
        .unwrap();
        c.read_density().unwrap()
    };
    assert_eq!(run(None, y), run(Some(LikelihoodTerms::default()), y));
    let flat = LikelihoodTerms {
        plane: Plane {
            value: 7.0,
            ..Default::default()
        },
        outlier: None,
    };
    let (a, b) = (run(Some(flat), y + 7.0), run(None, y));
    let gap = a
        .iter()
        .zip(&b)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f64::max);
    assert!(gap < 1e-12, "{gap}");
}

/// A 1 Hz straight flight's steps over `dem` from `start` at `vel` m/s: the readings
/// `h + offset(t)` plus `noise(k)` (the test's deterministic altimeter error).
fn steps(
    dem: &Dem,
    start: [f64; 2],
    vel: [f64; 2],
    n: usize,
    offset: impl Fn(f64) -> f64,
    noise: impl Fn(usize) -> f64,
) -> (Vec<Step>, Vec<[f64; 2]>) {
    let mut out = Vec::new();
    let mut truth = Vec::new();
    for k in 0..n {
        let p = [start[0] + vel[0] * k as f64, start[1] + vel[1] * k as f64];
        let t = k as f64;
        out.push(Step {
            t,
            shift: if k == 0 { [0.0; 2] } else { vel },
            q: None,
            terrain_height_m: Some(dem.height_at(p[0], p[1]) + offset(t) + noise(k)),
        });
        truth.push(p);
    }
    (out, truth)
}

/// A deterministic stand-in for N(0, 1) draws: a sum of incommensurate sines (mean 0,
/// variance ≈ 1), so that the tests need no seed bookkeeping.
fn pseudo_normal(k: usize) -> f64 {
    let x = k as f64;
    (2.0f64).sqrt() * ((x * 1.618).sin() * 0.8 + (x * 2.414).cos() * 0.6)
}

fn filter_on(
    dem: &Arc<Dem>,
    alt: AltimeterConfig,
    mean: [f64; 2],
    sigma: f64,
) -> Filter<CpuBackend> {
    let mut cfg = FilterConfig::default();
    cfg.noise.altimeter_bias = 0.0;
    cfg.altimeter = alt;
    let prior = Prior {
        mean,
        sigma: [sigma, sigma],
    };
    Filter::new(CpuBackend::new(), dem.clone(), cfg, prior).unwrap()
}

/// The final error (m) after 40 steps over rough terrain and a 41st reading off by
/// `extra` m (positive: short), for each `[altimeter]` in `alts`, with the error at step
/// 39 (before the bad reading).
fn after_bad_reading(extra: f64, alts: &[AltimeterConfig]) -> Vec<(f64, f64)> {
    let dem = Arc::new(analytic_dem(rough, 0.0, 0.0, 8000.0, 6000.0, 20.0));
    let (mut st, truth) = steps(
        &dem,
        [2500.0, 2500.0],
        [30.0, 10.0],
        41,
        |_| 0.0,
        |k| 5.0 * pseudo_normal(k),
    );
    st[40].terrain_height_m = st[40].terrain_height_m.map(|y| y + extra);
    let err = |e: &vtrn::pmf::Estimate, k: usize| {
        (e.moments.mean[0] - truth[k][0]).hypot(e.moments.mean[1] - truth[k][1])
    };
    alts.iter()
        .map(|alt| {
            let mut f = filter_on(&dem, alt.clone(), [2530.0, 2480.0], 60.0);
            let est: Vec<_> = st.iter().map(|s| f.step(s).unwrap()).collect();
            (err(&est[39], 39), err(&est[40], 40))
        })
        .collect()
}

fn robust(one_sided: bool) -> AltimeterConfig {
    AltimeterConfig {
        outlier_probability: 0.05,
        outlier_one_sided: one_sided,
        ..Default::default()
    }
}

#[test]
fn one_short_reading_moves_the_robust_filter_less() {
    // Converged on rough terrain, then one reading 50 m short (10σ). The Gaussian
    // filter tilts its posterior towards higher ground (or re-acquires); the mixture
    // explains the reading as a canopy return and keeps its fix.
    let r = after_bad_reading(50.0, &[AltimeterConfig::default(), robust(true)]);
    eprintln!(
        "ALTIMETRY 50 m short reading: (error before, after) gaussian {:?}, one-sided mixture {:?}",
        r[0], r[1]
    );
    assert!(
        r[0].0 < 15.0 && r[1].0 < 15.0,
        "not converged before the outlier: {r:?}"
    );
    assert!(r[1].1 < r[1].0 + 3.0, "the mixture moved: {r:?}");
    assert!(
        r[0].1 > r[1].1 + 5.0,
        "the Gaussian filter was not moved: {r:?}"
    );
}

#[test]
fn one_sided_component_does_not_excuse_long_readings() {
    // A reading 50 m *long* (r < 0) is no canopy return: the one-sided component does
    // not excuse it (the fix moves as the Gaussian filter's does), the two-sided one
    // does (the fix stays).
    let r = after_bad_reading(
        -50.0,
        &[AltimeterConfig::default(), robust(true), robust(false)],
    );
    eprintln!(
        "ALTIMETRY 50 m long reading: gaussian {:?}, one-sided {:?}, two-sided {:?}",
        r[0], r[1], r[2]
    );
    assert!(r[2].1 < r[2].0 + 3.0, "two-sided moved: {r:?}");
    assert!(r[0].1 > r[2].1 + 5.0 && r[1].1 > r[2].1 + 5.0, "{r:?}");
}

/// The Kalman filter on z = (x, y, b) for a planar map h = a·x + c·y + d: exact for the
/// flight of [`offset_recovered_on_a_planar_map_as_the_kalman_filter`].
struct Kf {
    z: Vector3<f64>,
    p: Matrix3<f64>,
}

impl Kf {
    fn predict(&mut self, u: [f64; 2], q: f64, w: f64) {
        self.z[0] += u[0];
        self.z[1] += u[1];
        self.p += Matrix3::from_diagonal(&Vector3::new(q, q, w));
    }
    fn update(&mut self, grad: [f64; 2], d: f64, y: f64, r: f64) {
        let h = RowVector3::new(grad[0], grad[1], 1.0);
        let s = (h * self.p * h.transpose())[(0, 0)] + r;
        let k = self.p * h.transpose() / s;
        let innov = y - (h * self.z)[(0, 0)] - d;
        self.z += k * innov;
        self.p = (Matrix3::identity() - k * h) * self.p;
    }
}

#[test]
fn offset_recovered_on_a_planar_map_as_the_kalman_filter() {
    // h = 0.3 x + 0.1 y + 50 is exactly bilinear, the prior and noises Gaussian: the
    // linear-Gaussian offset conditional is exact, so the filter's position and offset
    // must be the Kalman filter's up to the grid: the cell-integrated prior and kernel
    // (s²/12 per axis, in the KF's noises below), f32 heights (~3e-5 m) and the
    // Riemann sums of a 2 m grid against σ ≥ 5 m. The position along the gradient and
    // the offset are confounded by each reading (only 0.3x + 0.1y + b is measured): only
    // the Kalman gain's cross terms (the plane's gradient) get the split right.
    let (a, c, d) = (0.3, 0.1, 50.0);
    let dem = Arc::new(analytic_dem(
        move |x, y| a * x + c * y + d,
        0.0,
        0.0,
        6000.0,
        6000.0,
        10.0,
    ));
    let (b0, walk, odo, sig, spacing) = (23.0, 0.2, 2.0, 3.0, 2.0);
    let (st, truth) = steps(
        &dem,
        [3000.0, 3000.0],
        [20.0, 15.0],
        30,
        |t| b0 + 0.05 * t,
        |k| sig * pseudo_normal(k),
    );
    let mut cfg = FilterConfig::default();
    cfg.noise.altimeter_bias = 0.0;
    cfg.noise.altimeter_sigma = sig;
    cfg.noise.odometry_sigma = odo;
    cfg.grid.spacing = spacing;
    cfg.grid.adaptive = false;
    cfg.grid.reacquire = false;
    cfg.altimeter.offset_sigma = 40.0;
    cfg.altimeter.offset_walk = walk;
    let (m0, s0) = ([3015.0, 2990.0], 25.0);
    let prior = Prior {
        mean: m0,
        sigma: [s0, s0],
    };
    let mut f = Filter::new(CpuBackend::new(), dem.clone(), cfg, prior).unwrap();
    let cell = spacing * spacing / 12.0;
    let mut kf = Kf {
        z: Vector3::new(m0[0], m0[1], 0.0),
        p: Matrix3::from_diagonal(&Vector3::new(s0 * s0 + cell, s0 * s0 + cell, 1600.0)),
    };
    let mut worst = [0.0f64; 4];
    for (k, s) in st.iter().enumerate() {
        let e = f.step(s).unwrap();
        if k > 0 {
            kf.predict(s.shift, odo * odo + cell, walk * walk);
        }
        kf.update([a, c], d, s.terrain_height_m.unwrap(), sig * sig);
        let o = e.offset.expect("an offset estimate");
        let dpos = (e.moments.mean[0] - kf.z[0]).hypot(e.moments.mean[1] - kf.z[1]);
        let (kb, ks) = (kf.z[2], kf.p[(2, 2)].sqrt());
        worst[0] = worst[0].max(dpos / kf.p[(0, 0)].max(kf.p[(1, 1)]).sqrt());
        worst[1] = worst[1].max((o.mean_m - kb).abs() / ks);
        worst[2] = worst[2].max((o.sigma_m / ks - 1.0).abs());
        worst[3] = worst[3].max(((e.moments.cov[0][0] / kf.p[(0, 0)]).sqrt() - 1.0).abs());
    }
    eprintln!(
        "OFFSET planar vs KF: worst |Δpos|/σ {:.3}, |Δb|/σ_b {:.3}, σ_b ratio {:.3}, σ_x ratio {:.3}; KF b = {:.2} ± {:.2} (truth {:.2}); truth x {:?}",
        worst[0], worst[1], worst[2], worst[3], kf.z[2], kf.p[(2, 2)].sqrt(), b0 + 0.05 * 29.0, truth[29]
    );
    assert!(worst[0] < 0.05, "position off the KF by {} σ", worst[0]);
    assert!(worst[1] < 0.05, "offset off the KF by {} σ", worst[1]);
    assert!(worst[2] < 0.05, "offset σ off the KF's by {}", worst[2]);
    assert!(worst[3] < 0.05, "position σ off the KF's by {}", worst[3]);
    // The offset is known: well inside the prior's 40 m.
    assert!(kf.p[(2, 2)].sqrt() < 20.0);
}
