//! The navigator: one flight's state (the front end's previous frame, the VO, the
//! point-mass filter on its backend), fed samples in time order, one estimate per
//! frame.
//!
//! # Inputs
//!
//! Attitudes `R_map←cam` ([`Navigator::push_attitude`]), radar-altimeter readings
//! (height above ground, [`Navigator::push_altimeter`]), altitudes above the DEM's
//! datum ([`Navigator::push_altitude`]) and frames ([`Navigator::push_frame`]), each
//! kind at its own rate, each in strictly increasing time (an equal or earlier time
//! than the last of its kind is an error naming the kind and both times). Give the
//! samples up to at least a frame's time before the frame.
//!
//! At a frame's time `t`: the attitude is the slerp between the samples around `t`
//! (held from the nearest sample within `sample_window_s` beyond the first or last;
//! [`super::samples::attitude_at`]); the altimeter and the altitude are the readings
//! nearest `t` within `sample_window_s`, else missing.
//!
//! # Per frame
//!
//! Frame 0: the filter's first step (the prior and, with both readings, the update).
//! Frame k > 0, with the previous usable frame `k₀` (the last one, unless frames
//! since were featureless, see below):
//!
//! 1. **Front end**: the frame's pyramid and corners ([`Frame::new`]), associated
//!    with frame `k₀` ([`associate`]), seeded with the last solved pair's pixel
//!    homography (applied once per frame interval since `k₀`); undistorted
//!    ([`undistorted`]).
//! 2. **VO** ([`super::vo_step`]): attitudes at `t_k₀` and `t_k`; camera 1 at the
//!    filter's posterior mean at `k₀` and the altitude at `t_k₀`; the DEM-depth
//!    solve with the position's uncertainty `J P Jᵀ` in its covariance, else the
//!    plane solve at the altimeter's range at `t_k₀` (method `Terrain` / `Plane`).
//! 3. **Filter**: [`Filter::step`] with the shift `u = Δ − s` (`s` the shifts given
//!    to the filter since `k₀`: zero unless frames were bridged), the process noise
//!    `Q` of the solve (plus the filter's `odometry_sigma²`), and the measured terrain
//!    height `alt − (agl − bias)` (`bias` = the filter's `noise.altimeter_bias`) at
//!    `t_k`, or none.
//!
//! When there is no step (no attitude, the association or every solve failed, a
//! non-finite result): the last measured velocity times the frame interval (zero before
//! the first measured step) with `failed_variance_m2` per axis (method `Repeated`).
//! A frame too poor in corners to associate ([`Frame::is_featureless`]: blank,
//! saturated) does not replace frame `k₀` (for at most [`MAX_BRIDGED_FRAMES`] in a
//! row), so the next frame is associated across it (a longer baseline) and its shift
//! `Δ − s` takes back the repeated guess; any other failure makes the current frame
//! `k₀`.
//!
//! # Status ([`NavStatus`]), first that applies
//!
//! `NoAttitude` (no attitude at `t_k` or `t_k₀`: repeated step) · `VoFailed(status)`
//! (repeated step; the [`PairStatus`](crate::vision::frontend::PairStatus) name,
//! `degenerate` for a non-finite result) ·
//! `NoAltimeter` / `NoAltitude` (no reading within the window at `t_k`: the update
//! is skipped, the estimate's flags say `no_measurement` and its `log_evidence` is
//! `None`; also `NoAltimeter` when a step has neither camera 1's altitude nor the
//! altimeter's range to scale it) · `Ok`.
//!
//! # Bounded memory
//!
//! One frame (`k₀`) and its posterior; each sample series is pruned after every frame
//! to the samples from `t_k₀ − sample_window_s` on (the attitude keeps one sample
//! before, for the interpolation).
//!
//! # Never NaN
//!
//! Inputs are checked when pushed (finite times and readings, rotation matrices); a
//! non-finite VO result is a VO failure; a non-finite estimate, like any filter error,
//! is returned as an error, after which the navigator refuses further frames.

use super::samples::{attitude_at, check_time, rotation_quaternion, Series};
pub use super::vo_step::VoMethod;
use super::vo_step::{solve, PairContext, Solved, Unsolved};
use crate::error::{Error, Result};
use crate::pmf::backend::Backend;
use crate::pmf::config::{FilterConfig, Prior};
use crate::pmf::filter::{Estimate, Filter, Step};
use crate::terrain::Dem;
use crate::vision::camera_file::CameraModel;
use crate::vision::frontend::{associate, Frame, FrontendOptions};
use crate::vision::homography::{EstimateOptions, RansacOptions};
use crate::vision::image::Gray;
use crate::vision::odometry::VoOptions;
use crate::vision::pair::undistorted;
use nalgebra::{Matrix3, UnitQuaternion};
use std::sync::Arc;

