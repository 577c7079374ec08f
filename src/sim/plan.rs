//! A scenario resolved once into what its flights need: the true track and its times,
//! the flight altitude, the camera, the point model's VO options and, for
//! `[camera] model = "render"`, the renderer, the frame poses and the navigator's
//! options; and per run the seeded random streams ([`Streams`]).
//!
//! A [`FlightPlan`] is built once for a Monte Carlo and shared by its runs (it is
//! `Sync`; a run only reads it), so the renderer (its DEM surface), the texture cache
//! and the track are derived once instead of once per run and per piece.
//!
//! Rendered flights go through the navigator ([`crate::nav::Navigator`],
//! [`crate::sim::nav_flight`]), whose VO is the DEM-depth solve with the homography
//! plane at the altimeter's range as its fallback and which takes the AHRS's
//! attitudes: a rendered scenario needs `[camera] scale = "depth"` and
//! `[attitude] source = "ahrs"` ([`FlightPlan::new`] refuses other combinations with
//! an error naming the key).

use crate::error::{Error, Result};
use crate::nav::NavOptions;
use crate::sim::frames::{Albedo, AlbedoCache, Renderer};
use crate::sim::scenario::{AttitudeSource, FrameModel, Scenario, Terrain, VoScale};
use crate::terrain::Dem;
use crate::vision::camera::{Attitude, CameraPose, PinholeCamera};
use crate::vision::camera_file::CameraModel;
use crate::vision::detect::DetectOptions;
use crate::vision::frontend::FrontendOptions;
use crate::vision::homography::{EstimateOptions, RansacOptions};
use crate::vision::odometry::VoOptions;
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// A scenario resolved for its flights (see the module docs).
pub struct FlightPlan<'a> {
    pub scn: &'a Scenario,
    pub terrain: &'a Terrain,
    /// Camera times (s) and the true horizontal track (map, m): [`truth_track`].
    pub times: Vec<f64>,
    pub truth: Vec<[f64; 2]>,
    /// The track's heading at each frame (rad clockwise from north): [`headings`].
    pub yaw: Vec<f64>,
    /// Flight altitude above the DEM's datum (m): the map's mean height + the
    /// trajectory's `altitude_m`.
    pub alt: f64,
    /// The scenario's camera ([`scenario_camera`]).
    pub camera: PinholeCamera,
    /// The point model's VO options ([`point_vo_options`], the AHRS term as
    /// [`ahrs_process_sigma_deg`] says).
    pub point_vo: VoOptions,
    /// The rendered camera (`model = "render"` only).
    pub render: Option<RenderedCamera>,
}

/// What a rendered flight needs besides the track.
pub struct RenderedCamera {
    /// The scenario's camera over its terrain with its albedo texture.
    pub renderer: Renderer,
    /// The true camera pose of every frame ([`camera_poses`]).
    pub poses: Vec<CameraPose>,
    /// The camera as the navigator sees it: the scenario's pinhole, no distortion,
    /// the default nadir mount (what `vtrn simulate --frames` writes in its camera file).
    pub model: CameraModel,
    /// The navigator's options ([`nav_options`]).
    pub nav: NavOptions,
}

impl<'a> FlightPlan<'a> {
    /// Resolves `scn` over `terrain`; an error for a track that does not fit the map,
    /// a camera that cannot be built, or a rendered scenario the navigator cannot fly
    /// (module docs).
    pub fn new(scn: &'a Scenario, terrain: &'a Terrain) -> Result<FlightPlan<'a>> {
        let (times, truth) = truth_track(scn, terrain)?;
        let yaw = headings(&truth);
        let alt = terrain.mean_height_m + scn.trajectory.altitude_m;
        let camera = scenario_camera(scn)?;
        let render = match scn.camera.model {
            FrameModel::Points => None,
            FrameModel::Render => {
                check_rendered(scn)?;
                let texture = texture(scn, terrain)?;
                Some(RenderedCamera {
                    renderer: renderer(scn, terrain, &texture)?,
                    poses: poses_of(&truth, &yaw, alt),
                    model: CameraModel {
                        pinhole: camera,
                        distortion: Default::default(),
                        mount: Default::default(),
                    },
                    nav: nav_options(scn),
                })
            }
        };
        Ok(FlightPlan {
            scn,
            terrain,
            times,
            truth,
            yaw,
            alt,
            camera,
            point_vo: VoOptions {
                ahrs_sigma_deg: ahrs_process_sigma_deg(scn),
                ..point_vo_options(scn)
            },
            render,
        })
    }

    /// The level nadir camera pose of frame k on the true track.
    pub fn pose(&self, k: usize) -> CameraPose {
        level_pose(self.truth[k], self.yaw[k], self.alt)
    }
}

