//! One simulated flight: truth, sensors, the three navigation solutions.
//!
//! Per camera frame k (times `t_k = k / rate`):
//! - **truth**: a constant-altitude track (straight line from `start_m` along
//!   `heading_deg`, or waypoints) at `speed_mps`; level flight, yaw = track direction;
//! - **radar altimeter**: `agl_k = alt − h(x_k) + bias + N(0, σ²)` with h the DEM;
//! - **camera + VO**: with `[camera] model = "points"` (default), the features seen in
//!   frames k−1 and k with pixel noise; with `model = "render"`, frames k−1 and k
//!   rendered from the DEM at the true poses ([`crate::sim::frames`]) and associated
//!   by the image front end ([`crate::vision::frontend`], at most `max_corners`
//!   corners, seeded with the previous pair's homography), then MSAC at 2 px and the
//!   pixel noise estimated from the residuals. Either way the homography VO of
//!   [`crate::vision::odometry`] (attitude chained from the
//!   homographies as in the paper, or from a noisy AHRS), scaled by the altimeter's
//!   range (bias removed); its map-frame displacement `u_k` and covariance. A frame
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
//! seed and the run index ([`run_seed`]); each sensor gets its own sub-stream, so a run
//! is reproducible on any machine and in any thread order.

use crate::error::{Error, Result};
use crate::pmf::backend::Backend;
use crate::pmf::filter::{Estimate, StageTimes};
use crate::report::pcrb;
use crate::sensor_log::LogRow;
use crate::sim::frames::{Albedo, AlbedoCache, Renderer};
use crate::sim::ins;
use crate::sim::scenario::FrameModel;
use crate::sim::scenario::{AttitudeSource, BaselineStart, Scenario, Terrain, VoScale};
use crate::terrain::plane::fit_plane;
use crate::terrain::Dem;
use crate::vision::camera::{Attitude, CameraPose, PinholeCamera};
use crate::vision::dead_reckoning::VisualOdometry;
use crate::vision::detect::DetectOptions;
use crate::vision::features::{FeatureField, World};
use crate::vision::frontend::{associate, Frame, FrontendOptions};
use crate::vision::homography::{EstimateOptions, RansacOptions};
use crate::vision::odometry::{Displacement, GroundPlane, VoOptions};
use crate::vision::VisionError;
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::sync::Arc;