/// The navigator's options (ranges checked by [`NavOptions::validate`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavOptions {
    /// The image front end ([`FrontendOptions::validate`]). Default: its defaults.
    pub frontend: FrontendOptions,
    /// MSAC threshold of the VO's inlier homography (full-resolution px), finite,
    /// > 0. Default 2.
    pub ransac_px: f64,
    /// Fewest inliers of a pair (and rays with a DEM depth for the terrain solve),
    /// ≥ 8. Default 12.
    pub min_inliers: usize,
    /// Pixel noise (px, 1σ per coordinate) of the VO covariance, finite and > 0;
    /// `None` (default): estimated from each solve's residuals.
    pub pixel_sigma_px: Option<f64>,
    /// Radar-altimeter noise (m, 1σ) of the plane solve's range in its covariance,
    /// finite, ≥ 0; 0 (default): the filter's `noise.altimeter_sigma` (the same
    /// sensor's σ the filter's update is told).
    pub altimeter_sigma_m: f64,
    /// Noise (m, 1σ) of the altitude above the datum, the terrain solve's camera
    /// height, in its covariance; finite, ≥ 0. Default 0 (an exact altitude).
    pub altitude_sigma_m: f64,
    /// AHRS noise (degrees per frame and axis, 1σ) in the VO covariance, in [0, 10]
    /// (see [`super::vo_step`] for what reaches the filter). Default 0.
    pub ahrs_sigma_deg: f64,
    /// The terrain solve's shared tracking offset (px, 1σ, finite, ≥ 0; see
    /// [`super::vo_step`]). Default [`super::vo_step::DEFAULT_TRACK_FLOOR_PX`].
    pub track_floor_px: f64,
    /// The plane solve's relative scale error (1σ, finite, in [0, 1]; see
    /// [`super::vo_step`]). Default [`super::vo_step::DEFAULT_PLANE_SCALE_SIGMA`].
    pub plane_scale_sigma: f64,
    /// Altimeter and altitude readings count at a frame within this distance in time
    /// (s); also how far an attitude is held beyond its first or last sample. In
    /// [0, 3600]. Default 0.5.
    pub sample_window_s: f64,
    /// Per-axis variance (m²) of a repeated step, finite, > 0. Default 100 (±10 m at
    /// 1 Hz and 30 m/s).
    pub failed_variance_m2: f64,
}

impl Default for NavOptions {
    fn default() -> Self {
        NavOptions {
            frontend: FrontendOptions::default(),
            ransac_px: 2.0,
            min_inliers: 12,
            pixel_sigma_px: None,
            altimeter_sigma_m: 0.0,
            altitude_sigma_m: 0.0,
            track_floor_px: super::vo_step::DEFAULT_TRACK_FLOOR_PX,
            plane_scale_sigma: super::vo_step::DEFAULT_PLANE_SCALE_SIGMA,
            ahrs_sigma_deg: 0.0,
            sample_window_s: 0.5,
            failed_variance_m2: 100.0,
        }
    }
}

