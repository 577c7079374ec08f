//! `vtrn simulate`: one flight's sensor log, replayable with `vtrn replay`.

use crate::error::{Error, Result};
use crate::nav::frames::{write_frames_csv, FRAMES_CSV};
use crate::nav::poses::Pose;
use crate::nav::telemetry::Telemetry;
use crate::sim::flight::{self, run_seed};
use crate::sim::run_camera::RunCamera;
use crate::sim::scenario::Scenario;
use crate::sim::telemetry::{flight_telemetry, frame_list};
use crate::terrain::io;
use crate::vision::camera::{Attitude, CameraPose};
use crate::vision::pair::CameraAttitude;
use clap::Args;
use std::path::{Path, PathBuf};

/// Arguments of `vtrn simulate`.
///
/// Writes the sensor log of one flight (t, dx, dy from the VO, alt, agl, truth, and the
/// VO covariance q_xx, q_xy, q_yy) and, beside it, the filter configuration
/// (`<log>.filter.toml`, with the prior drawn for this run and, for geographic DEMs, the
/// local frame) and the map the flight used (`<log>.dem.tif`: the synthetic map or the
/// DEM file's window), then prints the `vtrn replay` command that filters it. With
/// `[camera] model = "render"` the flight is flown by the navigator of `vtrn nav` (the
/// rendered frames in memory) and the log's dx, dy and q are its VO steps, so that the
/// replay reproduces its estimates.
///
/// With `--frames DIR` it also renders the camera's frames from the DEM (the
/// scenario's `[camera]`: size, field of view, `supersample`, `noise_dn`, sun,
/// `texture_seed`; see `vtrn::sim::frames`) as 8-bit grey PNGs `DIR/frame_0000.png`…,
/// one per log row, and writes beside the log `<log>.poses.csv` (frame, t_s, agl_m =
/// the radar altimeter's reading, roll_deg = 0, pitch_deg = −90, yaw_deg = the heading,
/// alt_m: the true level nadir camera) and `<log>.camera.toml` (the intrinsics), so
/// that `vtrn vo` and `vtrn replay` run on them as on a real flight; it prints those
/// commands. The frames are the ones a `model = "render"` flight of this seed sees.
/// For the navigator it also writes `DIR/frames.csv` (frame, t_s) and
/// `<log>.telemetry.csv` (t_s, agl_m = the log's agl, alt_m, roll_deg, pitch_deg,
/// yaw_deg of the airframe in NED, truth_x_m, truth_y_m; the attitude is the AHRS's
/// reading when the scenario's `[attitude]` is a noisy AHRS, else the true level
/// flight: see `vtrn::sim::telemetry`). Without `--frames` neither is written.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Scenario TOML, or a built-in name (paper-rough, paper-smooth).
    pub scenario: PathBuf,
    /// Seed (run 0 of a Monte Carlo with this seed).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output sensor log (CSV).
    #[arg(long, default_value = "out/simulate/log.csv")]
    pub out: PathBuf,
    /// Also render the camera frames into this directory (PNG), with their times,
    /// POSES, the telemetry and the camera file.
    ///
    /// DIR/frame_0000.png… (8-bit grey, one per log row, rendered from the DEM with
    /// the scenario's `[camera]` keys: supersample, noise_dn, sun_azimuth_deg,
    /// sun_elevation_deg, texture_seed), DIR/frames.csv (frame, t_s), LOG.poses.csv
    /// (frame, t_s, agl_m = the altimeter reading, roll_deg = 0, pitch_deg = -90,
    /// yaw_deg = heading, alt_m), LOG.telemetry.csv (t_s, agl_m, alt_m, roll_deg,
    /// pitch_deg, yaw_deg = the airframe's attitude in NED, from the AHRS when the
    /// scenario's attitude is a noisy AHRS, truth_x_m, truth_y_m) and LOG.camera.toml
    /// (LOG: the --out path without its extension); then `vtrn vo` and `vtrn replay`
    /// run on them (the commands are printed). A DIR holding other images is refused.
    #[arg(long, value_name = "DIR")]
    pub frames: Option<PathBuf>,
}

/// The name of frame `k` in `--frames DIR`.
pub fn frame_name(k: usize) -> String {
    format!("frame_{k:04}.png")
}

