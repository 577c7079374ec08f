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

/// The telemetry source of the arguments.
fn telemetry_source(a: &NavArgs) -> Result<Box<dyn TelemetrySource>> {
    match &a.telemetry {
        Some(p) => Ok(Box::new(CsvSource::new(
            Telemetry::read(p)?,
            a.online.play_speed,
        )?)),
        None => Err(Error::invalid(
            "--follow",
            "needs --telemetry FILE (a TELEMETRY.csv played at its times)",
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
    let mut source = telemetry_source(&a)?;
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
        "vtrn nav --follow: frames from {} (times: {}), telemetry from {} (offset {} s, lead {} s); SIGINT or SIGTERM ends the run",
        a.frames.display(),
        clock.name(),
        a.telemetry.as_ref().map_or("-".into(), |p| p.display().to_string()),
        a.online.telemetry_offset_s,
        opts.lead_s
    );
    let mut sinks: Vec<Box<dyn FixSink>> = Vec::new();
    let mut inputs = Inputs {
        follower,
        clock,
        source: source.as_mut(),
        queue: TelemetryQueue::new(a.online.telemetry_offset_s),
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