impl NavOptions {
    /// Checks the ranges documented on the fields; the error names the field.
    pub fn validate(&self) -> Result<()> {
        self.frontend.validate()?;
        let bad = |field: &str, v: f64, want: &str| {
            Error::invalid(
                format!("navigator option `{field}`"),
                format!("{v}: {want}"),
            )
        };
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.ransac_px) {
            return Err(bad(
                "ransac_px",
                self.ransac_px,
                "must be finite and > 0 px",
            ));
        }
        if self.min_inliers < 8 {
            return Err(bad("min_inliers", self.min_inliers as f64, "must be ≥ 8"));
        }
        if let Some(s) = self.pixel_sigma_px.filter(|s| !positive(*s)) {
            return Err(bad("pixel_sigma_px", s, "must be finite and > 0 px"));
        }
        let ranges = [
            ("altimeter_sigma_m", self.altimeter_sigma_m, f64::MAX, "m"),
            ("altitude_sigma_m", self.altitude_sigma_m, f64::MAX, "m"),
            ("track_floor_px", self.track_floor_px, 100.0, "px"),
            ("plane_scale_sigma", self.plane_scale_sigma, 1.0, ""),
            ("ahrs_sigma_deg", self.ahrs_sigma_deg, 10.0, "degrees"),
            ("sample_window_s", self.sample_window_s, 3600.0, "s"),
        ];
        for (field, v, max, unit) in ranges {
            if !(v >= 0.0 && v <= max) {
                return Err(bad(field, v, &format!("must lie in [0, {max}] {unit}")));
            }
        }
        if !positive(self.failed_variance_m2) {
            return Err(bad(
                "failed_variance_m2",
                self.failed_variance_m2,
                "must be finite and > 0 m²",
            ));
        }
        Ok(())
    }

    /// The VO options of the pair solves: MSAC at `ransac_px` with at least
    /// `min_inliers` inliers (seeded per pair), the noise terms of the covariance.
    pub fn vo_options(&self) -> VoOptions {
        VoOptions {
            estimate: EstimateOptions {
                ransac: Some(RansacOptions {
                    threshold_px: self.ransac_px,
                    ..Default::default()
                }),
                min_inliers: self.min_inliers,
                ..Default::default()
            },
            pixel_sigma_px: self.pixel_sigma_px,
            altimeter_sigma_m: self.altimeter_sigma_m,
            ahrs_sigma_deg: self.ahrs_sigma_deg,
            ..VoOptions::default()
        }
    }
}

/// The VO step a frame used (horizontal, map frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoStep {
    pub method: VoMethod,
    /// The front end's method name ([`crate::vision::frontend::Method::name`]), or
    /// `none` when no association was made or it failed before choosing one.
    pub frontend: &'static str,
    /// Correspondences the solve used (0 for a repeated step).
    pub inliers: usize,
    /// The shift given to the filter (m): the measured displacement since the previous
    /// frame, or since the last usable frame less the repeated steps given since.
    pub delta_map: [f64; 2],
    /// Its covariance (m²): the solve's (pixel, altimeter, attitude noise, and the
    /// position term of the terrain solve), or `failed_variance_m2` per axis.
    pub cov_map: [[f64; 2]; 2],
    /// The process noise given to the filter with it (m², before the filter's own
    /// `odometry_sigma²`): `cov_map` less the terrain solve's attitude term
    /// ([`super::vo_step`]).
    pub q_map: [[f64; 2]; 2],
}

/// What went wrong at a frame, if anything (precedence in the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NavStatus {
    /// A measured step and an update.
    Ok,
    /// The VO gave no step (repeated); the
    /// [`PairStatus`](crate::vision::frontend::PairStatus) name.
    VoFailed(&'static str),
    /// No attitude at this frame or at `k₀` (repeated step).
    NoAttitude,
    /// No altimeter reading within the window (no update), or nothing to scale the
    /// step (repeated).
    NoAltimeter,
    /// No altitude within the window (no update).
    NoAltitude,
}

impl NavStatus {
    /// The name written in outputs: `ok`, `vo_failed`, `no_attitude`, `no_altimeter`,
    /// `no_altitude`.
    pub fn name(&self) -> &'static str {
        match self {
            NavStatus::Ok => "ok",
            NavStatus::VoFailed(_) => "vo_failed",
            NavStatus::NoAttitude => "no_attitude",
            NavStatus::NoAltimeter => "no_altimeter",
            NavStatus::NoAltitude => "no_altitude",
        }
    }
}

/// One frame's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavStep {
    pub t_s: f64,
    /// The filter's estimate after this frame's step.
    pub estimate: Estimate,
    /// The VO step (`None` on the first frame).
    pub vo: Option<VoStep>,
    pub status: NavStatus,
}

/// Most consecutive featureless frames bridged (module docs): beyond them the
/// featureless frame becomes `k₀`, so that the samples kept since `k₀` stay bounded
/// (10 frames at 1 Hz and 30 m/s are 300 m, well inside a 2 km-high footprint).
pub const MAX_BRIDGED_FRAMES: u32 = 10;

/// The previous usable frame `k₀` (module docs) and what the next pair needs of it.
struct Key {
    frame: Frame,
    t_s: f64,
    /// The filter's posterior at `k₀` (mean, covariance).
    mean: [f64; 2],
    cov: [[f64; 2]; 2],
    /// Shifts given to the filter since `k₀` (m).
    since: [f64; 2],
    /// Frame intervals since `k₀`.
    intervals: u32,
    /// The last solved pair's pixel homography (one interval), the next prediction.
    g_step: Option<Matrix3<f64>>,
}

