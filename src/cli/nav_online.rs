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
use crate::pmf::backend::BackendKind;
use crate::pmf::integrity::{IntegrityMonitor, IntegrityOptions};
use crate::pmf::FilterFile;
use crate::vision::camera_file::CameraModel;
use clap::Args;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The online options of `vtrn nav` (with `--follow`).
#[derive(Debug, Clone, Args)]
pub struct OnlineArgs {
    /// Online: navigate the frames as they appear in --frames (see "Online" above);
    /// --out is then the estimate log (CSV, or NDJSON for .ndjson/.jsonl; `-` for
    /// stdout), one row per frame written and flushed as it is made.
    #[arg(long)]
    pub follow: bool,
    /// --follow: end after this many seconds without a new frame or reading
    /// [default: only on SIGINT/SIGTERM].
    #[arg(long, value_name = "S")]
    pub idle_timeout: Option<f64>,
    /// --follow: frames' clock = telemetry clock + this (s).
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    pub telemetry_offset_s: f64,
    /// --follow: longest wait (ms) of a ready frame for telemetry up to t + lead.
    #[arg(long, default_value_t = 200, value_name = "MS")]
    pub telemetry_wait_ms: u64,
    /// --follow: play --telemetry at this speed (1 real time, 0 every row at once).
    #[arg(long, default_value_t = 1.0)]
    pub play_speed: f64,
    /// --follow: navigate every frame in order, never drop (for replays: the queue of
    /// names grows when the navigator is slower than the camera).
    #[arg(long)]
    pub keep_all: bool,
    /// --follow: a frame without an end marker is ready once its size and time have
    /// not changed for this long (ms); also the wait between decode tries.
    #[arg(long, default_value_t = 200, value_name = "MS")]
    pub settle_ms: u64,
    /// --follow: decode tries before a frame is given up as unreadable.
    #[arg(long, default_value_t = 5)]
    pub retries: u32,
    /// --follow: keep every input as received in DIR (a new directory), replayable
    /// offline with DIR/nav-command.txt.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// --follow: a status line on stderr this often (s; 0 = never).
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    pub status_every_s: f64,
    /// --follow: the telemetry is stale at a frame with no reading this close before
    /// it (s): no fix is handed over.
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub stale_s: f64,
    /// --follow: also write the summary as JSON here.
    #[arg(long)]
    pub summary: Option<PathBuf>,
}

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

/// Runs `vtrn nav --follow`.
pub fn execute(a: NavArgs) -> Result<()> {
    let opts = run_options(&a)?;
    let cfg = FilterFile::load(&a.config)?;
    let camera = CameraModel::load(&a.camera)?;
    let mut source: Box<dyn TelemetrySource> = match &a.telemetry {
        Some(p) => Box::new(CsvSource::new(Telemetry::read(p)?, a.online.play_speed)?),
        None => {
            return Err(Error::invalid(
                "--follow",
                "needs --telemetry FILE (a TELEMETRY.csv played at its times)",
            ))
        }
    };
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
    let record = match &a.online.record {
        Some(dir) => {
            let mut r = Recorder::create(dir, start)?;
            r.command(&replay_options(&a, &opts));
            Some(r)
        }
        None => None,
    };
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
    for line in summary.lines() {
        eprintln!("{line}");
    }
    if let Some(p) = &a.online.summary {
        let json = serde_json::to_string_pretty(&summary)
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
