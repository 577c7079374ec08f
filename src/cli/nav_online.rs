//! `vtrn nav --follow`: the online runner ([`crate::online::runner`]) from the
//! command line — arguments → resolved options → [`runner::run`] → the summary.

use super::nav::NavArgs;
use crate::error::{Error, Result};
use crate::nav::navigator::{NavOptions, Navigator};
use crate::nav::telemetry::Telemetry;
use crate::online::csv_source::CsvSource;
use crate::online::follow::{FollowOptions, Follower};
use crate::online::frame_clock::{CsvTail, FrameClock};
use crate::online::link::{FixSink, TelemetrySource};
use crate::online::order::TelemetryQueue;
use crate::online::record::Recorder;
use crate::online::runner::{self, Inputs, Online, Outputs, RunOptions};
use crate::online::signal;
use crate::online::sinks::{EstimateLog, LogFormat};
use crate::online::stats::Summary;
use crate::pmf::backend::BackendKind;
use crate::pmf::integrity::{IntegrityMonitor, IntegrityOptions};
use crate::pmf::FilterFile;
use crate::terrain::Dem;
use crate::vision::camera_file::CameraModel;
use std::time::{Duration, Instant};

/// The run's timing from the arguments, checked.
fn run_options(a: &NavArgs) -> Result<RunOptions> {
    let o = &a.online;
    let secs = |name: &str, v: f64, max: f64| -> Result<Duration> {
        if v.is_finite() && (0.0..=max).contains(&v) {
            Ok(Duration::from_secs_f64(v))
        } else {
            Err(Error::invalid(
                name,
                format!("{v} s: must lie in [0, {max}] s"),
            ))
        }
    };
    let lead_s = a.lead_s.unwrap_or(RunOptions::default().lead_s);
    secs("--lead-s", lead_s, 3600.0)?;
    secs("--stale-s", o.stale_s, 3600.0)?;
    if !o.telemetry_offset_s.is_finite() {
        return Err(Error::invalid("--telemetry-offset-s", "must be finite"));
    }
    Ok(RunOptions {
        lead_s,
        telemetry_wait: Duration::from_millis(o.telemetry_wait_ms),
        stale_s: o.stale_s,
        idle_timeout: o
            .idle_timeout
            .map(|t| secs("--idle-timeout", t, 1e7))
            .transpose()?,
        status_every: Some(secs("--status-every-s", o.status_every_s, 1e7)?)
            .filter(|d| !d.is_zero()),
        ..RunOptions::default()
    })
}

/// The frames' clock: frames.csv, else the rate, else arrival (module docs of
/// [`crate::online::frame_clock`]).
fn frame_clock(a: &NavArgs, start: Instant) -> FrameClock {
    let csv = a.frames_csv.clone().or_else(|| {
        let p = a.frames.join(crate::nav::FRAMES_CSV);
        (a.frame_rate.is_none() && p.is_file()).then_some(p)
    });
    match (csv, a.frame_rate) {
        (Some(p), _) => FrameClock::Csv(CsvTail::new(&p)),
        (None, Some(hz)) => FrameClock::Rate { hz, next: 0 },
        (None, None) => FrameClock::Arrival { start },
    }
}

/// The telemetry source (a TELEMETRY.csv played at its times, or MAVLink), the fix
/// sinks (MAVLink), and what the source is, for the start-up line.
type Endpoints = (Box<dyn TelemetrySource>, Vec<Box<dyn FixSink>>, String);

/// The endpoints of the arguments over `dem`.
fn endpoints(a: &NavArgs, dem: &Dem) -> Result<Endpoints> {
    let m = &a.online.mavlink;
    let (input, output) = match m.any() {
        true => super::nav_mavlink::open(m, &super::nav_mavlink::config(m, dem)?)?,
        false => (None, None),
    };
    let sinks: Vec<Box<dyn FixSink>> = output
        .into_iter()
        .map(|o| Box::new(o) as Box<dyn FixSink>)
        .collect();
    match (&a.telemetry, input) {
        (Some(p), None) => {
            let src = CsvSource::new(Telemetry::read(p)?, a.online.play_speed)?;
            Ok((Box::new(src), sinks, p.display().to_string()))
        }
        (None, Some(i)) => {
            let name = format!("MAVLink {}", m.mavlink_in.as_deref().unwrap_or(""));
            Ok((Box::new(i), sinks, name))
        }
        (Some(_), Some(_)) => Err(Error::invalid(
            "--follow",
            "give --telemetry or --mavlink-in, not both",
        )),
        (None, None) => Err(Error::invalid(
            "--follow",
            "needs --telemetry FILE (a TELEMETRY.csv played at its times) or --mavlink-in",
        )),
    }
}

