//! The online loop: frames from a [`Follower`], telemetry from a [`TelemetrySource`],
//! one [`Navigator`]; each estimate written and flushed as it is made.
//!
//! Each turn of the loop: poll the source (at most [`RunOptions::poll`]), hold what
//! arrived ([`super::order`]), scan the directory, take the next frame when none is in
//! hand (the newest ready one: the older ones are dropped, [`super::follow`]), and
//! navigate the frame in hand once the telemetry has reached `t + lead` or it has
//! waited [`RunOptions::telemetry_wait`]. A frame whose time is not after the last
//! navigated frame's is skipped (`out_of_order`: a clock that jumped back).
//!
//! Per navigated frame: the integrity ([`IntegrityMonitor`]), the log row, the
//! [`Fix`] to every [`FixSink`] — unless the telemetry is *stale* (no reading within
//! [`RunOptions::stale_s`] before the frame, up to `t + lead`): then the row says so
//! and no fix is handed over. A sink or log that fails is counted and warned about
//! (once per kind of failure) and the run goes on. A reset ([`LinkEvent::Reset`])
//! re-initialises the filter before the next frame ([`Navigator::reset`]).
//!
//! The run ends on the stop flag (SIGINT / SIGTERM, [`super::signal`]) or after
//! [`RunOptions::idle_timeout`] without a new frame or reading; the frame in hand is
//! finished, the outputs flushed, and the [`Summary`] returned.
//!
//! [`LinkEvent::Reset`]: super::link::LinkEvent::Reset

use super::follow::{ArrivedFrame, Follower};
use super::frame_clock::{FrameClock, FrameTime};
use super::link::{Fix, FixSink, TelemetrySource};
use super::order::{Reading, ResetCmd, TelemetryQueue};
use super::record::Recorder;
use super::sinks::{EstimateLog, Row};
use super::stats::{Stats, Summary};
use crate::error::Result;
use crate::nav::navigator::{NavStep, Navigator};
use crate::pmf::backend::Backend;
use crate::pmf::config::{Prior, PriorConfig};
use crate::pmf::integrity::{Integrity, IntegrityMonitor};
use crate::terrain::Dem;
use crate::vision::mount::CameraMount;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The loop's timing (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    /// A frame at `t` waits for telemetry up to `t + lead_s` (s, ≥ 0). Default 0.05.
    pub lead_s: f64,
    /// Longest wait for that telemetry after the frame is ready. Default 200 ms.
    pub telemetry_wait: Duration,
    /// Telemetry is stale at a frame with no reading in `[t − stale_s, t + lead]`.
    /// Default 1 s.
    pub stale_s: f64,
    /// End after this long without a new frame or reading (`None`: only on a signal).
    pub idle_timeout: Option<Duration>,
    /// A status line this often on the status writer (`None`: never). Default 5 s.
    pub status_every: Option<Duration>,
    /// Longest poll of the source per turn. Default 2 ms.
    pub poll: Duration,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            lead_s: 0.05,
            telemetry_wait: Duration::from_millis(200),
            stale_s: 1.0,
            idle_timeout: None,
            status_every: Some(Duration::from_secs(5)),
            poll: Duration::from_millis(2),
        }
    }
}

/// The navigating side: the navigator and what a frame or a reset needs.
pub struct Online<B: Backend> {
    pub nav: Navigator<B>,
    pub mount: CameraMount,
    pub dem: Arc<Dem>,
    /// A fresh backend for a reset.
    pub new_backend: Box<dyn FnMut() -> Result<B>>,
    pub integrity: IntegrityMonitor,
}

/// Where frames and telemetry come from.
pub struct Inputs<'a> {
    pub follower: Follower,
    pub clock: FrameClock,
    pub source: &'a mut dyn TelemetrySource,
    pub queue: TelemetryQueue,
}

/// What sees every navigated frame: its file name and its step.
pub type OnStep<'a> = Box<dyn FnMut(&str, &NavStep) + 'a>;

/// Where results go. `on_step` sees every navigated frame (tests, tools).
pub struct Outputs<'a> {
    pub log: Option<EstimateLog>,
    pub sinks: Vec<&'a mut dyn FixSink>,
    pub record: Option<Recorder>,
    pub status: Box<dyn Write + 'a>,
    pub on_step: Option<OnStep<'a>>,
}

/// The frame in hand.
struct Hand {
    frame: ArrivedFrame,
    t_s: Option<f64>,
    since: Instant,
}

/// What the loop carries between turns.
struct State {
    stats: Stats,
    hand: Option<Hand>,
    last_input: Instant,
    last_status: Instant,
    last_tick: Instant,
    last_frame_s: Option<f64>,
    stale: bool,
    /// Failures already warned about (one line per kind).
    warned: Vec<&'static str>,
}

