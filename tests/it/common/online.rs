//! The online tests' flight: one short rendered flight (`vtrn simulate --frames`),
//! simulated once per test binary and copied per test; a navigator over it, and the
//! online runner around it with every output captured.

use super::{s, scratch, stderr, vtrn};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use vtrn::nav::navigator::{NavOptions, NavStep, Navigator};
use vtrn::nav::offline::navigate;
use vtrn::nav::Telemetry;
use vtrn::online::follow::{FollowOptions, Follower};
use vtrn::online::frame_clock::{CsvTail, FrameClock};
use vtrn::online::link::{FixSink, TelemetrySource};
use vtrn::online::order::TelemetryQueue;
use vtrn::online::record::Recorder;
use vtrn::online::runner::{run, Inputs, Online, Outputs, RunOptions};
use vtrn::online::sinks::{EstimateLog, LogFormat};
use vtrn::online::stats::Summary;
use vtrn::pmf::backend::cpu::CpuBackend;
use vtrn::pmf::integrity::{IntegrityMonitor, IntegrityOptions};
use vtrn::pmf::FilterFile;
use vtrn::terrain::Dem;
use vtrn::vision::camera_file::CameraModel;
use vtrn::vision::image::load_luminance;

/// The AHRS noise of the flight (degrees per frame), given to every navigator.
pub const AHRS_SIGMA_DEG: f64 = 0.01;

/// Simulates the 6 s flight over the rough preset (seed 3; 7 frames at 1 Hz) into
/// scratch folder `name`, `altitude_m` above the mean terrain: `frames/` (with
/// frames.csv), `log.telemetry.csv`, `log.dem.tif`, `log.camera.toml`,
/// `log.filter.toml`.
fn simulate(name: &str, altitude_m: f64) -> PathBuf {
    let out = scratch(name);
    let scn = out.join("short.toml");
    std::fs::write(
        &scn,
        format!(
            "name = \"short\"\n[terrain]\npreset = \"rough\"\nseed = 7\n[trajectory]\nduration_s = 6.0\n\
             altitude_m = {altitude_m:?}\n[camera]\nmodel = \"render\"\nscale = \"depth\"\n\
             [attitude]\nsource = \"ahrs\"\nahrs_sigma_deg = 0.01\n"
        ),
    )
    .unwrap();
    let (log, frames) = (out.join("log.csv"), out.join("frames"));
    let o = vtrn(&[
        "simulate",
        s(&scn),
        "--seed",
        "3",
        "--out",
        s(&log),
        "--frames",
        s(&frames),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    out
}

/// A fresh copy of the flight (2 km above the terrain's mean) for `test`.
pub fn flight(test: &str) -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    copy(DIR.get_or_init(|| simulate("online-flight", 2000.0)), test)
}

/// A fresh copy of the same flight 350 m above the terrain's mean (a height above
/// ground a MAVLink DISTANCE_SENSOR can carry: at most 655 m) for `test`.
pub fn low_flight(test: &str) -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    copy(
        DIR.get_or_init(|| simulate("online-low-flight", 350.0)),
        test,
    )
}

/// A copy of the folder `src` (and its frames) in scratch folder `test`.
fn copy(src: &Path, test: &str) -> PathBuf {
    let dir = scratch(test);
    for sub in ["", "frames"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
        for e in std::fs::read_dir(src.join(sub)).unwrap() {
            let p = e.unwrap().path();
            if p.is_file() {
                std::fs::copy(&p, dir.join(sub).join(p.file_name().unwrap())).unwrap();
            }
        }
    }
    dir
}

/// A navigator over the flight in `dir` (CPU), its camera and its DEM.
pub fn navigator(dir: &Path) -> (Navigator<CpuBackend>, CameraModel, Arc<Dem>) {
    let cfg = FilterFile::load(&dir.join("log.filter.toml")).unwrap();
    let dem = Arc::new(vtrn::terrain::io::open(dir.join("log.dem.tif")).unwrap());
    let prior = cfg.prior_on(&dem).unwrap();
    let camera = CameraModel::load(&dir.join("log.camera.toml")).unwrap();
    let opts = NavOptions {
        ahrs_sigma_deg: AHRS_SIGMA_DEG,
        ..NavOptions::default()
    };
    let nav = Navigator::new(
        CpuBackend::new(),
        dem.clone(),
        cfg.tuning(),
        prior,
        camera,
        opts,
    );
    (nav.unwrap(), camera, dem)
}

