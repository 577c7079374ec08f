//! The navigator ([`vtrn::nav::navigator`]) fed from memory: rendered frames of the
//! rough synthetic scenario (paper-rough-render, shortened to 26 frames) with their
//! camera attitudes, the altitude and a noisy altimeter; the DEM-depth VO and its
//! covariance, the plane fallback off the map, a featureless frame, and bad input.

use nalgebra::{Matrix2, Matrix3, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::sync::OnceLock;
use vtrn::nav::navigator::{NavOptions, NavStatus, NavStep, Navigator, VoMethod};
use vtrn::pmf::backend::cpu::CpuBackend;
use vtrn::pmf::Flags;
use vtrn::sim::flight::{ahrs_reading, frontend_options, run_seed};
use vtrn::sim::run_camera::RunCamera;
use vtrn::sim::scenario::{Scenario, Terrain};
use vtrn::vision::camera_file::CameraModel;
use vtrn::vision::image::Gray;

/// Frames of the rendered flight (1 Hz, 30 m a frame).
const FRAMES: usize = 26;

/// A rendered flight in memory: the frames, the true track and camera attitudes, the
/// altitude and the altimeter's readings (true height above ground + the scenario's
/// bias and seeded N(0, σ²) noise).
struct Flight {
    scn: Scenario,
    terrain: Terrain,
    camera: CameraModel,
    frames: Vec<Gray>,
    truth: Vec<[f64; 2]>,
    attitude: Vec<Matrix3<f64>>,
    alt: f64,
    agl: Vec<f64>,
}

fn flight() -> &'static Flight {
    static F: OnceLock<Flight> = OnceLock::new();
    F.get_or_init(|| {
        let path = crate::common::root().join("scenarios/paper-rough-render.toml");
        let mut scn = Scenario::load(&path).unwrap();
        scn.trajectory.duration_s = (FRAMES - 1) as f64;
        let terrain = scn.terrain().unwrap();
        let cam = RunCamera::new(&scn, &terrain, run_seed(1, 0)).unwrap();
        assert_eq!(cam.poses.len(), FRAMES);
        let truth: Vec<[f64; 2]> = cam
            .poses
            .iter()
            .map(|p| [p.position.x, p.position.y])
            .collect();
        let alt = cam.poses[0].position.z;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (bias, sigma) = (scn.altimeter.bias_m, scn.altimeter.sigma_m);
        let agl = truth
            .iter()
            .map(|p| {
                let z: f64 = StandardNormal.sample(&mut rng);
                alt - terrain.dem.height_at(p[0], p[1]) + bias + sigma * z
            })
            .collect();
        Flight {
            camera: CameraModel {
                pinhole: *cam.renderer.camera(),
                distortion: Default::default(),
                mount: Default::default(),
            },
            frames: (0..FRAMES).map(|k| cam.frame(k)).collect(),
            attitude: cam.poses.iter().map(|p| p.r_map_from_cam).collect(),
            scn,
            terrain,
            truth,
            alt,
            agl,
        }
    })
}

/// The prior's offset from the true start (m): 78 m.
const PRIOR_OFFSET_M: [f64; 2] = [60.0, -50.0];

/// The navigator of the flight with the prior mean at `prior` (map, m), the
/// scenario's prior sigmas, filter and front end, and `opts` otherwise.
fn navigator(f: &Flight, prior: [f64; 2], opts: NavOptions) -> Navigator<CpuBackend> {
    let opts = NavOptions {
        frontend: frontend_options(&f.scn),
        altimeter_sigma_m: f.scn.altimeter.sigma_m,
        ..opts
    };
    let prior = f.scn.filter.prior.at(prior);
    let (dem, cfg) = (f.terrain.dem.clone(), f.scn.filter.tuning());
    Navigator::new(CpuBackend::new(), dem, cfg, prior, f.camera, opts).unwrap()
}

/// The navigator from the prior 78 m off the true start.
fn offset_navigator(f: &Flight, opts: NavOptions) -> Navigator<CpuBackend> {
    let t0 = f.truth[0];
    navigator(
        f,
        [t0[0] + PRIOR_OFFSET_M[0], t0[1] + PRIOR_OFFSET_M[1]],
        opts,
    )
}