/// Runs the loop until `stop` or the idle timeout (module docs).
pub fn run<B: Backend>(
    o: &mut Online<B>,
    input: &mut Inputs,
    out: &mut Outputs,
    opts: &RunOptions,
    stop: &AtomicBool,
) -> Result<Summary> {
    let now = Instant::now();
    let mut st = State {
        stats: Stats::default(),
        hand: None,
        last_input: now,
        last_status: now,
        last_tick: now,
        last_frame_s: None,
        stale: false,
        warned: Vec::new(),
    };
    let ended = loop {
        if stop.load(Ordering::SeqCst) {
            break Ok(());
        }
        if let Err(e) = turn(o, input, out, opts, &mut st) {
            break Err(e);
        }
        let idle = opts
            .idle_timeout
            .is_some_and(|t| st.hand.is_none() && st.last_input.elapsed() >= t);
        if idle {
            break Ok(());
        }
    };
    if let Some(h) = st.hand.take() {
        if let Some(t) = h.t_s {
            navigate(o, input, out, opts, &mut st, h.frame, t);
        }
    }
    let summary = summary_of(o, input, out, &st);
    let _ = writeln!(out.status, "{}", summary.status_line(st.stale));
    ended.map(|_| summary)
}

/// One turn of the loop (module docs).
fn turn<B: Backend>(
    o: &mut Online<B>,
    input: &mut Inputs,
    out: &mut Outputs,
    opts: &RunOptions,
    st: &mut State,
) -> Result<()> {
    let events = input.source.poll(opts.poll)?;
    let now = Instant::now();
    if !events.is_empty() {
        st.last_input = now;
    }
    input.queue.ingest(&events);
    for (what, t, why) in input.queue.rejected() {
        if let Some(r) = out.record.as_mut() {
            r.arrival(what, "", Some(t), now, why, "");
        }
    }
    input.follower.scan(now)?;
    if st.hand.is_none() {
        if let Some(frame) = input.follower.take(now) {
            st.last_input = now;
            st.hand = Some(Hand {
                frame,
                t_s: None,
                since: now,
            });
        }
    }
    for (name, why) in input.follower.discards() {
        st.last_input = now;
        input.clock.skip(&name);
        let detail = match &why {
            super::follow::Discard::Unreadable(m) => m.clone(),
            _ => String::new(),
        };
        discard(out, st, &input.follower, &name, why.name(), &detail);
    }
    match due(input, st, opts, now)? {
        Due::Wait => {}
        Due::Now(t) => {
            let h = st
                .hand
                .take()
                .expect("due is Now only with a frame in hand");
            navigate(o, input, out, opts, st, h.frame, t);
        }
        Due::Discard(h, why) => {
            let detail = h.t_s.map(|t| format!("t_s {t}")).unwrap_or_default();
            discard(out, st, &input.follower, &h.frame.name, why, &detail);
        }
    }
    periodic(o, input, out, opts, st, now);
    Ok(())
}

