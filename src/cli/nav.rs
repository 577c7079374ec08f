//! `vtrn nav`: camera frames + telemetry + DEM → positions, through one
//! [`Navigator`] (front end, VO with DEM depths at the filter's estimate, filter step).

use crate::error::{Error, Result};
use crate::nav::frames::{default_frames_csv, frame_times};
use crate::nav::navigator::{NavOptions, NavStep, Navigator};
use crate::nav::offline::{navigate, truth_at};
use crate::nav::telemetry::Telemetry;
use crate::pmf::backend::BackendKind;
use crate::pmf::FilterFile;
use crate::report::estimates::error_summary_of;
use crate::report::geojson::{self, Track};
use crate::report::nav as nav_report;
use crate::report::plots::{track_map, Series, TRN_COLOR, TRUE_COLOR};
use crate::terrain::Dem;
use crate::vision::camera_file::CameraModel;
use crate::vision::image::load_luminance;
use clap::Args;
use std::path::{Path, PathBuf};

/// Long help of `vtrn nav`.
pub const LONG_HELP: &str = "\
Navigate a flight from its camera frames, its telemetry and an elevation model: every
frame goes through one navigator that owns the flight's state (the image front end's
previous frame, the visual odometry, the point-mass filter). Per frame: features are
associated with the previous frame, the camera's displacement is solved with each
feature's depth cast along its ray into the DEM from the filter's current estimate
(the estimate's uncertainty times the local slope enters the step's covariance; the
homography plane at the altimeter's range where the DEM cannot serve: outside the map,
voids), then the filter predicts by that step and updates on the terrain height
alt − (agl − bias).

TELEMETRY.csv: a header, then one row per reading: t_s and any of agl_m (radar
altimeter, height above ground), alt_m (altitude above the DEM's datum), the airframe's
attitude as autopilots report it (roll_deg, pitch_deg, yaw_deg: NED, z-y-x; or qw, qx,
qy, qz: body → NED), truth_x_m, truth_y_m (map frame, for scoring). An empty cell is no
reading. The camera's mount on the airframe is the camera file's [mount] (default:
nadir, image top forward). Rows need not line up with the frames: attitude is
interpolated (slerp), the altimeter and altitude readings nearest a frame within
--window are taken, else that frame's update is skipped and its row says why.

Frame times: from DIR/frames.csv (frame,t_s) when present (or --frames-csv), else the
directory's images in name order at --frame-rate. `vtrn simulate --frames DIR` writes
both files for a simulated flight.

EST.csv: frame, then the columns of `vtrn replay`'s estimates (t, x, y, covariance,
MAP, log evidence, cells, flags, border mass, lat/lon on geographic DEMs, err_m with a
truth), then status (ok, vo_failed:<why>, no_attitude, no_altimeter, no_altitude), the
VO step it used (vo_method terrain | plane | repeated, vo_frontend, vo_inliers, vo_dx,
vo_dy and its covariance vo_var_x, vo_cov_xy, vo_var_y). Written once at the end
(nothing half-written on an error). Before a frame at t the navigator is given the
telemetry rows up to t + --lead-s (default: --window).

Online (--follow): frames are navigated as they appear in --frames, in name order.
A camera process should write each frame under a temporary name (f0001.png.tmp, or a
name starting with `.`) and rename it; a frame written in place is read once it ends
with its format's end marker (PNG IEND, JPEG EOI) or its size and time have not changed
for --settle-ms, and decodes (else tried again, --retries times). Frame times: the
frames.csv in DIR (appended by the camera, read as it grows), else --frame-rate in name
order, else the time since the start at which each frame appeared (the start-up line
says which). Telemetry: --telemetry played at its times (--play-speed); the frames'
clock is the telemetry's + --telemetry-offset-s (default 0: vtrn simulate writes both
on one clock). A frame at t is navigated once the telemetry has reached t + --lead-s
(default 0.05 s online) or after --telemetry-wait-ms; readings that arrive later for
times already given are dropped as late, so that `vtrn nav` on a --record recording
(with its nav-command.txt options) gives the same estimates, bit for bit. When frames
come faster than they are navigated, the newest is taken and the older ones dropped
(counted; --keep-all navigates every frame instead). --out is the estimate log: one row
per frame (navigated, dropped, incomplete, out_of_order, unreadable, no_time), written
and flushed as it is made (CSV, or NDJSON for .ndjson/.jsonl; `-` for stdout), with the
latency from the frame's arrival and the integrity (converging, converged, lost,
reacquiring); `stale` marks a frame with no telemetry within --stale-s before it (no
fix handed over). A status line on stderr every --status-every-s. The run ends on
SIGINT or SIGTERM (the frame in hand finished, the outputs flushed, the summary on
stderr: frames navigated and dropped, latency median / p99 / max, time converged; exit
status 0) or after --idle-timeout.";

