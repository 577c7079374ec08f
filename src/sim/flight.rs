//! One simulated flight: truth, sensors, the three navigation solutions.
//!
//! Per camera frame k (times `t_k = k / rate`):
//! - **truth**: a constant-altitude track (straight line from `start_m` along
//!   `heading_deg`, or waypoints) at `speed_mps`; level flight, yaw = track direction;
//! - **radar altimeter**: `agl_k = alt − h(x_k) + bias + N(0, σ²)` with h the DEM;
//! - **camera + VO** (`[camera] model = "points"`, the default; a rendered flight,
//!   `model = "render"`, is flown by the navigator instead: [`crate::sim::nav_flight`]):
//!   the features seen in frames k−1 and k with pixel noise, through the homography VO
//!   of [`crate::vision::odometry`] (attitude chained from the homographies as in the
//!   paper, or from a noisy AHRS), scaled as `[camera] scale` says; its map-frame
//!   displacement `u_k` and covariance. A frame
//!   pair the VO cannot solve (too few features, degenerate geometry) repeats the
//!   previous displacement with a [`VO_FAILED_VARIANCE_M2`] (100 m²) per-axis
//!   covariance and is counted (any other VO error stops the flight: it is a bug or a
//!   bad configuration);
//! - **initial fix**: `x̂_0 = x_0 + (σx·z1, σy·z2)`, z standard normal, σ the
//!   `[filter.prior]` sigmas: the position the navigators are given at the start;
//! - **vision only**: `x̂_k = x̂_0 + Σ u_i`, from the fix (`[baselines] start = "fix"`,
//!   the default) or from the true start x_0 (`"truth"`: drift only);
//! - **pure INS**: truth + the error of [`crate::sim::ins`] at 100 Hz, plus the fix's
//!   error `x̂_0 − x_0` when the baselines start at the fix;
//! - **TRN**: the point-mass filter driven by `u_k` (process noise: the VO covariance
//!   plus `filter.noise.odometry_sigma²·I` for the terrain-model error) and updated by
//!   the measured terrain height `alt − (agl − bias)`, from a Gaussian prior with mean
//!   x̂_0 and the `[filter.prior]` sigmas (whatever `[baselines] start` says).
//!
//! Random draws come from one ChaCha8 generator per run, seeded from the Monte Carlo
//! seed and the run index ([`run_seed`]); each sensor gets its own sub-stream
//! ([`Streams`]), so a run is reproducible on any machine and in any thread order.
//!
//! What a flight needs of its scenario (track, camera, VO options, renderer) is
//! resolved once into a [`FlightPlan`] ([`crate::sim::plan`]); [`simulate`] builds one
//! for a single flight, a Monte Carlo builds one for all its runs.