/// What to do with the frame in hand.
enum Due {
    Wait,
    Now(f64),
    /// Discard it: no time, or out of order.
    Discard(Hand, &'static str),
}

/// Whether the frame in hand is to be navigated now (module docs).
fn due(input: &mut Inputs, st: &mut State, opts: &RunOptions, now: Instant) -> Result<Due> {
    let Some(h) = st.hand.as_mut() else {
        return Ok(Due::Wait);
    };
    if h.t_s.is_none() {
        match input.clock.time_of(&h.frame.name, h.frame.arrived, now)? {
            FrameTime::At(t) => {
                h.t_s = Some(t);
                h.since = now;
            }
            FrameTime::Wait => return Ok(Due::Wait),
            FrameTime::Missing => {
                return Ok(Due::Discard(st.hand.take().expect("in hand"), "no_time"))
            }
        }
    }
    let t = h.t_s.expect("set above");
    if st.last_frame_s.is_some_and(|l| t <= l) {
        return Ok(Due::Discard(
            st.hand.take().expect("in hand"),
            "out_of_order",
        ));
    }
    let reached = input.source.finished()
        || input
            .queue
            .reached(t + opts.lead_s, input.source.horizon_s())
        || now.duration_since(h.since) >= opts.telemetry_wait;
    Ok(if reached { Due::Now(t) } else { Due::Wait })
}

/// Logs (and records) a frame not navigated.
fn discard(out: &mut Outputs, st: &mut State, f: &Follower, name: &str, why: &str, detail: &str) {
    match why {
        "dropped" => st.stats.dropped += 1,
        "incomplete" => st.stats.incomplete += 1,
        "out_of_order" => st.stats.out_of_order += 1,
        "unreadable" => st.stats.unreadable += 1,
        _ => st.stats.no_time += 1,
    }
    let row = Row {
        frame: name.to_string(),
        status: why.to_string(),
        detail: (!detail.is_empty()).then(|| detail.to_string()),
        ..Row::default()
    };
    write_row(out, st, &row);
    if let Some(r) = out.record.as_mut() {
        r.discarded(&f.dir().join(name), name, why, detail);
    }
}

/// Writes a log row; a failure is counted and warned about once.
fn write_row(out: &mut Outputs, st: &mut State, row: &Row) {
    if let Some(log) = out.log.as_mut() {
        if let Err(e) = log.write(row) {
            st.stats.output_errors += 1;
            warn_once(
                &mut out.status,
                &mut st.warned,
                "log",
                &format!("estimate log: {e} (rows are lost; navigating on)"),
            );
        }
    }
}

/// One warning line per kind of failure.
fn warn_once(w: &mut dyn Write, warned: &mut Vec<&'static str>, kind: &'static str, msg: &str) {
    if !warned.contains(&kind) {
        warned.push(kind);
        let _ = writeln!(w, "vtrn nav: warning: {msg}");
    }
}

/// Navigates one frame at `t` (module docs): resets, telemetry, the step, the outputs.
fn navigate<B: Backend>(
    o: &mut Online<B>,
    input: &mut Inputs,
    out: &mut Outputs,
    opts: &RunOptions,
    st: &mut State,
    frame: ArrivedFrame,
    t: f64,
) {
    for reset in input.queue.resets() {
        apply_reset(o, out, st, &reset);
    }
    let readings = input.queue.take_until(t + opts.lead_s);
    give(o, &readings);
    if let Some(r) = out.record.as_mut() {
        r.readings(&readings);
    }
    st.stale = !input
        .queue
        .last_given_s()
        .is_some_and(|l| l >= t - opts.stale_s);
    let ArrivedFrame {
        name,
        bytes,
        arrived,
        image,
        ..
    } = frame;
    let step = o.nav.push_frame(t, image);
    let latency_s = arrived.elapsed().as_secs_f64();
    match step {
        Ok(step) => {
            if let Some(r) = out.record.as_mut() {
                r.frame(&name, t, &bytes, arrived);
            }
            if let Some(prev) = st.last_frame_s {
                st.stats.flown_s += t - prev;
                if o.integrity.status() == Integrity::Converged {
                    st.stats.converged_s += t - prev;
                }
            }
            st.last_frame_s = Some(t);
            let integrity = o.integrity.observe(&step.estimate);
            emit(o, out, st, (&name, arrived), &step, integrity);
            if let Some(f) = out.on_step.as_mut() {
                f(&name, &step);
            }
        }
        Err(e) => {
            st.stats.frame_errors += 1;
            let row = Row {
                frame: name,
                t_s: Some(t),
                status: "error".into(),
                latency_ms: Some(latency_s * 1e3),
                detail: Some(e.to_string()),
                ..Row::default()
            };
            write_row(out, st, &row);
        }
    }
    record_failure(out, st);
}

/// Gives readings to the navigator in time order; one it refuses is dropped (it was
/// checked already, so only a navigator's own limit can refuse it).
fn give<B: Backend>(o: &mut Online<B>, readings: &[Reading]) {
    use super::order::Value;
    for r in readings {
        let _ = match r.value {
            Value::Altimeter(a) => o.nav.push_altimeter(r.t_s, a),
            Value::Altitude(a) => o.nav.push_altitude(r.t_s, a),
            _ => {
                let att = r.value.attitude().expect("an attitude value");
                o.nav.push_attitude(r.t_s, o.mount.camera_to_map(&att))
            }
        };
    }
}

/// The log row and the fix of a navigated frame.
fn emit<B: Backend>(
    o: &Online<B>,
    out: &mut Outputs,
    st: &mut State,
    (name, arrived): (&str, Instant),
    step: &NavStep,
    integrity: Integrity,
) {
    let m = &step.estimate.moments;
    let lat_lon = o.dem.frame().map(|f| {
        let (lat, lon) = f.to_geographic(m.mean[0], m.mean[1]);
        [lat, lon]
    });
    let latency_s = arrived.elapsed().as_secs_f64();
    let row = Row {
        frame: name.to_string(),
        t_s: Some(step.t_s),
        status: status_name(step),
        integrity: Some(integrity.name()),
        stale: st.stale,
        x_m: Some(m.mean[0]),
        y_m: Some(m.mean[1]),
        var_x_m2: Some(m.cov[0][0]),
        cov_xy_m2: Some(m.cov[0][1]),
        var_y_m2: Some(m.cov[1][1]),
        lat_deg: lat_lon.map(|l| l[0]),
        lon_deg: lat_lon.map(|l| l[1]),
        vo_method: step.vo.map(|v| v.method.name()),
        latency_ms: Some(latency_s * 1e3),
        detail: None,
    };
    write_row(out, st, &row);
    st.stats.processed += 1;
    st.stats.latency.add(latency_s);
    if st.stale {
        st.stats.stale += 1;
        return;
    }
    let fix = Fix {
        t_s: step.t_s,
        xy_m: m.mean,
        cov_m2: m.cov,
        lat_lon_deg: lat_lon,
        alt_m: None,
        integrity,
        latency_s,
    };
    for sink in out.sinks.iter_mut() {
        if let Err(e) = sink.fix(&fix) {
            st.stats.sink_errors += 1;
            warn_once(
                &mut out.status,
                &mut st.warned,
                "sink",
                &format!("fix output: {e} (counted; navigating on)"),
            );
        }
    }
}

/// `ok`, or the status with its reason (`vo_failed:<why>`), as `vtrn nav` writes it.
fn status_name(step: &NavStep) -> String {
    match step.status {
        crate::nav::navigator::NavStatus::VoFailed(why) => format!("vo_failed:{why}"),
        s => s.name().to_string(),
    }
}

/// Re-initialises the filter at a reset's fix; a reset out of range is refused.
fn apply_reset<B: Backend>(o: &mut Online<B>, out: &mut Outputs, st: &mut State, r: &ResetCmd) {
    let ok = r.xy_m.iter().all(|v| PriorConfig::XY.contains(*v))
        && PriorConfig::SIGMA.contains(r.sigma_m);
    let done = ok
        && (o.new_backend)()
            .and_then(|b| {
                o.nav.reset(
                    b,
                    Prior {
                        mean: r.xy_m,
                        sigma: [r.sigma_m; 2],
                    },
                )
            })
            .is_ok();
    if done {
        o.integrity.reset();
        st.stats.resets += 1;
    }
    let outcome = if done { "reset" } else { "refused" };
    let _ = writeln!(
        out.status,
        "vtrn nav: reset to x {} m, y {} m, σ {} m: {outcome}",
        r.xy_m[0], r.xy_m[1], r.sigma_m
    );
    if let Some(rec) = out.record.as_mut() {
        let detail = format!("x {} y {} sigma {}", r.xy_m[0], r.xy_m[1], r.sigma_m);
        rec.arrival("reset", "", Some(r.t_s), r.at, outcome, &detail);
    }
}

/// Says once that `--record` stopped.
fn record_failure(out: &mut Outputs, st: &mut State) {
    if let Some(why) = out.record.as_ref().and_then(|r| r.failed()) {
        let msg = format!("--record stopped: {why}; navigating on without recording");
        warn_once(&mut out.status, &mut st.warned, "record", &msg);
    }
}

/// Heartbeats (at least once a second) and the status line.
fn periodic<B: Backend>(
    o: &Online<B>,
    input: &mut Inputs,
    out: &mut Outputs,
    opts: &RunOptions,
    st: &mut State,
    now: Instant,
) {
    if now.duration_since(st.last_tick) >= Duration::from_millis(200) {
        st.last_tick = now;
        let integrity = o.integrity.status();
        for sink in out.sinks.iter_mut() {
            if let Err(e) = sink.tick(now, integrity) {
                st.stats.sink_errors += 1;
                warn_once(
                    &mut out.status,
                    &mut st.warned,
                    "tick",
                    &format!("fix output: {e} (counted; navigating on)"),
                );
            }
        }
    }
    if opts
        .status_every
        .is_some_and(|e| now.duration_since(st.last_status) >= e)
    {
        st.last_status = now;
        let stale = st.stale || now.duration_since(st.last_input).as_secs_f64() > opts.stale_s;
        let s = summary_of(o, input, out, st);
        let _ = writeln!(out.status, "{}", s.status_line(stale));
    }
}

/// The summary so far.
fn summary_of<B: Backend>(o: &Online<B>, input: &Inputs, out: &Outputs, st: &State) -> Summary {
    st.stats.summary(
        o.integrity.status(),
        input.queue.counters,
        input.source.counters(),
        out.sinks.iter().map(|s| s.counters()).collect(),
        out.record
            .as_ref()
            .and_then(|r| r.failed().map(str::to_string)),
    )
}
