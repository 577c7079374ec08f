//! One simulated flight: truth, sensors, the three navigation solutions.
//!
//! Per camera frame k (times `t_k = k / rate`):
//! - **truth**: a constant-altitude track (straight line from `start_m` along
//!   `heading_deg`, or waypoints) at `speed_mps`; level flight, yaw = track direction;
//! - **radar altimeter**: `agl_k = alt − h(x_k) + bias + N(0, σ²)` with h the DEM;
//! - **camera + VO**: the features seen in frames k−1 and k with pixel noise, the
//!   homography VO of [`crate::vision::odometry`] (attitude chained from the
//!   homographies as in the paper, or from a noisy AHRS), scaled by the altimeter's
//!   range (bias removed); its map-frame displacement `u_k` and covariance. A frame
//!   pair the VO cannot solve (too few features, degenerate geometry) repeats the
//!   previous displacement with a 100 m² per-axis covariance and is counted;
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
use crate::pmf::filter::Estimate;
use crate::report::pcrb;
use crate::sensor_log::LogRow;
use crate::sim::ins;
use crate::sim::scenario::{AttitudeSource, BaselineStart, Scenario, Terrain, VoScale};
use crate::terrain::Dem;
use crate::vision::camera::{Attitude, CameraPose, PinholeCamera};
use crate::vision::features::{FeatureField, World};
use crate::vision::odometry::{VisualOdometry, VoOptions};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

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
}