use crate::error::Result;
use crate::pmf::backend::cpu::CpuBackend;
use crate::pmf::backend::Backend;
use crate::pmf::filter::{Estimate, StageTimes};
use crate::report::pcrb;
use crate::sensor_log::LogRow;
pub use crate::sim::plan::{
    camera_poses, frontend_options, headings, point_vo_options, rendered_vo_options, renderer,
    run_seed, scenario_camera, texture, truth_track, FlightPlan, Streams, MIN_CLEARANCE_M,
    MIN_PIXEL_SIGMA_PX, VO_FAILED_VARIANCE_M2,
};
use crate::sim::scenario::{AttitudeSource, Scenario, Terrain, VoScale};
pub use crate::sim::sensors::{ahrs_reading, frame_noise_seed, ins_track, start, Flight, Start};
use crate::terrain::plane::fit_plane;
use crate::terrain::Dem;
use crate::vision::camera::CameraPose;
use crate::vision::dead_reckoning::VisualOdometry;
use crate::vision::features::{FeatureField, World};
use crate::vision::odometry::{Displacement, GroundPlane};
use crate::vision::VisionError;
use nalgebra::{Matrix3, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// What [`CameraRun::fly`] measured: the sensor log, the vision-only track, the pairs
/// the VO could not solve and the AHRS readings of every frame.
struct Flown {
    log: Vec<LogRow>,
    vo_track: Vec<[f64; 2]>,
    vo_failures: usize,
    ahrs: Vec<Matrix3<f64>>,
}

/// The plane that best fits the DEM over the footprint of a level nadir camera at
/// `pos` (map, m) and altitude `alt` (m) with yaw `yaw` (rad, clockwise from north):
/// the plane `N·X = d` of the homography `H = R + T·Nᵀ/d` that the VO's `T/d` is
/// relative to, as a map-frame normal (towards the ground) and the camera's
/// perpendicular distance.
///
/// The footprint is the ground rectangle `±(alt − h)·tan(fov/2)` (horizontal and
/// vertical half-angles), h the height below, refined once with the plane's height at
/// the nadir point. The DEM is sampled 9×9 over it and the plane
/// `z = z₀ + g_a·a + g_b·b` (a across, b along track, metres from the nadir point)
/// fitted by least squares; in map axes its gradient is
/// `g_x = g_a·cos ψ + g_b·sin ψ`, `g_y = −g_a·sin ψ + g_b·cos ψ`, its normal towards the
/// ground `(g_x, g_y, −1)/√(1 + g²)` and the distance `(alt − z₀)/√(1 + g²)`. Over a
/// tilted footprint a level plane at the vertical range `alt − z₀` would make every
/// step too long by 1/cos(tilt) (0.4 % at 5°) and bias its direction.
///
/// `None` when fewer than 3 samples have a height or the camera is not above the
/// plane; a level plane at the mean height when the samples do not span the rectangle.
pub fn footprint_plane(
    dem: &Dem,
    pos: [f64; 2],
    alt: f64,
    yaw: f64,
    tan_h: f64,
    tan_v: f64,
) -> Option<GroundPlane> {
    let (s, c) = yaw.sin_cos();
    let mut z0 = dem.height_at(pos[0], pos[1]);
    let mut slope = (0.0, 0.0);
    for _ in 0..2 {
        if !z0.is_finite() {
            return None;
        }
        let r = (alt - z0).max(1.0);
        let (hw, hh) = (r * tan_h, r * tan_v);
        let mut samples = Vec::with_capacity(81);
        for i in 0..9 {
            for j in 0..9 {
                // Across-track a, along-track b; heading (s, c) is the along-track axis.
                let a = (i as f64 / 4.0 - 1.0) * hw;
                let b = (j as f64 / 4.0 - 1.0) * hh;
                let v = dem.height_at(pos[0] + a * c + b * s, pos[1] - a * s + b * c);
                if v.is_finite() {
                    samples.push((a, b, v));
                }
            }
        }
        (z0, slope) = fit_plane(&samples);
    }
    let (ga, gb) = slope;
    let (gx, gy) = (ga * c + gb * s, -ga * s + gb * c);
    let norm = (1.0 + gx * gx + gy * gy).sqrt();
    let distance_m = (alt - z0) / norm;
    (distance_m.is_finite() && distance_m > 0.0).then(|| GroundPlane {
        normal_map: Vector3::new(gx, gy, -1.0) / norm,
        distance_m,
    })
}

/// What the VO scales a frame pair's `T/d` with.
enum Ground<'a> {
    /// Level ground at this vertical range below camera 1 (m).
    Range(f64),
    /// A plane known from the DEM.
    Plane(GroundPlane),
    /// Per-feature depths from the DEM seen from this camera-1 position.
    Terrain(crate::vision::terrain_vo::TerrainView<'a>),
}

impl Ground<'_> {
    /// Steps the VO by the pair `p0 ↔ p1` over this ground.
    fn step(
        &self,
        vo: &mut VisualOdometry,
        p0: &[nalgebra::Vector2<f64>],
        p1: &[nalgebra::Vector2<f64>],
        k: &crate::vision::camera::Intrinsics,
        ahrs: Option<(Matrix3<f64>, Matrix3<f64>)>,
    ) -> std::result::Result<Displacement, VisionError> {
        match self {
            Ground::Range(h) => vo.step(p0, p1, k, *h, ahrs),
            Ground::Plane(p) => vo.step_on_plane(p0, p1, k, p, ahrs),
            Ground::Terrain(view) => vo.step_with_terrain(p0, p1, k, view, ahrs),
        }
    }
}

/// Simulates the sensors of run `seed` (see the module docs); a rendered flight is
/// flown by the navigator on the CPU backend ([`crate::sim::nav_flight::fly`]), its
/// sensor log holding the navigator's VO steps.
pub fn simulate(scn: &Scenario, terrain: &Terrain, seed: u64) -> Result<Flight> {
    let plan = FlightPlan::new(scn, terrain)?;
    match plan.render {
        Some(_) => Ok(crate::sim::nav_flight::fly(&plan, seed, CpuBackend::new())?.flight),
        None => simulate_points(&plan, seed),
    }
}

/// Simulates run `seed` of a point-model plan (module docs).
pub fn simulate_points(plan: &FlightPlan, seed: u64) -> Result<Flight> {
    let mut rng = Streams::new(seed);
    let s = start(plan, &mut rng)?;
    let camera = CameraRun::new(plan, &s.agl, &mut rng)?;
    let mut flown = camera.fly(s.start_err, &mut rng)?;
    plan.scn
        .faults
        .apply(&plan.terrain.dem, &mut flown.log, seed);
    Ok(Flight {
        prior_mean: s.fix,
        times: plan.times.clone(),
        truth: plan.truth.clone(),
        ins: ins_track(plan, s.start_err, &mut rng),
        vo: flown.vo_track,
        log: flown.log,
        vo_failures: flown.vo_failures,
        ahrs: flown.ahrs,
    })
}