/// Frame `k` at `t = k` s with the attitude `r`, the altitude and the altimeter pushed
/// first.
fn push(
    nav: &mut Navigator<CpuBackend>,
    f: &Flight,
    k: usize,
    r: Matrix3<f64>,
    frame: Gray,
) -> NavStep {
    let t = k as f64;
    nav.push_attitude(t, r).unwrap();
    nav.push_altitude(t, f.alt).unwrap();
    nav.push_altimeter(t, f.agl[k]).unwrap();
    nav.push_frame(t, frame).unwrap()
}

fn error_m(e: [f64; 2], t: [f64; 2]) -> f64 {
    (e[0] - t[0]).hypot(e[1] - t[1])
}

/// The true displacement from frame `a` to frame `b`.
fn true_step(f: &Flight, a: usize, b: usize) -> [f64; 2] {
    [f.truth[b][0] - f.truth[a][0], f.truth[b][1] - f.truth[a][1]]
}

/// The VO's normalised squared error at frame k: its step against the true
/// displacement, weighted by its reported covariance.
fn vo_nees(s: &NavStep, f: &Flight, k: usize) -> f64 {
    let vo = s.vo.unwrap();
    let t = true_step(f, k - 1, k);
    let d = Vector2::new(vo.delta_map[0] - t[0], vo.delta_map[1] - t[1]);
    let c = vo.cov_map;
    let p = Matrix2::new(c[0][0], c[0][1], c[1][0], c[1][1]);
    (d.transpose() * p.try_inverse().unwrap() * d)[(0, 0)]
}

/// The whole flight through a navigator with the attitudes `att`: every frame's step,
/// each checked finite, with status Ok and (after frame 0) a terrain step.
fn fly_terrain(nav: &mut Navigator<CpuBackend>, f: &Flight, att: &[Matrix3<f64>]) -> Vec<NavStep> {
    (0..FRAMES)
        .map(|k| {
            let s = push(nav, f, k, att[k], f.frames[k].clone());
            let m = s.estimate.moments;
            assert!(m
                .mean
                .iter()
                .chain(m.cov.iter().flatten())
                .all(|v| v.is_finite()));
            assert_eq!(s.status, NavStatus::Ok, "frame {k}: {s:?}");
            if k > 0 {
                assert_eq!(s.vo.unwrap().method, VoMethod::Terrain, "frame {k}: {s:?}");
            }
            s
        })
        .collect()
}

/// Mean VO NEES over the steps `ks`.
fn mean_nees(steps: &[NavStep], f: &Flight, ks: std::ops::Range<usize>) -> f64 {
    let n: Vec<f64> = ks.map(|k| vo_nees(&steps[k], f, k)).collect();
    n.iter().sum::<f64>() / n.len() as f64
}

/// Over the rough relief with the true attitudes and the prior 78 m off, every pair
/// is solved with DEM depths at the filter's estimate and the filter converges
/// (measured: 2.1 m at the end of 25 steps; bound 5 m). Each step errs by a few
/// centimetres (measured ≤ 0.19 m while the filter is 50 m off, 0.02–0.04 m once it
/// has converged; bound 0.3 m).
///
/// The VO's NEES is measured, not bounded, here: 3.0 over the first five steps, where
/// the position term `J P Jᵀ` (a posterior σ of 40–90 m) dominates the covariance and
/// the error, and 25 over all 25. Once the filter has converged the error left is the
/// front end's: with the exact flow of the same corners the solve errs by < 1e-4 m,
/// while the tracked correspondences carry a common-mode bias of 0.003–0.012 px
/// (mostly across track), which no residual can show (their RMS of 0.08 px over 1000
/// inliers gives σ ≈ 0.005 m against errors of 0.01–0.03 m). The AHRS noise of a real
/// attitude source is 20 times larger (next test).
#[test]
fn rendered_flight_over_relief_converges_with_terrain_depths() {
    let f = flight();
    let mut nav = offset_navigator(f, NavOptions::default());
    let steps = fly_terrain(&mut nav, f, &f.attitude);
    let end = error_m(steps[FRAMES - 1].estimate.moments.mean, f.truth[FRAMES - 1]);
    for (k, s) in steps.iter().enumerate().skip(1) {
        let vo = s.vo.unwrap();
        let e = error_m(vo.delta_map, true_step(f, k - 1, k));
        assert!(e < 0.3, "frame {k}: VO error {e} m");
        assert!(vo.inliers > 500, "frame {k}: {vo:?}");
    }
    let (early, all) = (mean_nees(&steps, f, 1..6), mean_nees(&steps, f, 1..FRAMES));
    eprintln!("true attitudes: terminal error {end:.2} m; VO NEES mean {early:.2} (steps 1–5), {all:.2} (all)");
    assert!(end < 5.0, "terminal error {end} m");
    assert_eq!(nav.buffered(), [2, 1, 1], "the sample buffers are pruned");
}