/// The odometry of one frame before the filter step.
struct Odometry {
    shift: [f64; 2],
    vo: VoStep,
    problem: Option<NavStatus>,
    /// Whether the VO measured the step.
    solved: bool,
    /// The pair's pixel homography when it was solved over one frame interval (the
    /// next pair's prediction).
    g_step: Option<Matrix3<f64>>,
}

/// One flight's navigator (module docs).
pub struct Navigator<B: Backend> {
    filter: Filter<B>,
    dem: Arc<Dem>,
    camera: CameraModel,
    opts: NavOptions,
    vo_opts: VoOptions,
    bias_m: f64,
    attitudes: Series<UnitQuaternion<f64>>,
    altimeter: Series<f64>,
    altitude: Series<f64>,
    last_frame_s: Option<f64>,
    frames: u64,
    key: Option<Key>,
    /// The last measured velocity (m/s), repeated when the VO fails.
    velocity: Option<[f64; 2]>,
    /// Why the navigator stopped (a filter error), if it did.
    stopped: Option<String>,
}

impl<B: Backend> Navigator<B> {
    /// A navigator over `dem` with the filter `filter` from `prior`, for frames of
    /// `camera`; errors for invalid options or a filter that cannot be set up.
    pub fn new(
        backend: B,
        dem: Arc<Dem>,
        filter: FilterConfig,
        prior: Prior,
        camera: CameraModel,
        opts: NavOptions,
    ) -> Result<Self> {
        opts.validate()?;
        let bias_m = filter.noise.altimeter_bias;
        let mut vo_opts = opts.vo_options();
        if opts.altimeter_sigma_m == 0.0 {
            vo_opts.altimeter_sigma_m = filter.noise.altimeter_sigma;
        }
        Ok(Navigator {
            filter: Filter::new(backend, dem.clone(), filter, prior)?,
            dem,
            camera,
            opts,
            vo_opts,
            bias_m,
            attitudes: Series::new("attitude"),
            altimeter: Series::new("altimeter"),
            altitude: Series::new("altitude"),
            last_frame_s: None,
            frames: 0,
            key: None,
            velocity: None,
            stopped: None,
        })
    }

    /// The filter (its configuration, prior and stage times).
    pub fn filter(&self) -> &Filter<B> {
        &self.filter
    }

    /// Samples held (attitude, altimeter, altitude): bounded (module docs).
    pub fn buffered(&self) -> [usize; 3] {
        [
            self.attitudes.len(),
            self.altimeter.len(),
            self.altitude.len(),
        ]
    }

    /// A reset to a new fix: a new filter on `backend` from `prior` (the flight's
    /// filter configuration), as at the start of a flight; the next frame is a first
    /// frame (no VO step, the prior and the update). The samples pushed so far and the
    /// last frame's time are kept (frames and samples still go forward in time); a
    /// navigator stopped by a filter failure runs again. An error when the filter
    /// cannot be set up (the navigator is then unchanged).
    pub fn reset(&mut self, backend: B, prior: Prior) -> Result<()> {
        let cfg = self.filter.config().clone();
        self.filter = Filter::new(backend, self.dem.clone(), cfg, prior)?;
        self.key = None;
        self.velocity = None;
        self.stopped = None;
        Ok(())
    }

    /// An attitude `R_map←cam` at `t_s` (s); an error for a non-rotation or a time
    /// not after the last attitude.
    pub fn push_attitude(&mut self, t_s: f64, r_map_from_cam: Matrix3<f64>) -> Result<()> {
        let q = rotation_quaternion("attitude", &r_map_from_cam)?;
        self.attitudes.push(t_s, q)
    }

    /// A radar-altimeter reading (height above ground, m, in (0, 1e5)) at `t_s`.
    pub fn push_altimeter(&mut self, t_s: f64, agl_m: f64) -> Result<()> {
        if !(agl_m > 0.0 && agl_m < 1e5) {
            return Err(Error::invalid(
                "altimeter reading",
                format!("{agl_m} m at t = {t_s} s: must lie in (0, 1e5) m"),
            ));
        }
        self.altimeter.push(t_s, agl_m)
    }

    /// An altitude above the DEM's datum (m, in (−1e3, 1e5)) at `t_s`.
    pub fn push_altitude(&mut self, t_s: f64, alt_m: f64) -> Result<()> {
        if !(alt_m > -1e3 && alt_m < 1e5) {
            return Err(Error::invalid(
                "altitude reading",
                format!("{alt_m} m at t = {t_s} s: must lie in (−1e3, 1e5) m"),
            ));
        }
        self.altitude.push(t_s, alt_m)
    }