/// POSES.csv of a simulated flight (see [`SimulateArgs`]).
fn poses_csv(run: &flight::Flight, poses: &[CameraPose]) -> Result<String> {
    let rows: Vec<(String, Pose)> = run
        .log
        .iter()
        .zip(poses)
        .enumerate()
        .map(|(k, (row, pose))| {
            let att = Attitude::from_nadir_camera_to_map(&pose.r_map_from_cam);
            let pose = Pose {
                t_s: row.t,
                agl_m: row.agl.unwrap_or(f64::NAN),
                attitude: Some(CameraAttitude {
                    roll_deg: 0.0,
                    pitch_deg: -90.0,
                    yaw_deg: att.yaw.to_degrees().rem_euclid(360.0),
                }),
                alt_m: Some(row.alt),
            };
            (frame_name(k), pose)
        })
        .collect();
    crate::nav::poses::poses_csv(&rows)
}

/// The camera file of a scenario's camera.
fn camera_toml(scn: &Scenario) -> Result<String> {
    let c = &scn.camera;
    let k = flight::scenario_camera(scn)?.intrinsics;
    Ok(format!(
        "# The simulated camera of scenario `{}` (square pixels, no distortion).\n[camera]\nwidth_px = {}\nheight_px = {}\nfx_px = {}\nfy_px = {}\ncx_px = {}\ncy_px = {}\n",
        scn.name, c.width_px, c.height_px, k.a, k.b, k.u0, k.v0
    ))
}

/// Refuses a frame directory that holds images other than the ones to be written
/// (`vtrn vo` would take them as frames of this flight).
fn check_frames_dir(dir: &Path, n: usize) -> Result<()> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    let ours: std::collections::HashSet<String> = (0..n).map(frame_name).collect();
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let ext = crate::fsio::lowercase_extension(Path::new(&name));
        if crate::fsio::IMAGE_EXTENSIONS.contains(&ext.as_str()) && !ours.contains(&name) {
            return Err(Error::invalid(
                "--frames",
                format!(
                    "{} already holds the image `{name}`, which is not a frame of this flight (vtrn vo would read it): use an empty directory",
                    dir.display()
                ),
            ));
        }
    }
    Ok(())
}

/// Runs `vtrn simulate`.
pub fn execute(a: SimulateArgs) -> Result<()> {
    let scn = Scenario::load(&a.scenario)?;
    check_paths(&a)?;
    let terrain = scn.terrain()?;
    let run = flight::simulate(&scn, &terrain, run_seed(a.seed, 0))?;
    let stem = a.out.with_extension("");
    let cfg_path = PathBuf::from(format!("{}.filter.toml", stem.display()));
    let mut cfg = scn.filter.clone();
    cfg.prior.x = Some(run.prior_mean[0]);
    cfg.prior.y = Some(run.prior_mean[1]);
    // The map the flight was simulated on (a file's window, or the synthetic map),
    // so that the replay sees the same terrain support; for a geographic DEM the log
    // is in the scenario's local frame, which the configuration's [frame] names.
    if let Some(local) = terrain.dem.frame() {
        cfg.frame = Some(crate::pmf::config::FrameConfig {
            origin_lat: local.lat0_deg,
            origin_lon: local.lon0_deg,
        });
    }
    let dem_path = PathBuf::from(format!("{}.dem.tif", stem.display()));
    let toml =
        toml::to_string(&cfg).map_err(|e| crate::Error::invalid("filter config", e.to_string()))?;
    // Frames: everything rendered and checked before anything is written.
    let frames = match &a.frames {
        Some(dir) => {
            check_frames_dir(dir, run.log.len())?;
            let camera = RunCamera::new(&scn, &terrain, run_seed(a.seed, 0))?;
            Some(FrameFiles {
                dir,
                pngs: camera.png_frames(),
                poses: poses_csv(&run, &camera.poses)?,
                camera: camera_toml(&scn)?,
                telemetry: flight_telemetry(&scn, &run),
                times: frame_list(&run, frame_name),
            })
        }
        None => None,
    };
    crate::fsio::create_parent_dir(&a.out)?;
    io::save(&terrain.dem, &dem_path)?;
    finish(&a, &run, &cfg_path, &toml, &dem_path)?;
    if let Some(f) = frames {
        let (poses_path, cam_path) = f.write(&stem)?;
        let vo_log = PathBuf::from(format!("{}.vo-log.csv", stem.display()));
        let dir = f.dir;
        let ahrs = scn.attitude.ahrs_sigma_deg;
        println!(
            "navigate them: vtrn nav --dem {} --camera {} --config {} --frames {} --telemetry {}.telemetry.csv{} --out {}.nav.csv",
            dem_path.display(),
            cam_path.display(),
            cfg_path.display(),
            dir.display(),
            stem.display(),
            if ahrs > 0.0 { format!(" --ahrs-sigma-deg {ahrs}") } else { String::new() },
            stem.display()
        );
        println!(
            "or visual odometry alone: vtrn vo --frames {} --camera {} --poses {} --out {}.vo.csv --log {}",
            dir.display(),
            cam_path.display(),
            poses_path.display(),
            stem.display(),
            vo_log.display()
        );
        println!(
            "then: vtrn replay --dem {} --log {} --config {} --out {}.vo-est.csv",
            dem_path.display(),
            vo_log.display(),
            cfg_path.display(),
            stem.display()
        );
    }
    Ok(())
}