/// The recorder of `--record`, with its nav-command.txt.
fn recorder(a: &NavArgs, opts: &RunOptions, start: Instant) -> Result<Option<Recorder>> {
    let Some(dir) = &a.online.record else {
        return Ok(None);
    };
    let mut r = Recorder::create(dir, start)?;
    r.command(&replay_options(a, opts));
    Ok(Some(r))
}

/// Runs `vtrn nav --follow`.
pub fn execute(a: NavArgs) -> Result<()> {
    let opts = run_options(&a)?;
    let cfg = FilterFile::load(&a.config)?;
    let camera = CameraModel::load(&a.camera)?;
    if let Some(hz) = a.frame_rate {
        if !crate::nav::frames::FRAME_RATE_RANGE.contains(hz) {
            return Err(Error::invalid(
                "--frame-rate",
                format!("{hz} Hz: must lie in (0, 1e4] Hz"),
            ));
        }
    }
    let follow = FollowOptions {
        settle: Duration::from_millis(a.online.settle_ms),
        retries: a.online.retries,
        keep_all: a.online.keep_all,
    };
    let follower = Follower::new(&a.frames, follow)?;
    super::warn_all(&cfg.slow_warnings());
    let (dem, prior) = super::replay::dem_and_prior(&a.dem, &cfg, &a.config)?;
    let (mut source, mut sinks, from) = endpoints(&a, &dem)?;
    let nav_opts = NavOptions {
        pixel_sigma_px: a.pixel_sigma,
        ahrs_sigma_deg: a.ahrs_sigma_deg,
        sample_window_s: a.window,
        ..NavOptions::default()
    };
    let device = a.device.clone();
    let backend = device.select_backend(BackendKind::Auto)?;
    let nav = Navigator::new(backend, dem.clone(), cfg.tuning(), prior, camera, nav_opts)?;
    let start = Instant::now();
    let mut online = Online {
        nav,
        mount: camera.mount,
        dem,
        new_backend: Box::new(move || device.select_backend(BackendKind::Auto)),
        integrity: IntegrityMonitor::new(IntegrityOptions::default()),
    };
    let clock = frame_clock(&a, start);
    let log = EstimateLog::create(&a.out, LogFormat::of(&a.out))?;
    let record = recorder(&a, &opts, start)?;
    eprintln!(
        "vtrn nav --follow: frames from {} (times: {}), telemetry from {} ({}, lead {} s); SIGINT or SIGTERM ends the run",
        a.frames.display(),
        clock.name(),
        from,
        offset_name(&a),
        opts.lead_s
    );
    let mut inputs = Inputs {
        follower,
        clock,
        source: source.as_mut(),
        queue: match a.online.telemetry_offset_auto {
            true => TelemetryQueue::auto_offset(start),
            false => TelemetryQueue::new(a.online.telemetry_offset_s),
        },
    };
    let mut outputs = Outputs {
        log: Some(log),
        sinks: sinks
            .iter_mut()
            .map(|s| s.as_mut() as &mut dyn FixSink)
            .collect(),
        record,
        status: Box::new(std::io::stderr()),
        on_step: None,
    };
    let stop = signal::install();
    let summary = runner::run(&mut online, &mut inputs, &mut outputs, &opts, stop)?;
    report(&a, &summary)
}

/// The offset as the start-up line says it.
fn offset_name(a: &NavArgs) -> String {
    match a.online.telemetry_offset_auto {
        true => "offset from the first reading's arrival".into(),
        false => format!("offset {} s", a.online.telemetry_offset_s),
    }
}

/// The summary on stderr, and as JSON with `--summary`.
fn report(a: &NavArgs, summary: &Summary) -> Result<()> {
    for line in summary.lines() {
        eprintln!("{line}");
    }
    if let Some(p) = &a.online.summary {
        let json = serde_json::to_string_pretty(summary)
            .map_err(|e| Error::invalid("summary", e.to_string()))?;
        crate::fsio::write_atomic(p, json.as_bytes())?;
    }
    Ok(())
}

/// The `vtrn nav` options that replay a recording of this run (nav-command.txt).
fn replay_options(a: &NavArgs, o: &RunOptions) -> String {
    let mut s = format!(
        "--dem {} --camera {} --config {} --window {} --lead-s {} --ahrs-sigma-deg {}",
        a.dem.display(),
        a.camera.display(),
        a.config.display(),
        a.window,
        o.lead_s,
        a.ahrs_sigma_deg
    );
    if let Some(b) = a.device.backend {
        if let Some(v) = clap::ValueEnum::to_possible_value(&b) {
            s.push_str(&format!(" --backend {}", v.get_name()));
        }
    }
    if let Some(p) = a.pixel_sigma {
        s.push_str(&format!(" --pixel-sigma {p}"));
    }
    s.push_str(" --out EST.csv");
    s
}