    /// One frame at `t_s` (module docs): an error for a time not after the last
    /// frame's, a frame whose size is not the camera's, or a filter failure.
    pub fn push_frame(&mut self, t_s: f64, image: Gray) -> Result<NavStep> {
        if let Some(why) = &self.stopped {
            return Err(Error::Numerical {
                stage: "navigator".into(),
                why: why.clone(),
            });
        }
        check_time("frame", t_s, self.last_frame_s)?;
        let (w, h) = (self.camera.width(), self.camera.height());
        if (image.width, image.height) != (w, h) {
            return Err(Error::invalid(
                "frame size",
                format!(
                    "the frame at t = {t_s} s is {}×{} px but the camera is {w}×{h} px",
                    image.width, image.height
                ),
            ));
        }
        let frame = Frame::new(image, &self.opts.frontend);
        let odo = match &self.key {
            None => None,
            Some(key) => Some(self.odometry(key, &frame, t_s)?),
        };
        let (terrain_height, reading) = self.measurement(t_s);
        let attitude_problem =
            (odo.is_none() && self.attitude(t_s).is_none()).then_some(NavStatus::NoAttitude);
        let status = odo
            .as_ref()
            .and_then(|o| o.problem)
            .or(attitude_problem)
            .or(reading)
            .unwrap_or(NavStatus::Ok);
        let step = Step {
            t: t_s,
            shift: odo.as_ref().map_or([0.0; 2], |o| o.shift),
            q: odo.as_ref().map(|o| o.vo.q_map),
            terrain_height_m: terrain_height,
        };
        let estimate = self.filter_step(&step)?;
        self.advance(frame, t_s, &estimate, odo.as_ref());
        Ok(NavStep {
            t_s,
            estimate,
            vo: odo.map(|o| o.vo),
            status,
        })
    }

    /// The attitude at `t_s`, if the samples give one.
    fn attitude(&self, t_s: f64) -> Option<Matrix3<f64>> {
        attitude_at(&self.attitudes, t_s, self.opts.sample_window_s)
    }

    /// The measured terrain height `alt − (agl − bias)` at `t_s`, or the status saying
    /// which reading is missing.
    fn measurement(&self, t_s: f64) -> (Option<f64>, Option<NavStatus>) {
        let w = self.opts.sample_window_s;
        match (
            self.altimeter.nearest(t_s, w),
            self.altitude.nearest(t_s, w),
        ) {
            (Some(agl), Some(alt)) => (Some(alt - (agl - self.bias_m)), None),
            (None, _) => (None, Some(NavStatus::NoAltimeter)),
            (Some(_), None) => (None, Some(NavStatus::NoAltitude)),
        }
    }

    /// The filter step, checked finite; any failure stops the navigator.
    fn filter_step(&mut self, step: &Step) -> Result<Estimate> {
        let out = self.filter.step(step).and_then(|e| {
            let m = &e.moments;
            let vals = m.mean.iter().chain(m.cov.iter().flatten()).chain(&m.mode);
            if vals.copied().all(f64::is_finite) {
                Ok(e)
            } else {
                Err(Error::Numerical {
                    stage: "navigator filter step".into(),
                    why: format!("t = {} s: non-finite estimate {m:?}", step.t),
                })
            }
        });
        if let Err(e) = &out {
            self.stopped = Some(format!(
                "stopped at t = {} s after a filter failure: {e}",
                step.t
            ));
        }
        out
    }