/// With the scenario's AHRS (0.01° per frame and axis, seeded) as the attitude source
/// and `ahrs_sigma_deg` set to it, the VO's reported covariance matches its error: the
/// mean NEES over the 25 steps lies in [1, 3] (2 is consistent for two axes;
/// measured 1.5), and the filter still converges (measured 3.0 m; bound 5 m).
#[test]
fn rendered_flight_vo_covariance_is_consistent_with_ahrs_noise() {
    let f = flight();
    let sigma_deg = f.scn.attitude.ahrs_sigma_deg;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let att: Vec<Matrix3<f64>> = f
        .attitude
        .iter()
        .map(|r| ahrs_reading(r, sigma_deg.to_radians(), &mut rng))
        .collect();
    let opts = NavOptions {
        ahrs_sigma_deg: sigma_deg,
        ..NavOptions::default()
    };
    let mut nav = offset_navigator(f, opts);
    let steps = fly_terrain(&mut nav, f, &att);
    let nees = mean_nees(&steps, f, 1..FRAMES);
    let end = error_m(steps[FRAMES - 1].estimate.moments.mean, f.truth[FRAMES - 1]);
    eprintln!("AHRS {sigma_deg}°: terminal error {end:.2} m; VO NEES mean {nees:.2}");
    assert!((1.0..=3.0).contains(&nees), "VO NEES mean {nees}");
    assert!(end < 5.0, "terminal error {end} m");
    for s in &steps[1..] {
        let vo = s.vo.unwrap();
        assert!(
            vo.q_map[0][0] < vo.cov_map[0][0],
            "the filter's q leaves the attitude term out: {vo:?}"
        );
    }
}

/// With the prior 6 km off the map (the filter's position, where the depths are cast
/// from, has no terrain), the DEM-depth solve finds no depths and every step falls
/// back to the plane at the altimeter's range: status Ok, finite, and the estimate
/// dead-reckons by the plane's steps (every update finds no terrain and is skipped),
/// which over this relief err by up to a metre per 30 m step (measured 0.09–0.76 m,
/// against a reported σ of 0.04–0.08 m: the plane's parallax is not in its covariance;
/// bound 2 m).
#[test]
fn off_the_map_the_vo_falls_back_to_the_plane() {
    let f = flight();
    let (xa, xb, _, _) = f.terrain.dem.map_extent();
    let start = [xb + 6000.0, f.truth[0][1]];
    assert!(start[0] > xa);
    let mut nav = navigator(f, start, NavOptions::default());
    let n = 6;
    for k in 0..n {
        let s = push(&mut nav, f, k, f.attitude[k], f.frames[k].clone());
        assert_eq!(s.status, NavStatus::Ok, "frame {k}: {s:?}");
        let m = s.estimate.moments;
        assert!(
            m.mean
                .iter()
                .chain(m.cov.iter().flatten())
                .all(|v| v.is_finite()),
            "{s:?}"
        );
        assert!(
            s.estimate.flags.contains(Flags::UPDATE_SKIPPED),
            "frame {k}: {s:?}"
        );
        if k > 0 {
            let vo = s.vo.unwrap();
            assert_eq!(vo.method, VoMethod::Plane, "frame {k}: {vo:?}");
            let e = error_m(vo.delta_map, true_step(f, k - 1, k));
            eprintln!(
                "plane step {k}: error {e:.3} m, σ {:.3} {:.3} m",
                vo.cov_map[0][0].sqrt(),
                vo.cov_map[1][1].sqrt()
            );
            assert!(e < 2.0, "frame {k}: plane step error {e} m");
        }
    }
}