/// The seed of run `index` of a Monte Carlo with seed `seed` (SplitMix64 mixing, so
/// neighbouring runs get unrelated streams).
pub fn run_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(index.wrapping_add(1).wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The true track: camera times and horizontal positions (map frame, m).
pub fn truth_track(scn: &Scenario, terrain: &Terrain) -> Result<(Vec<f64>, Vec<[f64; 2]>)> {
    let tr = &scn.trajectory;
    let rate = scn.camera.rate_hz;
    let c = terrain.center;
    let pts: Vec<[f64; 2]> = match &tr.waypoints_m {
        Some(w) => w.iter().map(|p| [c[0] + p[0], c[1] + p[1]]).collect(),
        None => {
            let h = tr.heading_deg.to_radians();
            let len = tr.speed_mps * tr.duration_s;
            let s = [c[0] + tr.start_m[0], c[1] + tr.start_m[1]];
            vec![s, [s[0] + len * h.sin(), s[1] + len * h.cos()]]
        }
    };
    let seg: Vec<f64> = pts
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .collect();
    let total: f64 = seg.iter().sum();
    let duration = total / tr.speed_mps;
    let n = (duration * rate + 1e-9).floor() as usize;
    if n < 2 {
        return Err(Error::invalid(
            "trajectory",
            "shorter than two camera frames",
        ));
    }
    let mut times = Vec::with_capacity(n + 1);
    let mut track = Vec::with_capacity(n + 1);
    for k in 0..=n {
        let t = k as f64 / rate;
        let mut d = (t * tr.speed_mps).min(total);
        let mut i = 0;
        while i + 1 < seg.len() && d > seg[i] {
            d -= seg[i];
            i += 1;
        }
        let f = if seg[i] > 0.0 { d / seg[i] } else { 0.0 };
        let (a, b) = (pts[i], pts[i + 1]);
        times.push(t);
        track.push([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]);
    }
    let (xa, xb, ya, yb) = terrain.dem.map_extent();
    if let Some(p) = track
        .iter()
        .find(|p| !(p[0] > xa && p[0] < xb && p[1] > ya && p[1] < yb))
    {
        return Err(Error::invalid(
            "trajectory",
            format!(
                "the track leaves the map at ({:.0}, {:.0}) m (map spans x {xa:.0}..{xb:.0}, y {ya:.0}..{yb:.0})",
                p[0], p[1]
            ),
        ));
    }
    Ok((times, track))
}

/// A simulated flight before filtering.
#[derive(Debug, Clone)]
pub struct Flight {
    pub times: Vec<f64>,
    pub truth: Vec<[f64; 2]>,
    /// Pure-INS positions.
    pub ins: Vec<[f64; 2]>,
    /// Vision-only positions.
    pub vo: Vec<[f64; 2]>,
    /// The sensor log (dx, dy and q from the VO; agl from the altimeter; truth).
    pub log: Vec<LogRow>,
    /// Frame pairs the VO could not solve.
    pub vo_failures: usize,
    /// The initial fix drawn for this run, the TRN prior mean (map frame, m).
    pub prior_mean: [f64; 2],
    /// The AHRS's reading of the camera-to-map rotation `R_map←cam` at each frame
    /// ([`ahrs_reading`] of the true pose with `[attitude] ahrs_sigma_deg`): drawn
    /// whatever the attitude source, and what the VO used when it is the AHRS.
    pub ahrs: Vec<Matrix3<f64>>,
}

/// What [`CameraRun::fly`] measured: the sensor log, the vision-only track, the pairs
/// the VO could not solve and the AHRS readings of every frame.
struct Flown {
    log: Vec<LogRow>,
    vo_track: Vec<[f64; 2]>,
    vo_failures: usize,
    ahrs: Vec<Matrix3<f64>>,
}

/// Yaw (heading, rad clockwise from north) of the track at each frame: the direction
/// to the next frame's position (from the previous one at the last frame).
pub fn headings(track: &[[f64; 2]]) -> Vec<f64> {
    (0..track.len())
        .map(|k| {
            let (a, b) = if k + 1 < track.len() {
                (track[k], track[k + 1])
            } else {
                (track[k - 1], track[k])
            };
            (b[0] - a[0]).atan2(b[1] - a[1])
        })
        .collect()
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

/// A run's independent random streams, one per sensor (drawn from the run's master
/// generator in this order, so adding draws to one stream changes no other).
struct Streams {
    features: ChaCha8Rng,
    pixels: ChaCha8Rng,
    altimeter: ChaCha8Rng,
    ins: ChaCha8Rng,
    prior: ChaCha8Rng,
    ahrs: ChaCha8Rng,
    /// Seed of the rendered frames' sensor noise (see [`Renderer::render`]).
    frames: u64,
}

impl Streams {
    fn new(seed: u64) -> Streams {
        let mut master = ChaCha8Rng::seed_from_u64(seed);
        let mut sub = || ChaCha8Rng::seed_from_u64(master.random::<u64>());
        Streams {
            features: sub(),
            pixels: sub(),
            altimeter: sub(),
            ins: sub(),
            prior: sub(),
            ahrs: sub(),
            frames: sub().random::<u64>(),
        }
    }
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

/// Closest the flight may come to the terrain (m): below it the nadir camera's
/// footprint is a few metres wide and the altimeter model (no beam width) is wrong.
pub const MIN_CLEARANCE_M: f64 = 50.0;
/// Per-axis variance (m²) given to a frame pair the VO could not solve: its repeated
/// displacement is a guess worth ±10 m at 1 Hz and 30 m/s.
pub const VO_FAILED_VARIANCE_M2: f64 = 100.0;
/// Smallest pixel σ the VO is told (px): a noise-free simulation still needs a finite
/// weight in the VO's covariance.
pub const MIN_PIXEL_SIGMA_PX: f64 = 1e-3;

/// Simulates the sensors of run `seed` (see the module docs).
pub fn simulate(scn: &Scenario, terrain: &Terrain, seed: u64) -> Result<Flight> {
    let (times, truth) = truth_track(scn, terrain)?;
    let mut rng = Streams::new(seed);
    // The initial fix (its own sub-stream, so drawing it first changes no other draw).
    let p = &scn.filter.prior;
    let (zx, zy): (f64, f64) = (
        StandardNormal.sample(&mut rng.prior),
        StandardNormal.sample(&mut rng.prior),
    );
    let fix = [truth[0][0] + p.sigma_x * zx, truth[0][1] + p.sigma_y * zy];
    // Where the baselines start, as an offset from the true start.
    let start_err = match scn.baselines.start {
        BaselineStart::Fix => [fix[0] - truth[0][0], fix[1] - truth[0][1]],
        BaselineStart::Truth => [0.0, 0.0],
    };
    let alt = terrain.mean_height_m + scn.trajectory.altitude_m;
    let agl = altimeter_readings(scn, &terrain.dem, &truth, alt, &mut rng.altimeter)?;
    let camera = CameraRun::new(scn, terrain, &truth, &agl, alt, &mut rng)?;
    let mut flown = camera.fly(&times, start_err, &mut rng)?;
    scn.faults.apply(&terrain.dem, &mut flown.log, seed);
    let ins_err = ins::position_errors(&scn.ins, &times, &mut rng.ins);
    let ins_track = truth
        .iter()
        .zip(&ins_err)
        .map(|(t, e)| [t[0] + start_err[0] + e[0], t[1] + start_err[1] + e[1]])
        .collect();
    Ok(Flight {
        prior_mean: fix,
        times,
        truth,
        ins: ins_track,
        vo: flown.vo_track,
        log: flown.log,
        vo_failures: flown.vo_failures,
        ahrs: flown.ahrs,
    })
}

/// The radar altimeter along the true track: `agl_k = alt − h(x_k) + bias + σ·z_k`.
/// Refuses a track over a void or closer than [`MIN_CLEARANCE_M`] to the terrain.
fn altimeter_readings(
    scn: &Scenario,
    dem: &Dem,
    truth: &[[f64; 2]],
    alt: f64,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<f64>> {
    let mut agl = Vec::with_capacity(truth.len());
    for p in truth {
        let h = dem.height_at(p[0], p[1]);
        if !h.is_finite() {
            return Err(Error::invalid(
                "trajectory",
                format!("no terrain height at ({:.0}, {:.0})", p[0], p[1]),
            ));
        }
        if alt - h < MIN_CLEARANCE_M {
            return Err(Error::invalid(
                "trajectory",
                format!("altitude {alt:.0} m is within {MIN_CLEARANCE_M:.0} m of the terrain ({h:.0} m)"),
            ));
        }
        let z: f64 = StandardNormal.sample(rng);
        agl.push(alt - h + scn.altimeter.bias_m + scn.altimeter.sigma_m * z);
    }
    Ok(agl)
}

/// The scenario's camera: square pixels, principal point at the centre.
pub fn scenario_camera(scn: &Scenario) -> Result<PinholeCamera> {
    let cam = &scn.camera;
    Ok(PinholeCamera::from_fov(
        cam.width_px as f64,
        cam.height_px as f64,
        cam.fov_deg.to_radians(),
    )?)
}

/// Lowest finite DEM height (m), NaN when there is none.
fn lowest_height(dem: &Dem) -> f64 {
    dem.heights()
        .iter()
        .filter(|h| h.is_finite())
        .fold(f64::INFINITY, |a, &h| a.min(h as f64))
}

/// The albedo texture of a rendered flight, with its texels cached over the flight's
/// corridor (the track's bounding box widened by the largest footprint radius,
/// `(alt − h_min) · tan(half diagonal field of view)` + 100 m). The cache lives in
/// `terrain` and is computed once for all the runs that share it (a Monte Carlo): the
/// texture is a pure function of `texture_seed`, so which run computes it does not
/// matter, and a run with another seed gets its own.
pub fn texture(scn: &Scenario, terrain: &Terrain) -> Result<Arc<AlbedoCache>> {
    let albedo = Albedo::new(scn.camera.texture_seed);
    let build = || -> Result<Arc<AlbedoCache>> {
        let (_, truth) = truth_track(scn, terrain)?;
        let alt = terrain.mean_height_m + scn.trajectory.altitude_m;
        let cam = &scn.camera;
        let f = scenario_camera(scn)?.intrinsics.a;
        let tan_diag = 0.5 * (cam.width_px as f64).hypot(cam.height_px as f64) / f;
        let h_min = lowest_height(&terrain.dem);
        let r = (alt - h_min).max(0.0) * tan_diag + 100.0;
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for p in &truth {
            x0 = x0.min(p[0] - r);
            x1 = x1.max(p[0] + r);
            y0 = y0.min(p[1] - r);
            y1 = y1.max(p[1] + r);
        }
        Ok(Arc::new(AlbedoCache::new(albedo, x0, x1, y0, y1)))
    };
    if let Some(c) = terrain.albedo.get() {
        if c.albedo == albedo {
            return Ok(c.clone());
        }
        return build();
    }
    let c = build()?;
    Ok(terrain.albedo.get_or_init(|| c).clone())
}

/// The true camera pose of every frame of a flight (level nadir camera on the true
/// track at the flight altitude, yaw = the track's heading), as the renderer sees it.
pub fn camera_poses(scn: &Scenario, terrain: &Terrain) -> Result<Vec<CameraPose>> {
    let (_, truth) = truth_track(scn, terrain)?;
    let alt = terrain.mean_height_m + scn.trajectory.altitude_m;
    Ok(headings(&truth)
        .iter()
        .zip(&truth)
        .map(|(&yaw, p)| {
            CameraPose::nadir(
                Vector3::new(p[0], p[1], alt),
                &Attitude {
                    roll: 0.0,
                    pitch: 0.0,
                    yaw,
                },
            )
        })
        .collect())
}

/// The seed of the sensor noise of run `seed`'s rendered frames (frame k is
/// `renderer.render(&pose_k, frame_noise_seed(seed), k)`).
pub fn frame_noise_seed(seed: u64) -> u64 {
    Streams::new(seed).frames
}

/// The renderer of a scenario's camera over its terrain with `texture`.
pub fn renderer(scn: &Scenario, terrain: &Terrain, texture: &Arc<AlbedoCache>) -> Result<Renderer> {
    let camera = scenario_camera(scn)?;
    Renderer::new(
        &terrain.dem,
        texture.clone(),
        camera,
        scn.camera.render_options(),
    )
    .ok_or_else(|| Error::invalid("terrain", "no finite height to render"))
}

/// The image front end's options for simulated frames: the defaults with at most
/// `[camera] max_corners` corners, all of them tracked.
pub fn frontend_options(scn: &Scenario) -> FrontendOptions {
    FrontendOptions {
        detect: DetectOptions {
            max_features: scn.camera.max_corners as usize,
            ..DetectOptions::default()
        },
        lk_max_points: scn.camera.max_corners as usize,
        ..FrontendOptions::default()
    }
}

/// The VO options of rendered frames: MSAC at 2 px (the front end's matches carry
/// outliers), at least 12 inliers, the pixel noise estimated from the residuals.
pub fn rendered_vo_options(scn: &Scenario, seed: u64) -> VoOptions {
    VoOptions {
        estimate: EstimateOptions {
            ransac: Some(RansacOptions {
                threshold_px: 2.0,
                seed,
                ..Default::default()
            }),
            min_inliers: 12,
            ..Default::default()
        },
        pixel_sigma_px: None,
        altimeter_sigma_m: scn.altimeter.sigma_m,
        ahrs_sigma_deg: ahrs_process_sigma_deg(scn),
        ..VoOptions::default()
    }
}

/// The VO options of the point model: the known pixel noise (at least
/// [`MIN_PIXEL_SIGMA_PX`]), the altimeter's σ and the AHRS's σ.
pub fn point_vo_options(scn: &Scenario) -> VoOptions {
    VoOptions {
        pixel_sigma_px: Some(scn.camera.pixel_sigma_px.max(MIN_PIXEL_SIGMA_PX)),
        altimeter_sigma_m: scn.altimeter.sigma_m,
        ahrs_sigma_deg: scn.attitude.ahrs_sigma_deg,
        ..VoOptions::default()
    }
}

/// An AHRS reading of the camera-to-map rotation `r`: `r` turned by a rotation vector
/// of three independent `N(0, sigma_rad²)` components, drawn from `rng` in x, y, z order.
pub fn ahrs_reading(r: &Matrix3<f64>, sigma_rad: f64, rng: &mut ChaCha8Rng) -> Matrix3<f64> {
    let mut g = || -> f64 { StandardNormal.sample(&mut *rng) };
    let w = Vector3::new(g(), g(), g()) * sigma_rad;
    Rotation3::new(w).matrix() * r
}

/// The AHRS noise (degrees per frame) that goes into the VO's per-step covariance, and
/// from there into the filter's process noise.
///
/// Frame k's attitude error θ_k enters step k and step k + 1 with opposite signs (each
/// step sees the relative rotation θ_k − θ_(k−1), about `d·(θ_k − θ_(k−1))` of position
/// at range `d`), so over n steps it telescopes to `d·(θ_n − θ_0)`: a bounded offset
/// (`d·σ_θ` per axis, 0.35 m at 2 km and 0.01°), not a random walk. Counting it per
/// step, as independent steps do, makes the filter's position variance grow by
/// `2 (d σ_θ)²` a step that the error never accumulates. With per-feature DEM depths
/// (`scale = "depth"`) nothing else correlates the VO's steps, and the term is left
/// out (measured, 200 runs of paper-rough: NEES 0.56 with it, 2.09 without). The plane
/// solves keep it: their parallax bias over relief does accumulate along the track,
/// and without the term their NEES is 6.7 on paper-rough.
fn ahrs_process_sigma_deg(scn: &Scenario) -> f64 {
    match scn.camera.scale {
        VoScale::Depth => 0.0,
        VoScale::Footprint | VoScale::Altimeter => scn.attitude.ahrs_sigma_deg,
    }
}

/// The rendered camera of a flight while it flies: the previous frame and the
/// previous pair's homography (the next pair's prediction).
struct Eyes {
    renderer: Renderer,
    frontend: FrontendOptions,
    noise_seed: u64,
    prev: Frame,
    prediction: Option<Matrix3<f64>>,
}

impl Eyes {
    /// Renders frame `k` at `pose`, associates it with the previous frame and steps the
    /// VO; an association failure is a degenerate pair ([`VisionError::TooFewPoints`]).
    fn step(
        &mut self,
        k: usize,
        pose: &CameraPose,
        vo: &mut VisualOdometry,
        ground: &Ground,
        ahrs: Option<(Matrix3<f64>, Matrix3<f64>)>,
    ) -> std::result::Result<Displacement, VisionError> {
        let img = self.renderer.render(pose, self.noise_seed, k as u64);
        let frame = Frame::new(img, &self.frontend);
        let f0 = std::mem::replace(&mut self.prev, frame);
        let corr = match associate(&f0, &self.prev, self.prediction.as_ref(), &self.frontend) {
            Ok(c) => c,
            Err(fail) => {
                self.prediction = None;
                return Err(VisionError::TooFewPoints {
                    got: fail.matches,
                    need: self.frontend.min_matches,
                });
            }
        };
        vo.options.estimate.ransac = vo.options.estimate.ransac.map(|r| RansacOptions {
            seed: k as u64,
            ..r
        });
        let k_int = self.renderer.camera().intrinsics;
        let d = ground.step(vo, &corr.p0, &corr.p1, &k_int, ahrs);
        self.prediction = d.is_ok().then_some(corr.g);
        d
    }
}

/// The camera, the feature world and the altimeter readings of one flight.
struct CameraRun<'a> {
    scn: &'a Scenario,
    terrain: &'a Terrain,
    dem: &'a Dem,
    truth: &'a [[f64; 2]],
    /// The radar altimeter's readings, one per frame.
    agl: &'a [f64],
    yaw: Vec<f64>,
    alt: f64,
    camera: PinholeCamera,
    world: World<'a>,
}

impl<'a> CameraRun<'a> {
    fn new(
        scn: &'a Scenario,
        terrain: &'a Terrain,
        truth: &'a [[f64; 2]],
        agl: &'a [f64],
        alt: f64,
        rng: &mut Streams,
    ) -> Result<CameraRun<'a>> {
        let cam = &scn.camera;
        let camera = scenario_camera(scn)?;
        let field = FeatureField::new(
            rng.features.random::<u64>(),
            cam.feature_density_per_km2 * 1e-6,
            FeatureField::DEFAULT_TILE_M,
        )?;
        let world = World::new(&terrain.dem, field)?;
        Ok(CameraRun {
            scn,
            terrain,
            dem: &terrain.dem,
            truth,
            agl,
            yaw: headings(truth),
            alt,
            camera,
            world,
        })
    }

    /// The level nadir camera pose of frame k on the true track.
    fn pose(&self, k: usize) -> CameraPose {
        CameraPose::nadir(
            Vector3::new(self.truth[k][0], self.truth[k][1], self.alt),
            &Attitude {
                roll: 0.0,
                pitch: 0.0,
                yaw: self.yaw[k],
            },
        )
    }

    /// The ground the VO scales T/d with at frame k (see `VoScale`): the altimeter's
    /// range below (level ground), or the plane fitted to the DEM over the footprint
    /// (the altimeter's range when the footprint has no heights). With rendered frames
    /// (`renderer`) the footprint plane is fitted to the ground seen by an even grid of
    /// pixels ([`Renderer::image_ground_plane`] of the camera at the VO's position), as
    /// the front end's corners spread evenly over the image, not over the ground.
    fn ground(&self, vo: &VisualOdometry, k: usize, renderer: Option<&Renderer>) -> Ground<'_> {
        let cam = &self.scn.camera;
        let range = Ground::Range(self.agl[k] - self.scn.altimeter.bias_m);
        match cam.scale {
            VoScale::Altimeter => range,
            VoScale::Depth => Ground::Terrain(crate::vision::terrain_vo::TerrainView {
                dem: self.dem,
                camera_map: Vector3::new(vo.position.x, vo.position.y, self.alt),
            }),
            VoScale::Footprint if renderer.is_some() => {
                let r = renderer.expect("checked");
                let mut pose = self.pose(k);
                pose.position.x = vo.position.x;
                pose.position.y = vo.position.y;
                r.image_ground_plane(&pose).map_or(range, Ground::Plane)
            }
            VoScale::Footprint => {
                let i = &self.camera.intrinsics;
                footprint_plane(
                    self.dem,
                    [vo.position.x, vo.position.y],
                    self.alt,
                    self.yaw[k],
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
    fn fly(&self, times: &[f64], start_err: [f64; 2], rng: &mut Streams) -> Result<Flown> {
        let scn = self.scn;
        let ahrs_sigma = scn.attitude.ahrs_sigma_deg.to_radians();
        let p0 = self.pose(0);
        let mut eyes = match scn.camera.model {
            FrameModel::Render => Some(self.eyes(&p0, rng.frames)?),
            FrameModel::Points => None,
        };
        let mut vo = VisualOdometry::new(p0.position, p0.r_map_from_cam, self.vo_options());
        let failed_cov = [[VO_FAILED_VARIANCE_M2, 0.0], [0.0, VO_FAILED_VARIANCE_M2]];
        let truth = self.truth;
        let mut log = Vec::with_capacity(truth.len());
        let mut vo_track = vec![[truth[0][0] + start_err[0], truth[0][1] + start_err[1]]];
        let mut vo_failures = 0;
        let mut last: ([f64; 2], [[f64; 2]; 2]) = ([0.0, 0.0], failed_cov);
        let mut ahrs_prev = ahrs_reading(&p0.r_map_from_cam, ahrs_sigma, &mut rng.ahrs);
        let mut ahrs_track = vec![ahrs_prev];
        for k in 0..truth.len() {
            let (dx, dy, q) = if k == 0 {
                (0.0, 0.0, [[0.0, 0.0], [0.0, 0.0]])
            } else {
                let pb = self.pose(k);
                let ahrs_next = ahrs_reading(&pb.r_map_from_cam, ahrs_sigma, &mut rng.ahrs);
                let ahrs = match scn.attitude.source {
                    AttitudeSource::Ahrs => Some((ahrs_prev, ahrs_next)),
                    AttitudeSource::Homography => None,
                };
                ahrs_prev = ahrs_next;
                ahrs_track.push(ahrs_next);
                let step = self.step_pair(k, &pb, &mut vo, eyes.as_mut(), ahrs, &mut rng.pixels);
                match step {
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
                t: times[k],
                dx,
                dy,
                alt: self.alt,
                agl: Some(self.agl[k]),
                truth: Some(truth[k]),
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

    /// The rendered camera of this flight ([`texture`], [`renderer`]), having seen
    /// frame 0 from `p0`; `noise_seed` seeds the frames' sensor noise.
    fn eyes(&self, p0: &CameraPose, noise_seed: u64) -> Result<Eyes> {
        let texture = texture(self.scn, self.terrain)?;
        let renderer = renderer(self.scn, self.terrain, &texture)?;
        let frontend = frontend_options(self.scn);
        let prev = Frame::new(renderer.render(p0, noise_seed, 0), &frontend);
        Ok(Eyes {
            renderer,
            frontend,
            noise_seed,
            prev,
            prediction: None,
        })
    }

    /// The VO's options for the flight's frame model, with the AHRS noise that enters
    /// the filter's process noise ([`ahrs_process_sigma_deg`]).
    fn vo_options(&self) -> VoOptions {
        let scn = self.scn;
        let vo_opts = match scn.camera.model {
            FrameModel::Render => rendered_vo_options(scn, 0),
            FrameModel::Points => point_vo_options(scn),
        };
        VoOptions {
            ahrs_sigma_deg: ahrs_process_sigma_deg(scn),
            ..vo_opts
        }
    }

    /// Measures the frame pair `k−1 → k` (camera k at `pose`) and steps the VO by it
    /// over the ground of frame k−1: the rendered frames of `eyes`, or else the feature
    /// world's pixels with noise from `pixels`.
    fn step_pair(
        &self,
        k: usize,
        pose: &CameraPose,
        vo: &mut VisualOdometry,
        eyes: Option<&mut Eyes>,
        ahrs: Option<(Matrix3<f64>, Matrix3<f64>)>,
        pixels: &mut ChaCha8Rng,
    ) -> std::result::Result<Displacement, VisionError> {
        let ground = self.ground(vo, k - 1, eyes.as_deref().map(|e| &e.renderer));
        match eyes {
            Some(e) => e.step(k, pose, vo, &ground, ahrs),
            None => self
                .world
                .observe_pair(
                    &self.camera,
                    &self.pose(k - 1),
                    pose,
                    self.scn.camera.pixel_sigma_px,
                    pixels,
                )
                .and_then(|obs| ground.step(vo, &obs.p0, &obs.p1, &self.camera.intrinsics, ahrs)),
        }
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