/// The camera, the feature world and the altimeter readings of one point-model flight.
struct CameraRun<'a> {
    plan: &'a FlightPlan<'a>,
    /// The radar altimeter's readings, one per frame.
    agl: &'a [f64],
    world: World<'a>,
}

impl<'a> CameraRun<'a> {
    fn new(plan: &'a FlightPlan<'a>, agl: &'a [f64], rng: &mut Streams) -> Result<CameraRun<'a>> {
        let cam = &plan.scn.camera;
        let field = FeatureField::new(
            rng.features.random::<u64>(),
            cam.feature_density_per_km2 * 1e-6,
            FeatureField::DEFAULT_TILE_M,
        )?;
        let world = World::new(&plan.terrain.dem, field)?;
        Ok(CameraRun { plan, agl, world })
    }

    /// The ground the VO scales T/d with at frame k (see `VoScale`): the altimeter's
    /// range below (level ground), per-feature DEM depths from the VO's position, or
    /// the plane fitted to the DEM over the footprint (the altimeter's range when the
    /// footprint has no heights).
    fn ground(&self, vo: &VisualOdometry, k: usize) -> Ground<'_> {
        let (plan, cam) = (self.plan, &self.plan.scn.camera);
        let range = Ground::Range(self.agl[k] - plan.scn.altimeter.bias_m);
        match cam.scale {
            VoScale::Altimeter => range,
            VoScale::Depth => Ground::Terrain(crate::vision::terrain_vo::TerrainView {
                dem: &plan.terrain.dem,
                camera_map: Vector3::new(vo.position.x, vo.position.y, plan.alt),
            }),
            VoScale::Footprint => {
                let i = &plan.camera.intrinsics;
                footprint_plane(
                    &plan.terrain.dem,
                    [vo.position.x, vo.position.y],
                    plan.alt,
                    plan.yaw[k],
                    0.5 * cam.width_px as f64 / i.a,
                    0.5 * cam.height_px as f64 / i.b,
                )
                .map_or(range, Ground::Plane)
            }
        }
    }

    /// Flies the VO over every frame pair: the sensor log, the vision-only track
    /// (shifted by `start_err`), the number of pairs it could not solve and the AHRS
    /// readings.
    ///
    /// The VO integrates from the true start; the vision-only baseline is this track
    /// shifted by `start_err`. With `scale = "footprint"` the DEM footprint is
    /// therefore looked up at the VO's drift-only position, standing in for the
    /// TRN-aided position a real system would look it up at (both within metres of the
    /// truth once the TRN has converged; the fix error itself, ~100 m, would bias the
    /// scale over rough relief).
    fn fly(&self, start_err: [f64; 2], rng: &mut Streams) -> Result<Flown> {
        let plan = self.plan;
        let scn = plan.scn;
        let ahrs_sigma = scn.attitude.ahrs_sigma_deg.to_radians();
        let p0 = plan.pose(0);
        let mut vo = VisualOdometry::new(p0.position, p0.r_map_from_cam, plan.point_vo);
        let failed_cov = [[VO_FAILED_VARIANCE_M2, 0.0], [0.0, VO_FAILED_VARIANCE_M2]];
        let truth = &plan.truth;
        let mut log = Vec::with_capacity(truth.len());
        let mut vo_track = vec![[truth[0][0] + start_err[0], truth[0][1] + start_err[1]]];
        let mut vo_failures = 0;
        let mut last: ([f64; 2], [[f64; 2]; 2]) = ([0.0, 0.0], failed_cov);
        let mut ahrs_prev = ahrs_reading(&p0.r_map_from_cam, ahrs_sigma, &mut rng.ahrs);
        let mut ahrs_track = vec![ahrs_prev];
        for (k, true_k) in truth.iter().enumerate() {
            let (dx, dy, q) = if k == 0 {
                (0.0, 0.0, [[0.0, 0.0], [0.0, 0.0]])
            } else {
                let pb = plan.pose(k);
                let ahrs_next = ahrs_reading(&pb.r_map_from_cam, ahrs_sigma, &mut rng.ahrs);
                let ahrs = match scn.attitude.source {
                    AttitudeSource::Ahrs => Some((ahrs_prev, ahrs_next)),
                    AttitudeSource::Homography => None,
                };
                ahrs_prev = ahrs_next;
                ahrs_track.push(ahrs_next);
                match self.step_pair(k, &pb, &mut vo, ahrs, &mut rng.pixels) {
                    Ok(d) => {
                        let c = d.cov_map;
                        last = (
                            [d.delta_map.x, d.delta_map.y],
                            [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]],
                        );
                    }
                    Err(e) if e.is_degenerate_pair() => {
                        vo_failures += 1;
                        // Dead-reckon the VO on the repeated displacement too.
                        vo.position += Vector3::new(last.0[0], last.0[1], 0.0);
                        last.1 = failed_cov;
                    }
                    Err(e) => return Err(e.into()),
                }
                vo_track.push([vo.position.x + start_err[0], vo.position.y + start_err[1]]);
                (last.0[0], last.0[1], last.1)
            };
            log.push(LogRow {
                line: k + 2,
                t: plan.times[k],
                dx,
                dy,
                alt: plan.alt,
                agl: Some(self.agl[k]),
                truth: Some(*true_k),
                q: Some(q),
            });
        }
        Ok(Flown {
            log,
            vo_track,
            vo_failures,
            ahrs: ahrs_track,
        })
    }

    /// Measures the frame pair `k−1 → k` (camera k at `pose`) in the feature world,
    /// with pixel noise from `pixels`, and steps the VO by it over the ground of frame
    /// k−1.
    fn step_pair(
        &self,
        k: usize,
        pose: &CameraPose,
        vo: &mut VisualOdometry,
        ahrs: Option<(Matrix3<f64>, Matrix3<f64>)>,
        pixels: &mut ChaCha8Rng,
    ) -> std::result::Result<Displacement, VisionError> {
        let ground = self.ground(vo, k - 1);
        let plan = self.plan;
        self.world
            .observe_pair(
                &plan.camera,
                &plan.pose(k - 1),
                pose,
                plan.scn.camera.pixel_sigma_px,
                pixels,
            )
            .and_then(|obs| ground.step(vo, &obs.p0, &obs.p1, &plan.camera.intrinsics, ahrs))
    }
}