/// A blank frame (no corners) in the middle: that frame's status is VoFailed
/// (featureless) with the last step repeated at the failed variance, the estimate stays
/// finite, and the next frame is associated with the last frame before the blank one:
/// its terrain step takes back the repeated guess, so the two shifts add up to the
/// true two-frame displacement (blank frame 12, the filter converged to a few metres:
/// measured within 0.04 m; bound 0.3 m).
#[test]
fn a_blank_frame_is_repeated_and_bridged() {
    let f = flight();
    let mut nav = offset_navigator(f, NavOptions::default());
    let blank = 12;
    let mut steps = Vec::new();
    for k in 0..blank + 3 {
        let frame = if k == blank {
            Gray::filled(f.frames[k].width, f.frames[k].height, 0.5)
        } else {
            f.frames[k].clone()
        };
        steps.push(push(&mut nav, f, k, f.attitude[k], frame));
        let m = steps[k].estimate.moments;
        assert!(m
            .mean
            .iter()
            .chain(m.cov.iter().flatten())
            .all(|v| v.is_finite()));
    }
    let (prev, failed, next) = (
        steps[blank - 1].vo.unwrap(),
        &steps[blank],
        &steps[blank + 1],
    );
    assert_eq!(
        failed.status,
        NavStatus::VoFailed("featureless"),
        "{failed:?}"
    );
    let vo = failed.vo.unwrap();
    assert_eq!(vo.method, VoMethod::Repeated);
    assert_eq!(vo.cov_map, [[100.0, 0.0], [0.0, 100.0]]);
    assert!(
        error_m(vo.delta_map, prev.delta_map) < 1e-9,
        "the last step, repeated: {vo:?}"
    );
    assert_eq!(next.status, NavStatus::Ok, "{next:?}");
    let vn = next.vo.unwrap();
    assert_eq!(vn.method, VoMethod::Terrain);
    let sum = [
        vo.delta_map[0] + vn.delta_map[0],
        vo.delta_map[1] + vn.delta_map[1],
    ];
    let e = error_m(sum, true_step(f, blank - 1, blank + 1));
    eprintln!(
        "bridged over the blank frame: two-step error {e:.3} m, σ {:.3} {:.3} m",
        vn.cov_map[0][0].sqrt(),
        vn.cov_map[1][1].sqrt()
    );
    assert!(e < 0.3, "{e} m");
    assert_eq!(steps[blank + 2].status, NavStatus::Ok);
}

/// The message of an error, for the checks below.
fn message<T: std::fmt::Debug>(r: vtrn::Result<T>) -> String {
    r.unwrap_err().to_string()
}

/// Samples of each kind out of time order, a frame of the wrong size, a non-rotation,
/// readings out of range and invalid options: errors naming what is wrong (the kind and
/// both times, both sizes, the field), no panic, and the navigator carries on.
#[test]
fn bad_input_is_refused_with_what_and_when() {
    let f = flight();
    let mut nav = navigator(f, f.truth[0], NavOptions::default());
    push(&mut nav, f, 0, f.attitude[0], f.frames[0].clone());
    let r = f.attitude[1];
    for (kind, e) in [
        ("attitude", message(nav.push_attitude(0.0, r))),
        ("altimeter", message(nav.push_altimeter(0.0, 2000.0))),
        ("altitude", message(nav.push_altitude(-1.0, 2000.0))),
        ("frame", message(nav.push_frame(0.0, f.frames[1].clone()))),
    ] {
        assert!(e.contains(kind) && e.contains("at t = 0 s"), "{kind}: {e}");
    }
    let e = message(nav.push_altitude(-1.0, 2000.0));
    assert!(e.contains("t = -1 s") && e.contains("t = 0 s"), "{e}");
    let e = message(nav.push_frame(1.0, Gray::filled(320, 240, 0.5)));
    assert!(e.contains("320×240") && e.contains("640×480"), "{e}");
    assert!(message(nav.push_attitude(1.0, r * 1.01)).contains("not a rotation"));
    assert!(message(nav.push_altimeter(1.0, f64::NAN)).contains("altimeter"));
    assert!(message(nav.push_altitude(1.0, f64::INFINITY)).contains("altitude"));
    assert!(message(nav.push_attitude(f64::NAN, r)).contains("finite"));
    // Nothing refused was kept: frame 1 goes through as if the errors never happened.
    let s = push(&mut nav, f, 1, r, f.frames[1].clone());
    assert_eq!(
        (s.status, s.vo.unwrap().method),
        (NavStatus::Ok, VoMethod::Terrain)
    );
    let bad = NavOptions {
        ransac_px: 0.0,
        ..NavOptions::default()
    };
    let e = message(bad.validate());
    assert!(e.contains("ransac_px"), "{e}");
    for o in [
        NavOptions {
            min_inliers: 4,
            ..NavOptions::default()
        },
        NavOptions {
            sample_window_s: -1.0,
            ..NavOptions::default()
        },
        NavOptions {
            failed_variance_m2: f64::NAN,
            ..NavOptions::default()
        },
        NavOptions {
            pixel_sigma_px: Some(0.0),
            ..NavOptions::default()
        },
    ] {
        assert!(o.validate().is_err(), "{o:?}");
    }
}