/// What `--frames` writes, rendered and formatted before anything is written.
struct FrameFiles<'a> {
    dir: &'a Path,
    pngs: Vec<Vec<u8>>,
    poses: String,
    camera: String,
    telemetry: Telemetry,
    times: Vec<(String, f64)>,
}

impl FrameFiles<'_> {
    /// Writes the frames and `frames.csv` into the frame directory and, beside the log
    /// (`stem`: its path without the extension), POSES, the telemetry and the camera
    /// file; prints what it wrote and returns the paths of POSES and the camera file.
    fn write(&self, stem: &Path) -> Result<(PathBuf, PathBuf)> {
        let beside = |suffix: &str| PathBuf::from(format!("{}.{suffix}", stem.display()));
        crate::fsio::create_dir(self.dir)?;
        for (k, png) in self.pngs.iter().enumerate() {
            crate::fsio::write_atomic(&self.dir.join(frame_name(k)), png)?;
        }
        let times_path = self.dir.join(FRAMES_CSV);
        write_frames_csv(&times_path, &self.times)?;
        let (poses_path, cam_path) = (beside("poses.csv"), beside("camera.toml"));
        let telemetry_path = beside("telemetry.csv");
        crate::fsio::write_atomic(&poses_path, self.poses.as_bytes())?;
        self.telemetry.write(&telemetry_path)?;
        crate::fsio::write_atomic(&cam_path, self.camera.as_bytes())?;
        println!(
            "wrote {} frames and {} to {}, {}, {} and {}",
            self.pngs.len(),
            FRAMES_CSV,
            self.dir.display(),
            poses_path.display(),
            telemetry_path.display(),
            cam_path.display()
        );
        Ok((poses_path, cam_path))
    }
}

fn finish(
    a: &SimulateArgs,
    run: &flight::Flight,
    cfg_path: &Path,
    toml: &str,
    dem: &Path,
) -> Result<()> {
    crate::fsio::write_atomic(cfg_path, toml.as_bytes())?;
    crate::sensor_log::write(&a.out, &run.log)?;
    println!(
        "wrote {} ({} rows, {} VO failures), {} and {}",
        a.out.display(),
        run.log.len(),
        run.vo_failures,
        cfg_path.display(),
        dem.display()
    );
    let est = PathBuf::from(format!("{}.est.csv", a.out.with_extension("").display()));
    println!(
        "replay it: vtrn replay --dem {} --log {} --config {} --out {}",
        dem.display(),
        a.out.display(),
        cfg_path.display(),
        est.display()
    );
    Ok(())
}

/// Checks every output path before any work (a failed command leaves nothing): the
/// log and the files beside it (`<log>.filter.toml`, `<log>.dem.tif`, with `--frames`
/// also `.poses.csv`, `.telemetry.csv`, `.camera.toml`) writable, the frame directory
/// a directory or nothing, and none of them the scenario file or another output.
/// `--out -` is refused: the files beside the log are named after it.
fn check_paths(a: &SimulateArgs) -> Result<()> {
    if crate::fsio::is_stdout(&a.out) {
        return Err(Error::invalid(
            "--out",
            "`-`: the sensor log needs a file name (the filter file, the map and the frames' files are named after it)",
        ));
    }
    let stem = a.out.with_extension("");
    let beside = |suffix: &str| PathBuf::from(format!("{}.{suffix}", stem.display()));
    let mut outputs = vec![
        ("--out", a.out.clone()),
        ("--out", beside("filter.toml")),
        ("--out", beside("dem.tif")),
    ];
    if let Some(dir) = &a.frames {
        crate::fsio::check_output_dir(dir)?;
        for suffix in ["poses.csv", "telemetry.csv", "camera.toml"] {
            outputs.push(("--out", beside(suffix)));
        }
        outputs.push(("--frames", dir.join(FRAMES_CSV)));
    }
    let outs: Vec<(&str, &Path)> = outputs.iter().map(|(n, p)| (*n, p.as_path())).collect();
    let scenario: &[(&str, &Path)] = if a.scenario.is_file() {
        &[("scenario", &a.scenario)]
    } else {
        &[]
    };
    crate::fsio::check_outputs(scenario, &outs)
}