/// What `vtrn nav` computes offline from `frames` (a directory with frames.csv) and
/// `telemetry`, with the telemetry up to `t + lead_s` before each frame.
pub fn offline(dir: &Path, frames: &Path, telemetry: &Path, lead_s: f64) -> Vec<NavStep> {
    let (mut nav, camera, _) = navigator(dir);
    let tel = Telemetry::read(telemetry).unwrap();
    let csv = frames.join("frames.csv");
    let list = vtrn::nav::frames::frame_times(frames, Some(&csv), None).unwrap();
    let images = list.iter().map(|(p, t)| (*t, move || load_luminance(p)));
    navigate(&mut nav, &tel, &camera.mount, lead_s, images, |_| {}).unwrap()
}

/// A writer the test can read back.
#[derive(Clone, Default)]
pub struct Captured(pub Arc<Mutex<Vec<u8>>>);

impl std::io::Write for Captured {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Captured {
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.0.lock().unwrap()).into_owned()
    }
}

/// What an online run gave: the summary, every navigated step (frame name, step), the
/// NDJSON log's rows and the status writer's text.
pub struct Ran {
    pub summary: Summary,
    pub steps: Vec<(String, NavStep)>,
    pub rows: Vec<serde_json::Value>,
    /// The log's lines as written.
    pub lines: Vec<String>,
    pub status: String,
}

/// The runner's set-up for a test: what to change from the defaults.
pub struct Setup<'a> {
    pub frames: PathBuf,
    pub follow: FollowOptions,
    pub opts: RunOptions,
    pub offset_s: f64,
    pub sinks: Vec<&'a mut dyn FixSink>,
    pub record: Option<Recorder>,
    pub stop: &'a std::sync::atomic::AtomicBool,
}

impl<'a> Setup<'a> {
    /// Every frame of `frames` in order (keep_all), ending 0.5 s after the last input.
    pub fn new(frames: PathBuf, stop: &'a std::sync::atomic::AtomicBool) -> Setup<'a> {
        Setup {
            frames,
            follow: FollowOptions {
                keep_all: true,
                settle: std::time::Duration::from_millis(50),
                ..FollowOptions::default()
            },
            opts: RunOptions {
                idle_timeout: Some(std::time::Duration::from_millis(500)),
                status_every: None,
                ..RunOptions::default()
            },
            offset_s: 0.0,
            sinks: Vec::new(),
            record: None,
            stop,
        }
    }

    /// Runs the flight in `dir` online from `source` (times from `frames/frames.csv`).
    pub fn run(self, dir: &Path, source: &mut dyn TelemetrySource) -> Ran {
        let (nav, camera, dem) = navigator(dir);
        let mut online = Online {
            nav,
            mount: camera.mount,
            dem,
            new_backend: Box::new(|| Ok(CpuBackend::new())),
            integrity: IntegrityMonitor::new(IntegrityOptions::default()),
        };
        let mut inputs = Inputs {
            follower: Follower::new(&self.frames, self.follow).unwrap(),
            clock: FrameClock::Csv(CsvTail::new(&self.frames.join("frames.csv"))),
            source,
            queue: TelemetryQueue::new(self.offset_s),
        };
        let (log, status) = (Captured::default(), Captured::default());
        let steps = Arc::new(Mutex::new(Vec::new()));
        let seen = steps.clone();
        let mut outputs = Outputs {
            log: Some(
                EstimateLog::to_writer(Box::new(log.clone()), LogFormat::Ndjson, "log").unwrap(),
            ),
            sinks: self.sinks,
            record: self.record,
            status: Box::new(status.clone()),
            on_step: Some(Box::new(move |name: &str, step: &NavStep| {
                seen.lock().unwrap().push((name.to_string(), *step))
            })),
        };
        let summary = run(
            &mut online,
            &mut inputs,
            &mut outputs,
            &self.opts,
            self.stop,
        )
        .unwrap();
        drop(outputs);
        let lines: Vec<String> = log.text().lines().map(str::to_string).collect();
        let rows = lines
            .iter()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let steps = steps.lock().unwrap().clone();
        Ran {
            summary,
            steps,
            rows,
            lines,
            status: status.text(),
        }
    }
}