/// Frames before any attitude: status NoAttitude, the filter still steps (the first
/// frame applies the prior and the update, the next repeats a zero step: no velocity
/// is known yet) and stays finite; once both frames of a pair have attitudes the VO
/// measures again. A frame with no altimeter reading within the window is NoAltimeter
/// and its update is skipped (flag `no_measurement`, no log-evidence); likewise
/// NoAltitude; the VO of those frames still runs.
#[test]
fn missing_samples_are_a_per_frame_status() {
    let f = flight();
    let mut nav = navigator(f, f.truth[0], NavOptions::default());
    let readings = |nav: &mut Navigator<CpuBackend>, k: usize| {
        nav.push_altitude(k as f64, f.alt).unwrap();
        nav.push_altimeter(k as f64, f.agl[k]).unwrap();
    };
    readings(&mut nav, 0);
    let s0 = nav.push_frame(0.0, f.frames[0].clone()).unwrap();
    assert_eq!(s0.status, NavStatus::NoAttitude, "{s0:?}");
    assert!(s0.estimate.log_evidence.is_some());
    // Frame 1 has an attitude, frame 0 (1 s before, beyond the 0.5 s hold) has none.
    nav.push_attitude(1.0, f.attitude[1]).unwrap();
    readings(&mut nav, 1);
    let s1 = nav.push_frame(1.0, f.frames[1].clone()).unwrap();
    assert_eq!(s1.status, NavStatus::NoAttitude, "{s1:?}");
    let vo = s1.vo.unwrap();
    assert_eq!((vo.method, vo.delta_map), (VoMethod::Repeated, [0.0, 0.0]));
    assert!(s1.estimate.moments.mean.iter().all(|v| v.is_finite()));
    let s2 = push(&mut nav, f, 2, f.attitude[2], f.frames[2].clone());
    assert_eq!(
        (s2.status, s2.vo.unwrap().method),
        (NavStatus::Ok, VoMethod::Terrain)
    );
    // Frame 3: the altimeter's nearest reading is 0.7 s away, beyond the window.
    nav.push_attitude(3.0, f.attitude[3]).unwrap();
    nav.push_altitude(3.0, f.alt).unwrap();
    nav.push_altimeter(3.7, f.agl[3]).unwrap();
    let s3 = nav.push_frame(3.0, f.frames[3].clone()).unwrap();
    assert_eq!(s3.status, NavStatus::NoAltimeter, "{s3:?}");
    assert!(
        s3.estimate.flags.contains(Flags::NO_MEASUREMENT) && s3.estimate.log_evidence.is_none()
    );
    assert_eq!(s3.vo.unwrap().method, VoMethod::Terrain);
    // Frame 4: the altimeter reading at 3.7 s is within 0.5 s; no altitude.
    nav.push_attitude(4.0, f.attitude[4]).unwrap();
    let s4 = nav.push_frame(4.0, f.frames[4].clone()).unwrap();
    assert_eq!(s4.status, NavStatus::NoAltitude, "{s4:?}");
    assert!(s4.estimate.flags.contains(Flags::NO_MEASUREMENT));
    let s5 = push(&mut nav, f, 5, f.attitude[5], f.frames[5].clone());
    assert_eq!(s5.status, NavStatus::Ok, "{s5:?}");
    assert!(s5.estimate.log_evidence.is_some());
}
