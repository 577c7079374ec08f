//! What a simulated run's sensors give, shared by the point model
//! ([`crate::sim::flight`]) and the rendered flights of the navigator
//! ([`crate::sim::nav_flight`]): the flight record ([`Flight`]), the run's start (the
//! initial fix, the baselines' offset, the radar altimeter, [`start`]), the pure-INS
//! track and the AHRS readings. The draws come from the run's [`Streams`], one
//! stream per sensor.

use crate::error::{Error, Result};
use crate::sensor_log::LogRow;
use crate::sim::ins;
use crate::sim::plan::{FlightPlan, Streams, MIN_CLEARANCE_M};
use crate::sim::scenario::{BaselineStart, Scenario};
use crate::terrain::Dem;
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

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

/// Where a run starts: the initial fix, the baselines' offset from the true start,
/// and the radar altimeter's readings, drawn from the run's streams.
pub struct Start {
    /// The initial fix `x̂_0` (map, m), the TRN prior's mean.
    pub fix: [f64; 2],
    /// Where the baselines start, as an offset from the true start (m).
    pub start_err: [f64; 2],
    /// The radar altimeter's reading at each frame (m).
    pub agl: Vec<f64>,
}

/// The start of a run of `plan` ([`Start`]), from the prior and altimeter streams.
pub fn start(plan: &FlightPlan, rng: &mut Streams) -> Result<Start> {
    let (scn, truth) = (plan.scn, &plan.truth);
    // The initial fix (its own sub-stream, so drawing it first changes no other draw).
    let p = &scn.filter.prior;
    let (zx, zy): (f64, f64) = (
        StandardNormal.sample(&mut rng.prior),
        StandardNormal.sample(&mut rng.prior),
    );
    let fix = [truth[0][0] + p.sigma_x * zx, truth[0][1] + p.sigma_y * zy];
    let start_err = match scn.baselines.start {
        BaselineStart::Fix => [fix[0] - truth[0][0], fix[1] - truth[0][1]],
        BaselineStart::Truth => [0.0, 0.0],
    };
    let agl = altimeter_readings(scn, &plan.terrain.dem, truth, plan.alt, &mut rng.altimeter)?;
    Ok(Start {
        fix,
        start_err,
        agl,
    })
}

/// The pure-INS track of a run: truth + the INS error ([`ins::position_errors`]) +
/// the baselines' start offset.
pub fn ins_track(plan: &FlightPlan, start_err: [f64; 2], rng: &mut Streams) -> Vec<[f64; 2]> {
    let ins_err = ins::position_errors(&plan.scn.ins, &plan.times, &mut rng.ins);
    plan.truth
        .iter()
        .zip(&ins_err)
        .map(|(t, e)| [t[0] + start_err[0] + e[0], t[1] + start_err[1] + e[1]])
        .collect()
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

/// The seed of the sensor noise of run `seed`'s rendered frames (frame k is
/// `renderer.render(&pose_k, frame_noise_seed(seed), k)`).
pub fn frame_noise_seed(seed: u64) -> u64 {
    Streams::new(seed).frames
}

/// An AHRS reading of the camera-to-map rotation `r`: `r` turned by a rotation vector
/// of three independent `N(0, sigma_rad²)` components, drawn from `rng` in x, y, z order.
pub fn ahrs_reading(r: &Matrix3<f64>, sigma_rad: f64, rng: &mut ChaCha8Rng) -> Matrix3<f64> {
    let mut g = || -> f64 { StandardNormal.sample(&mut *rng) };
    let w = Vector3::new(g(), g(), g()) * sigma_rad;
    Rotation3::new(w).matrix() * r
}