    /// The odometry of `frame` at `t_s` against the key frame (module docs, 1–2, and
    /// the repeated step).
    fn odometry(&self, key: &Key, frame: &Frame, t_s: f64) -> Result<Odometry> {
        let (Some(r1), Some(r2)) = (self.attitude(key.t_s), self.attitude(t_s)) else {
            return Ok(self.repeated(t_s, "none", NavStatus::NoAttitude));
        };
        let prediction = key.g_step.map(|g| g.pow(key.intervals + 1));
        let corr = match associate(&key.frame, frame, prediction.as_ref(), &self.opts.frontend) {
            Ok(c) => c,
            Err(f) => {
                let name = f.method.map_or("none", |m| m.name());
                return Ok(self.repeated(t_s, name, NavStatus::VoFailed(f.status.name())));
            }
        };
        let (p0, p1) = undistorted(&corr, &self.camera);
        let w = self.opts.sample_window_s;
        let ctx = PairContext {
            dem: &self.dem,
            intrinsics: &self.camera.pinhole.intrinsics,
            r_map_from_cam1: r1,
            r_map_from_cam2: r2,
            position: key.mean,
            position_cov: key.cov,
            altitude_m: self.altitude.nearest(key.t_s, w),
            altitude_sigma_m: self.opts.altitude_sigma_m,
            track_floor_px: self.opts.track_floor_px,
            plane_scale_sigma: self.opts.plane_scale_sigma,
            range_m: self
                .altimeter
                .nearest(key.t_s, w)
                .map(|a| a - self.bias_m)
                .filter(|r| *r > 0.0),
        };
        let mut vo = self.vo_opts;
        if let Some(r) = vo.estimate.ransac.as_mut() {
            r.seed = self.frames;
        }
        let frontend = corr.method.name();
        Ok(match solve(&p0, &p1, &ctx, &vo)? {
            Ok(s) => solved(s, key, frontend, corr.g),
            Err(Unsolved::Pair(p)) => self.repeated(t_s, frontend, NavStatus::VoFailed(p.name())),
            Err(Unsolved::NoRange) => self.repeated(t_s, frontend, NavStatus::NoAltimeter),
        })
    }

    /// The repeated step at `t_s`: the last velocity over the frame interval, with
    /// `failed_variance_m2` per axis.
    fn repeated(&self, t_s: f64, frontend: &'static str, problem: NavStatus) -> Odometry {
        let dt = self.last_frame_s.map_or(0.0, |t| t_s - t);
        let v = self.velocity.unwrap_or([0.0; 2]);
        let var = self.opts.failed_variance_m2;
        let cov = [[var, 0.0], [0.0, var]];
        let shift = [v[0] * dt, v[1] * dt];
        Odometry {
            shift,
            vo: VoStep {
                method: VoMethod::Repeated,
                frontend,
                inliers: 0,
                delta_map: shift,
                cov_map: cov,
                q_map: cov,
            },
            problem: Some(problem),
            solved: false,
            g_step: None,
        }
    }

    /// After the filter step of `frame` at `t_s`: the new key frame (or the old one
    /// kept across a featureless frame), the velocity, the pruned samples.
    fn advance(&mut self, frame: Frame, t_s: f64, est: &Estimate, odo: Option<&Odometry>) {
        let bridge = self
            .key
            .as_ref()
            .is_some_and(|k| k.intervals < MAX_BRIDGED_FRAMES);
        let keep_key =
            bridge && odo.is_some_and(|o| !o.solved) && frame.is_featureless(&self.opts.frontend);
        match (self.key.as_mut(), odo) {
            (Some(key), Some(o)) if keep_key => {
                key.since = [key.since[0] + o.shift[0], key.since[1] + o.shift[1]];
                key.intervals += 1;
            }
            (old, o) => {
                if let (Some(k), Some(o)) = (&old, o.filter(|o| o.solved)) {
                    let dt = t_s - k.t_s;
                    let d = [o.shift[0] + k.since[0], o.shift[1] + k.since[1]];
                    self.velocity = Some([d[0] / dt, d[1] / dt]);
                }
                self.key = Some(Key {
                    frame,
                    t_s,
                    mean: est.moments.mean,
                    cov: est.moments.cov,
                    since: [0.0; 2],
                    intervals: 0,
                    g_step: o.and_then(|o| o.g_step),
                });
            }
        }
        self.last_frame_s = Some(t_s);
        self.frames += 1;
        let cutoff = self.key.as_ref().map_or(t_s, |k| k.t_s) - self.opts.sample_window_s;
        self.attitudes.prune(cutoff, true);
        self.altimeter.prune(cutoff, false);
        self.altitude.prune(cutoff, false);
    }
}

/// The odometry of a solved pair: the shift `Δ − s` against the key frame.
fn solved(s: Solved, key: &Key, frontend: &'static str, g: Matrix3<f64>) -> Odometry {
    let shift = [s.delta[0] - key.since[0], s.delta[1] - key.since[1]];
    Odometry {
        shift,
        vo: VoStep {
            method: s.method,
            frontend,
            inliers: s.inliers,
            delta_map: shift,
            cov_map: s.cov,
            q_map: s.q,
        },
        problem: None,
        solved: true,
        g_step: (key.intervals == 0).then_some(g),
    }
}