/// Yaw (heading, rad clockwise from north) of the track at each frame.
fn headings(track: &[[f64; 2]]) -> Vec<f64> {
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

/// Mean DEM height (m) over the footprint of a level nadir camera at `pos` (map, m)
/// and altitude `alt` (m) with yaw `yaw` (rad, clockwise from north): 9×9 samples on
/// the ground rectangle `±(alt − h)·tan(fov/2)` (horizontal and vertical half-angles),
/// with h the height below, refined once with the mean. NaN when no sample has a
/// height.
pub fn footprint_mean_height(
    dem: &Dem,
    pos: [f64; 2],
    alt: f64,
    yaw: f64,
    tan_h: f64,
    tan_v: f64,
) -> f64 {
    let (s, c) = yaw.sin_cos();
    let mut h = dem.height_at(pos[0], pos[1]);
    for _ in 0..2 {
        if !h.is_finite() {
            return f64::NAN;
        }
        let r = (alt - h).max(1.0);
        let (hw, hh) = (r * tan_h, r * tan_v);
        let (mut sum, mut n) = (0.0, 0usize);
        for i in 0..9 {
            for j in 0..9 {
                // Across-track a, along-track b; heading (s, c) is the along-track axis.
                let a = (i as f64 / 4.0 - 1.0) * hw;
                let b = (j as f64 / 4.0 - 1.0) * hh;
                let v = dem.height_at(pos[0] + a * c + b * s, pos[1] - a * s + b * c);
                if v.is_finite() {
                    sum += v;
                    n += 1;
                }
            }
        }
        h = if n > 0 { sum / n as f64 } else { f64::NAN };
    }
    h
}

/// Simulates the sensors of run `seed` (see the module docs).
pub fn simulate(scn: &Scenario, terrain: &Terrain, seed: u64) -> Result<Flight> {
    let (times, truth) = truth_track(scn, terrain)?;
    let mut master = ChaCha8Rng::seed_from_u64(seed);
    let mut sub = || ChaCha8Rng::seed_from_u64(master.random::<u64>());
    let (mut r_feat, mut r_pix, mut r_alt, mut r_ins, mut r_prior, mut r_ahrs) =
        (sub(), sub(), sub(), sub(), sub(), sub());
    // The initial fix (its own sub-stream, so drawing it first changes no other draw).
    let p = &scn.filter.prior;
    let (zx, zy): (f64, f64) = (
        StandardNormal.sample(&mut r_prior),
        StandardNormal.sample(&mut r_prior),
    );
    let fix = [truth[0][0] + p.sigma_x * zx, truth[0][1] + p.sigma_y * zy];
    // Where the baselines start, as an offset from the true start.
    let start_err = match scn.baselines.start {
        BaselineStart::Fix => [fix[0] - truth[0][0], fix[1] - truth[0][1]],
        BaselineStart::Truth => [0.0, 0.0],
    };
    let dem = &terrain.dem;
    let alt = terrain.mean_height_m + scn.trajectory.altitude_m;
    let cam = &scn.camera;
    let camera = PinholeCamera::from_fov(
        cam.width_px as f64,
        cam.height_px as f64,
        cam.fov_deg.to_radians(),
    )?;
    let field = FeatureField::new(
        r_feat.random::<u64>(),
        cam.feature_density_per_km2 * 1e-6,
        FeatureField::DEFAULT_TILE_M,
    )?;
    let world = World::new(dem, field)?;
    let yaw = headings(&truth);
    let pose = |k: usize| {
        CameraPose::nadir(
            Vector3::new(truth[k][0], truth[k][1], alt),
            &Attitude {
                roll: 0.0,
                pitch: 0.0,
                yaw: yaw[k],
            },
        )
    };
    let bias = scn.altimeter.bias_m;
    let mut agl = Vec::with_capacity(truth.len());
    for p in &truth {
        let h = dem.height_at(p[0], p[1]);
        if !h.is_finite() {
            return Err(Error::invalid(
                "trajectory",
                format!("no terrain height at ({:.0}, {:.0})", p[0], p[1]),
            ));
        }
        if alt - h < 50.0 {
            return Err(Error::invalid(
                "trajectory",
                format!("altitude {alt:.0} m is within 50 m of the terrain ({h:.0} m)"),
            ));
        }
        let z: f64 = StandardNormal.sample(&mut r_alt);
        agl.push(alt - h + bias + scn.altimeter.sigma_m * z);
    }
    let ahrs_sigma = scn.attitude.ahrs_sigma_deg.to_radians();
    let mut perturb = |r: &Matrix3<f64>| -> Matrix3<f64> {
        let mut g = || -> f64 { StandardNormal.sample(&mut r_ahrs) };
        let w = Vector3::new(g(), g(), g()) * ahrs_sigma;
        Rotation3::new(w).matrix() * r
    };
    let p0 = pose(0);
    let vo_opts = VoOptions {
        pixel_sigma_px: Some(cam.pixel_sigma_px.max(1e-3)),
        altimeter_sigma_m: scn.altimeter.sigma_m,
        ahrs_sigma_deg: scn.attitude.ahrs_sigma_deg,
        ..VoOptions::default()
    };
    // The VO integrates from the true start; the vision-only baseline is this track
    // shifted by `start_err`. With `scale = "footprint"` the DEM footprint is therefore
    // looked up at the VO's drift-only position, standing in for the TRN-aided position a
    // real system would look it up at (both within metres of the truth once the TRN has
    // converged; the fix error itself, ~100 m, would bias the scale over rough relief).
    let mut vo = VisualOdometry::new(p0.position, p0.r_map_from_cam, vo_opts);
    let k = &camera.intrinsics;
    let (tan_h, tan_v) = (
        0.5 * cam.width_px as f64 / k.a,
        0.5 * cam.height_px as f64 / k.b,
    );
    // The plane distance the VO scales T/d with (see `VoScale`).
    let range = |vo: &VisualOdometry, k: usize| -> f64 {
        match cam.scale {
            VoScale::Altimeter => agl[k] - bias,
            VoScale::Footprint => {
                let h = footprint_mean_height(
                    dem,
                    [vo.position.x, vo.position.y],
                    alt,
                    yaw[k],
                    tan_h,
                    tan_v,
                );
                if h.is_finite() {
                    alt - h
                } else {
                    agl[k] - bias
                }
            }
        }
    };
    let mut log = Vec::with_capacity(truth.len());
    let mut vo_track = vec![[truth[0][0] + start_err[0], truth[0][1] + start_err[1]]];
    let mut vo_failures = 0;
    let mut last: ([f64; 2], [[f64; 2]; 2]) = ([0.0, 0.0], [[100.0, 0.0], [0.0, 100.0]]);
    let mut ahrs_prev = perturb(&p0.r_map_from_cam);
    for k in 0..truth.len() {
        let (dx, dy, q) = if k == 0 {
            (0.0, 0.0, [[0.0, 0.0], [0.0, 0.0]])
        } else {
            let (pa, pb) = (pose(k - 1), pose(k));
            let ahrs_next = perturb(&pb.r_map_from_cam);
            let ahrs = match scn.attitude.source {
                AttitudeSource::Ahrs => Some((ahrs_prev, ahrs_next)),
                AttitudeSource::Homography => None,
            };
            ahrs_prev = ahrs_next;
            let d_range = range(&vo, k - 1);
            let step = world
                .observe_pair(&camera, &pa, &pb, cam.pixel_sigma_px, &mut r_pix)
                .and_then(|obs| vo.step(&obs.p0, &obs.p1, &camera.intrinsics, d_range, ahrs));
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
                    last.1 = [[100.0, 0.0], [0.0, 100.0]];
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
            alt,
            agl: Some(agl[k]),
            truth: Some(truth[k]),
            q: Some(q),
        });
    }
    let ins_err = ins::position_errors(&scn.ins, &times, &mut r_ins);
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
        vo: vo_track,
        log,
        vo_failures,
    })
}

/// Runs the TRN filter over a simulated flight.
pub fn filter<B: Backend>(
    scn: &Scenario,
    terrain: &Terrain,
    flight: &Flight,
    backend: B,
) -> Result<Vec<Estimate>> {
    crate::pmf::replay::run(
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
    // kernel's spacing²/12 per axis.
    let s2 = scn.filter.noise.odometry_sigma.powi(2) + scn.filter.grid.spacing.powi(2) / 12.0;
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