/// Refuses a rendered scenario the navigator cannot fly (module docs).
fn check_rendered(scn: &Scenario) -> Result<()> {
    if scn.camera.scale != VoScale::Depth {
        return Err(Error::invalid(
            "[camera] scale",
            "rendered frames (model = \"render\") go through the navigator, whose VO casts each feature's depth into the DEM: set scale = \"depth\"",
        ));
    }
    if scn.attitude.source != AttitudeSource::Ahrs {
        return Err(Error::invalid(
            "[attitude] source",
            "rendered frames (model = \"render\") go through the navigator, which takes the AHRS's attitudes: set source = \"ahrs\"",
        ));
    }
    Ok(())
}

/// A run's independent random streams, one per sensor (drawn from the run's master
/// generator in this order, so adding draws to one stream changes no other).
pub struct Streams {
    pub features: ChaCha8Rng,
    pub pixels: ChaCha8Rng,
    pub altimeter: ChaCha8Rng,
    pub ins: ChaCha8Rng,
    pub prior: ChaCha8Rng,
    pub ahrs: ChaCha8Rng,
    /// Seed of the rendered frames' sensor noise (see [`Renderer::render`]).
    pub frames: u64,
}

impl Streams {
    /// The streams of the run seeded `seed` (a [`run_seed`]).
    pub fn new(seed: u64) -> Streams {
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

/// The level nadir camera at `p` (map, m) and altitude `alt` with yaw `yaw`.
fn level_pose(p: [f64; 2], yaw: f64, alt: f64) -> CameraPose {
    CameraPose::nadir(
        Vector3::new(p[0], p[1], alt),
        &Attitude {
            roll: 0.0,
            pitch: 0.0,
            yaw,
        },
    )
}

fn poses_of(truth: &[[f64; 2]], yaw: &[f64], alt: f64) -> Vec<CameraPose> {
    truth
        .iter()
        .zip(yaw)
        .map(|(p, &y)| level_pose(*p, y, alt))
        .collect()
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
    Ok(poses_of(&truth, &headings(&truth), alt))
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

/// The navigator's options of a rendered flight: the scenario's front end
/// ([`frontend_options`]), MSAC at 2 px with at least 12 inliers, the pixel noise
/// estimated from the residuals, the plane solve's range noise the filter's
/// `noise.altimeter_sigma` (as `vtrn nav` takes it), an exact altitude, the AHRS's σ,
/// the default floors of the VO's covariance ([`crate::nav::vo_step`]),
/// readings within 0.5 s, [`VO_FAILED_VARIANCE_M2`] for a repeated step.
pub fn nav_options(scn: &Scenario) -> NavOptions {
    NavOptions {
        frontend: frontend_options(scn),
        ransac_px: 2.0,
        min_inliers: 12,
        pixel_sigma_px: None,
        altimeter_sigma_m: 0.0,
        altitude_sigma_m: 0.0,
        ahrs_sigma_deg: scn.attitude.ahrs_sigma_deg,
        sample_window_s: 0.5,
        failed_variance_m2: VO_FAILED_VARIANCE_M2,
        ..NavOptions::default()
    }
}

/// The VO options of rendered frame pairs (per-pair accuracy,
/// [`crate::sim::vo_accuracy`]): MSAC at 2 px seeded `seed` (the front end's matches
/// carry outliers), at least 12 inliers, the pixel noise estimated from the residuals.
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

/// The AHRS noise (degrees per frame) that goes into the point model's per-step VO
/// covariance, and from there into the filter's process noise.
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
/// and without the term their NEES is 6.7 on paper-rough. (The navigator makes the
/// same split per solve, [`crate::nav::vo_step`].)
pub fn ahrs_process_sigma_deg(scn: &Scenario) -> f64 {
    match scn.camera.scale {
        VoScale::Depth => 0.0,
        VoScale::Footprint | VoScale::Altimeter => scn.attitude.ahrs_sigma_deg,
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