/// Arguments of `vtrn nav`.
#[derive(Debug, Args)]
pub struct NavArgs {
    /// Elevation model (.hgt, .dt0/.dt1/.dt2, .tif, .asc).
    #[arg(long)]
    pub dem: PathBuf,
    /// Camera file TOML (intrinsics, distortion, `[mount]`; see `vtrn vo --help`).
    #[arg(long)]
    pub camera: PathBuf,
    /// Filter configuration TOML (`[prior]`, `[grid]`, `[noise]`, `[frame]`), as for
    /// `vtrn replay`.
    #[arg(long)]
    pub config: PathBuf,
    /// Directory of the camera frames (PNG, JPEG, TIFF).
    #[arg(long)]
    pub frames: PathBuf,
    /// Frame times CSV (frame,t_s) [default: DIR/frames.csv when it exists].
    #[arg(long)]
    pub frames_csv: Option<PathBuf>,
    /// Frame rate (Hz) when there is no frames.csv: frame k (name order) at k / rate.
    #[arg(long)]
    pub frame_rate: Option<f64>,
    /// Telemetry CSV (t_s, agl_m, alt_m, attitude, truth; see above); required offline;
    /// with --follow played at its times (--play-speed).
    #[arg(long)]
    pub telemetry: Option<PathBuf>,
    /// Output estimate CSV (see above).
    #[arg(long, default_value = "out/nav/est.csv")]
    pub out: PathBuf,
    /// Also write the track (and the truth, when given) as GeoJSON (geographic DEMs).
    #[arg(long)]
    pub geojson: Option<PathBuf>,
    /// Also draw the track (and the truth, when given) over the shaded terrain (SVG).
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Altimeter and altitude readings are taken within this many seconds of a frame.
    #[arg(long, default_value_t = 0.5)]
    pub window: f64,
    /// Pixel noise (px, 1σ) for the VO's covariance [default: from the residuals].
    #[arg(long)]
    pub pixel_sigma: Option<f64>,
    /// The AHRS's attitude noise (degrees, 1σ per axis per frame) for the VO's
    /// covariance.
    #[arg(long, default_value_t = 0.0)]
    pub ahrs_sigma_deg: f64,
    /// Before a frame at t, the telemetry rows up to t + LEAD (s) are given to the
    /// navigator [default: --window offline, 0.05 with --follow].
    #[arg(long, value_name = "LEAD")]
    pub lead_s: Option<f64>,
    #[command(flatten)]
    pub device: super::BackendArgs,
    #[command(flatten)]
    pub online: OnlineArgs,
}

/// Runs `vtrn nav`.
pub fn execute(a: NavArgs) -> Result<()> {
    // Every input is read and checked before any work or output.
    let cfg = FilterFile::load(&a.config)?;
    let camera = CameraModel::load(&a.camera)?;
    let telemetry_path = a
        .telemetry
        .as_ref()
        .ok_or_else(|| Error::invalid("vtrn nav", "--telemetry FILE is required (offline)"))?;
    let telemetry = Telemetry::read(telemetry_path)?;
    let lead_s = a.lead_s.unwrap_or(a.window);
    if !(lead_s.is_finite() && (0.0..=3600.0).contains(&lead_s)) {
        return Err(Error::invalid(
            "--lead-s",
            format!("{lead_s} s: must lie in [0, 3600] s"),
        ));
    }
    // A given --frame-rate means the names' order; else DIR/frames.csv by default.
    let frames_csv = match (&a.frames_csv, a.frame_rate) {
        (Some(p), _) => Some(p.clone()),
        (None, None) => default_frames_csv(&a.frames),
        (None, Some(_)) => None,
    };
    let frames = frame_times(&a.frames, frames_csv.as_deref(), a.frame_rate)?;
    let paths: Vec<PathBuf> = frames.iter().map(|(p, _)| p.clone()).collect();
    check_paths(&a, frames_csv.as_deref(), &paths)?;
    super::vo::check_frame_sizes(&a.camera, &paths, &camera)?;
    super::warn_all(&cfg.slow_warnings());
    let (dem, prior) = super::replay::dem_and_prior(&a.dem, &cfg, &a.config)?;
    if a.geojson.is_some() && dem.frame().is_none() {
        return Err(Error::invalid(
            "--geojson",
            "needs a geographic DEM (GeoJSON is longitude/latitude)",
        ));
    }
    let opts = nav_options(&a)?;
    for out in [Some(&a.out), a.geojson.as_ref(), a.map.as_ref()]
        .into_iter()
        .flatten()
    {
        crate::fsio::create_parent_dir(out)?;
    }
    let backend = a.device.select_backend(BackendKind::Auto)?;
    let backend_name = backend.name();
    let mut nav = Navigator::new(backend, dem.clone(), cfg.tuning(), prior, camera, opts)?;
    let progress = super::progress::Progress::new("nav", "frames", frames.len());
    let images = frames
        .iter()
        .map(|(path, t)| (*t, move || load_luminance(path)));
    let steps = navigate(&mut nav, &telemetry, &camera.mount, lead_s, images, |k| {
        progress.set(k + 1)
    })?;
    progress.finish();
    let names: Vec<String> = frames
        .iter()
        .map(|(p, _)| super::vo::file_name(p))
        .collect();
    let times: Vec<f64> = frames.iter().map(|(_, t)| *t).collect();
    let truth = truth_at(&telemetry, &times, a.window)?;
    write_outputs(&a, &steps, &names, truth.as_deref(), &dem)?;
    print_summary(&steps, truth.as_deref(), &backend_name, &a.out);
    Ok(())
}

