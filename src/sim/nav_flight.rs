//! A rendered flight (`[camera] model = "render"`) flown by the navigator: the
//! real-frame path of `vtrn nav`, fed from memory.
//!
//! Run `seed`'s sensors are drawn as for the point model ([`sensors::start`]: the fix,
//! the radar altimeter; [`sensors::ahrs_reading`] per frame with
//! `[attitude] ahrs_sigma_deg`, the pure-INS track), then written as a real flight
//! logs them: the telemetry of [`crate::sim::telemetry::flight_telemetry`] (the
//! altimeter, the altitude, the airframe attitude through the default nadir mount, the
//! truth; the rows `vtrn simulate --frames` writes to TELEMETRY.csv) and frame k
//! rendered at the true pose k with the run's frame noise ([`Renderer::render`], the
//! 8-bit values the PNGs hold). Both go through [`crate::nav::offline::navigate`] into
//! a [`Navigator`] with the scenario's filter, the prior at the fix and the plan's
//! [`crate::sim::plan::nav_options`]: the same calls `vtrn nav` makes with the files.
//!
//! The flight's sensor log holds the navigator's steps (`dx, dy` = the shift given to
//! the filter, `q` = its process noise before the filter's `odometry_sigma²`), so that
//! `vtrn replay` of the log gives the navigator's estimates; the vision-only baseline
//! is the fix (or the true start, `[baselines] start = "truth"`) plus the sum of those
//! shifts. A step the navigator repeated (method `repeated`) counts as a VO failure.
//! Everything is a function of the plan and `seed`: the renderer's rows and the front
//! end's tracks are computed in parallel with results independent of the threads.
//!
//! [`Renderer::render`]: crate::sim::frames::Renderer::render

use crate::error::{Error, Result};
use crate::nav::offline::navigate;
use crate::nav::{NavStep, Navigator, VoMethod};
use crate::pmf::backend::Backend;
use crate::pmf::filter::{Estimate, StageTimes};
use crate::sensor_log::LogRow;
use crate::sim::plan::{FlightPlan, Streams};
use crate::sim::sensors::{self, Flight};
use crate::sim::telemetry::flight_telemetry;

/// A rendered flight through the navigator.
pub struct Navigated {
    /// The flight (truth, sensors, the navigator's steps as its log, baselines).
    pub flight: Flight,
    /// The navigator's step at every frame (estimate, VO step, status).
    pub steps: Vec<NavStep>,
    /// The filter's estimate at every frame (the steps' estimates).
    pub estimates: Vec<Estimate>,
    /// Time spent in each filter stage.
    pub stages: StageTimes,
}

/// Flies run `seed` (a [`crate::sim::plan::run_seed`]) of the rendered `plan` through a
/// navigator on `backend` (module docs). An error for a plan without a rendered
/// camera, a track too close to the terrain, or a navigator error (a filter failure).
pub fn fly<B: Backend>(plan: &FlightPlan, seed: u64, backend: B) -> Result<Navigated> {
    let cam = plan.render.as_ref().ok_or_else(|| {
        Error::invalid(
            "[camera] model",
            "the navigator flies rendered frames: set model = \"render\"",
        )
    })?;
    let scn = plan.scn;
    let mut rng = Streams::new(seed);
    let start = sensors::start(plan, &mut rng)?;
    let sigma = scn.attitude.ahrs_sigma_deg.to_radians();
    let ahrs = cam
        .poses
        .iter()
        .map(|p| sensors::ahrs_reading(&p.r_map_from_cam, sigma, &mut rng.ahrs))
        .collect();
    let mut f = Flight {
        prior_mean: start.fix,
        times: plan.times.clone(),
        truth: plan.truth.clone(),
        ins: sensors::ins_track(plan, start.start_err, &mut rng),
        vo: Vec::new(),
        log: sensor_rows(plan, &start.agl),
        vo_failures: 0,
        ahrs,
    };
    let telemetry = flight_telemetry(scn, &f);
    let prior = scn.filter.prior.at(start.fix);
    let dem = plan.terrain.dem.clone();
    let mut nav = Navigator::new(backend, dem, scn.filter.tuning(), prior, cam.model, cam.nav)?;
    let noise = rng.frames;
    let frames = plan.times.iter().enumerate().map(|(k, &t)| {
        (t, move || {
            Ok(cam.renderer.render(&cam.poses[k], noise, k as u64))
        })
    });
    let window = cam.nav.sample_window_s;
    let steps = navigate(
        &mut nav,
        &telemetry,
        &cam.model.mount,
        window,
        frames,
        |_| {},
    )?;
    record_steps(&mut f, &steps, start.start_err);
    Ok(Navigated {
        flight: f,
        estimates: steps.iter().map(|s| s.estimate).collect(),
        stages: nav.filter().stage_times(),
        steps,
    })
}

/// The sensor log's rows before the VO: the altimeter, the altitude and the truth at
/// each frame, no displacement yet.
fn sensor_rows(plan: &FlightPlan, agl: &[f64]) -> Vec<LogRow> {
    plan.truth
        .iter()
        .enumerate()
        .map(|(k, p)| LogRow {
            line: k + 2,
            t: plan.times[k],
            dx: 0.0,
            dy: 0.0,
            alt: plan.alt,
            agl: Some(agl[k]),
            truth: Some(*p),
            q: Some([[0.0; 2]; 2]),
        })
        .collect()
}

/// Writes the navigator's steps into the flight: the log's shifts and process noise,
/// the vision-only track from the baselines' start, the repeated steps.
fn record_steps(f: &mut Flight, steps: &[NavStep], start_err: [f64; 2]) {
    let t0 = f.truth[0];
    let mut p = [t0[0] + start_err[0], t0[1] + start_err[1]];
    f.vo = Vec::with_capacity(steps.len());
    f.vo.push(p);
    for (row, step) in f.log.iter_mut().zip(steps).skip(1) {
        if let Some(vo) = &step.vo {
            row.dx = vo.delta_map[0];
            row.dy = vo.delta_map[1];
            row.q = Some(vo.q_map);
            p = [p[0] + vo.delta_map[0], p[1] + vo.delta_map[1]];
            if vo.method == VoMethod::Repeated {
                f.vo_failures += 1;
            }
        }
        f.vo.push(p);
    }
}