/// Runs the TRN filter over a simulated flight.
pub fn filter<B: Backend>(
    scn: &Scenario,
    terrain: &Terrain,
    flight: &Flight,
    backend: B,
) -> Result<Vec<Estimate>> {
    filter_timed(scn, terrain, flight, backend).map(|(e, _)| e)
}

/// [`filter`], also returning the time spent in each filter stage.
pub fn filter_timed<B: Backend>(
    scn: &Scenario,
    terrain: &Terrain,
    flight: &Flight,
    backend: B,
) -> Result<(Vec<Estimate>, StageTimes)> {
    crate::pmf::replay::run_timed(
        backend,
        terrain.dem.clone(),
        scn.filter.tuning(),
        scn.filter.prior.at(flight.prior_mean),
        &flight.log,
    )
}

/// The PCRB RMS radius along the flight's true track (see [`pcrb`]), with the filter's
/// process noise (VO covariance, odometry floor, spacing²/12 of the kernel) and
/// measurement σ: the bound for the filter's own model.
pub fn bound(scn: &Scenario, terrain: &Terrain, flight: &Flight) -> Vec<f64> {
    // The filter's process noise: VO covariance + odometry floor + the cell-integrated
    // kernel's spacing²/12 per axis (an adaptive grid runs at its finest spacing once
    // converged: σ/sigma_cells, clamped to min_spacing).
    let g = &scn.filter.grid;
    let spacing = if g.adaptive { g.min_spacing } else { g.spacing };
    let s2 = scn.filter.noise.odometry_sigma.powi(2) + spacing.powi(2) / 12.0;
    bound_with(
        scn,
        terrain,
        flight,
        s2,
        scn.filter.noise.measurement_sigma(),
    )
}

/// The PCRB RMS radius along the true track with the sensors' own noise: the VO's
/// reported per-step covariance alone and the altimeter's σ, no model-error floor and
/// no grid. It bounds any estimator whose odometry errs as the VO reports, so it is the
/// limit the sensors and the map set; it omits the relief-induced VO error the VO does
/// not report, so over rough relief it is optimistic.
pub fn sensor_bound(scn: &Scenario, terrain: &Terrain, flight: &Flight) -> Vec<f64> {
    bound_with(scn, terrain, flight, 0.0, scn.altimeter.sigma_m)
}

fn bound_with(
    scn: &Scenario,
    terrain: &Terrain,
    flight: &Flight,
    extra_q: f64,
    sigma_m: f64,
) -> Vec<f64> {
    let q: Vec<[[f64; 2]; 2]> = flight
        .log
        .iter()
        .map(|r| {
            let c = r.q.unwrap_or([[0.0; 2]; 2]);
            [[c[0][0] + extra_q, c[0][1]], [c[1][0], c[1][1] + extra_q]]
        })
        .collect();
    let p = &scn.filter.prior;
    pcrb::pcrb_rms(
        &terrain.dem,
        &flight.truth,
        &vec![true; flight.truth.len()],
        [[p.sigma_x.powi(2), 0.0], [0.0, p.sigma_y.powi(2)]],
        &q,
        sigma_m,
    )
}