/// Checks the output paths before any work: EST.csv, the GeoJSON and the map writable
/// and none of them an input (the DEM, camera, filter and telemetry files, frames.csv,
/// a frame) or another output ([`crate::fsio::check_outputs`]).
fn check_paths(a: &NavArgs, frames_csv: Option<&Path>, frames: &[PathBuf]) -> Result<()> {
    let mut inputs: Vec<(&str, &Path)> = vec![
        ("--dem", &a.dem),
        ("--camera", &a.camera),
        ("--config", &a.config),
    ];
    inputs.extend(a.telemetry.as_deref().map(|p| ("--telemetry", p)));
    inputs.extend(frames_csv.map(|p| ("--frames-csv", p)));
    inputs.extend(frames.iter().map(|f| ("--frames", f.as_path())));
    let mut outputs: Vec<(&str, &Path)> = vec![("--out", &a.out)];
    outputs.extend(a.geojson.as_deref().map(|p| ("--geojson", p)));
    outputs.extend(a.map.as_deref().map(|p| ("--map", p)));
    crate::fsio::check_outputs(&inputs, &outputs)
}

/// EST.csv, and the GeoJSON and the map when asked for.
fn write_outputs(
    a: &NavArgs,
    steps: &[NavStep],
    names: &[String],
    truth: Option<&[[f64; 2]]>,
    dem: &Dem,
) -> Result<()> {
    let csv = nav_report::nav_csv(steps, names, truth, dem);
    crate::fsio::write_csv(&a.out, &csv)?;
    let track: Vec<[f64; 2]> = steps.iter().map(|s| s.estimate.moments.mean).collect();
    if let (Some(g), Some(frame)) = (&a.geojson, dem.frame()) {
        let mut tracks = vec![Track {
            name: "vtrn nav",
            color: TRN_COLOR,
            points: &track,
        }];
        if let Some(t) = truth {
            tracks.push(Track {
                name: "true",
                color: TRUE_COLOR,
                points: t,
            });
        }
        crate::fsio::write_atomic(g, geojson::tracks(frame, &tracks).to_string().as_bytes())?;
    }
    if let Some(m) = &a.map {
        let pts = |v: &[[f64; 2]]| v.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>();
        let mut series = vec![Series::solid("vtrn nav", TRN_COLOR, pts(&track)).with_width(3)];
        if let Some(t) = truth {
            series.push(Series::dashed("true", TRUE_COLOR, pts(t)).with_width(1));
        }
        let (xa, xb, ya, yb) = dem.map_extent();
        track_map(
            m,
            "vtrn nav: track over the terrain",
            dem,
            [0.5 * (xa + xb), 0.5 * (ya + yb)],
            &series,
        )?;
    }
    Ok(())
}

/// The navigator's options from the arguments.
fn nav_options(a: &NavArgs) -> Result<NavOptions> {
    let opts = NavOptions {
        pixel_sigma_px: a.pixel_sigma,
        ahrs_sigma_deg: a.ahrs_sigma_deg,
        sample_window_s: a.window,
        ..NavOptions::default()
    };
    opts.validate()?;
    Ok(opts)
}

/// The summary lines on stdout.
fn print_summary(steps: &[NavStep], truth: Option<&[[f64; 2]]>, backend: &str, out: &Path) {
    // With `--out -` EST.csv is on stdout: the summary goes to stderr.
    let to_stderr = crate::fsio::is_stdout(out);
    let last = steps.last().expect("frame_times gives at least two frames");
    let not_ok = steps.iter().filter(|s| s.status.name() != "ok").count();
    super::say(
        to_stderr,
        format!(
            "navigated {} frames on {backend} → {}",
            steps.len(),
            out.display()
        ),
    );
    let m = &last.estimate.moments;
    super::say(
        to_stderr,
        format!(
            "final estimate x {:.1} m, y {:.1} m, σ {:.1} × {:.1} m; {not_ok} frames not ok",
            m.mean[0],
            m.mean[1],
            m.cov[0][0].sqrt(),
            m.cov[1][1].sqrt()
        ),
    );
    let estimates: Vec<_> = steps.iter().map(|s| s.estimate).collect();
    if let Some(e) = truth.and_then(|t| error_summary_of(&estimates, t)) {
        super::say(
            to_stderr,
            format!(
                "error vs truth: final {:.1} m, RMS {:.1} m, max {:.1} m",
                e.final_m, e.rms_m, e.max_m
            ),
        );
    }
}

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
    /// --follow: the offset from the first reading instead: its arrival (s since the
    /// start) less its own time (for MAVLink boot times with frames timed by arrival).
    #[arg(long, conflicts_with = "telemetry_offset_s")]
    pub telemetry_offset_auto: bool,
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
    #[command(flatten)]
    pub mavlink: super::nav_mavlink::MavlinkArgs,
}
