//! `vtrn vo`: visual odometry over a directory of camera frames. Arguments → the
//! run's options → one [`crate::nav::vo_run::run`] → writers.
//!
//! The run validates every input before any frame is processed and never aborts on a
//! pair ([`crate::nav::vo_run`]); a frame whose data fails to decode gets a warning
//! naming it. The outputs are written atomically at the end, so a failed run leaves
//! no VO.csv or LOG.csv behind. `--debug` PNGs are written one per pair as the run
//! goes (each atomically).

use crate::error::{Error, Result};
use crate::fsio;
pub(crate) use crate::nav::poses::file_name;
use crate::nav::vo_csv::{vo_csv, VoRow};
use crate::nav::vo_debug::debug_png_name;
pub(crate) use crate::nav::vo_run::check_frame_sizes;
use crate::nav::vo_run::{self, log_rows, VoInputs, VoObserver, VoPaths, VoRunOptions};
use crate::sensor_log;
use crate::vision::detect::DetectOptions;
use crate::vision::frontend::{Frame, FrontendOptions};
use crate::vision::pair::PairOptions;
use clap::Args;
use std::path::{Path, PathBuf};

/// The long help of `vtrn vo` (the file formats).
pub const LONG_HELP: &str = "\
Visual odometry over a directory of camera frames (PNG, JPEG or TIFF; 8 or 16 bit; grey \
or colour, converted to luminance), taken in file-name order. Each successive pair gives \
the camera's displacement from the homography of the ground plane.

`vtrn vo` has no map and no position: over relief the homography's one plane reads the
terrain's parallax as motion. With a DEM, telemetry and a filter file, `vtrn nav` is the
better choice: it takes each feature's depth from the DEM at the filter's estimate and
filters the steps in the same pass (see `vtrn nav --help`).

CAMERA.toml:
  [camera]
  width_px = 4000, height_px = 2250     image size (px), integers in [16, 100000]
  fx_px = 2340.4, fy_px = 2340.4        focal lengths (px), [1, 1e6]
  cx_px = 2000.0, cy_px = 1125.0        principal point (px from the top-left corner)
  k1, k2, k3 (radial, [-10, 10]), p1, p2 (tangential, [-1, 1]): optional Brown-Conrady
  distortion (OpenCV's convention), default 0. Unknown keys are refused.
  [mount] (optional; used by `vtrn nav`, where the airframe's attitude is given)
  roll_deg, pitch_deg, yaw_deg          the camera turned about the airframe's body axes
                                        from nadir with the image top forward, [-180, 180]

POSES.csv (optional), a header and one row per frame (extra rows are ignored):
  frame      the frame's file name
  t_s        time (s)
  agl_m      camera height above the ground (m, (0, 1e5]): scales T/d to metres
  roll_deg, pitch_deg, yaw_deg   optional camera attitude (all three or none):
             Euler angles yaw-pitch-roll relative to north-east-down of the camera with
             x = optical axis, y = image right, z = image down. A nadir camera has
             pitch -90; yaw is then the heading of the image's top edge (clockwise
             from north); DJI gimbal angles are in this convention.
  alt_m      optional altitude above the DEM's datum (m), needed for --log

VO.csv, one row per successive pair:
  frame0,frame1,t0_s,t1_s      the frames and their times (empty without POSES)
  features,matches,inliers     corners in frame0, associations, homography inliers
  method                       lk (tracking) or descriptor (matching), chosen per pair
  tx_m,ty_m,tz_m               camera displacement frame0 -> frame1 in frame0's camera
                               axes (x right, y down, z optical axis), metres; without
                               agl_m the columns are tx_h,ty_h,tz_h (units of the height)
  var_tx..var_tz               its covariance (6 entries, m^2 or h^2)
  rot_x_deg,rot_y_deg,rot_z_deg  rotation vector of R (X1 = R X0 + T), degrees
  rms_px                       RMS Sampson distance of the inliers (full-resolution px)
  east_m,north_m,up_m          with attitude: the displacement in the map, and
  var_e_m2,cov_en_m2,var_n_m2  its horizontal covariance
  status                       ok, or why the pair failed: featureless, too_few_matches,
                               too_few_inliers, degenerate, near_pure_rotation,
                               no_valid_solution, attitude_contradicted (with
                               --rotation-from-attitude: the frames refute the
                               attitudes, see vtrn::vision::attitude_check),
                               unreadable (a frame of the pair does
                               not decode: truncated or corrupt data behind a valid
                               header; a warning line names it) (then the numbers are
                               empty)

--log LOG.csv writes the sensor log of `vtrn replay` (needs POSES with attitude and
alt_m): one row per frame, t = t_s, dx,dy = the pair's east_m,north_m (0 on the first
row), alt = alt_m, agl = agl_m, q_xx,q_xy,q_yy = the VO covariance; a failed pair is
dx = dy = 0 with q_xx = q_yy = 1e4 m^2 (no information).";

/// Arguments of `vtrn vo`.
#[derive(Debug, Args)]
pub struct VoArgs {
    /// Directory of frames (PNG, JPEG, TIFF), in file-name order.
    #[arg(long, value_name = "DIR")]
    pub frames: PathBuf,
    /// Camera file (TOML, see --help).
    #[arg(long, value_name = "CAMERA.toml")]
    pub camera: PathBuf,
    /// Per-frame time, height above ground and optional attitude (CSV, see --help).
    #[arg(long, value_name = "POSES.csv")]
    pub poses: Option<PathBuf>,
    /// Output CSV, one row per pair, written atomically.
    #[arg(long, value_name = "VO.csv", default_value = "out/vo/vo.csv")]
    pub out: PathBuf,
    /// Write a PNG per pair into this directory: the inlier tracks drawn on frame 0 (red
    /// dot: frame-0 position, green line: to the frame-1 position) and a legend strip
    /// (frames, method, inlier / match / feature counts, status).
    #[arg(long, value_name = "DIR")]
    pub debug: Option<PathBuf>,
    /// Also write the sensor log of `vtrn replay` (see --help).
    #[arg(long, value_name = "LOG.csv")]
    pub log: Option<PathBuf>,
    /// Longest side (px) of the working resolution of detection and matching; the
    /// correspondences are refined at full resolution.
    #[arg(long, default_value_t = 1024, value_parser = clap::value_parser!(u32).range(64..=100000))]
    pub working_px: u32,
    /// Most corners detected per frame on the working level (bucketed over the image,
    /// at least 6 working px apart). More corners give descriptor matching more to
    /// work with on sparse texture (the Brighton survey frames need 3000) and cost
    /// matching time (README: Camera frames), faster than linearly (10000, 20000 and
    /// 40000 corners: 2.7, 6 and 20 s per pair), hence the limit of 20000.
    #[arg(long, default_value_t = 3000, value_parser = clap::value_parser!(u32).range(16..=20000))]
    pub max_corners: u32,
    /// Most corners tracked by Lucas–Kanade when a pair is tracked (`lk`, small
    /// motion), spread over the image; descriptor matching (wide baselines) uses all
    /// of them.
    #[arg(long, default_value_t = 300, value_parser = clap::value_parser!(u32).range(16..=100000))]
    pub max_tracks: u32,
    /// Homography inlier threshold (Sampson distance, full-resolution px).
    #[arg(long, default_value_t = 2.0)]
    pub ransac_px: f64,
    /// Take the relative rotation from the POSES attitudes (only T/d is estimated)
    /// instead of from the homography.
    #[arg(long)]
    pub rotation_from_attitude: bool,
    /// Seed of the RANSAC samplers.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Runs `vtrn vo`.
pub fn execute(a: VoArgs) -> Result<()> {
    if !(a.ransac_px.is_finite() && a.ransac_px > 0.0) {
        return Err(Error::invalid(
            "--ransac-px",
            format!("{}: must be finite and > 0", a.ransac_px),
        ));
    }
    let inputs = VoInputs::load(&VoPaths {
        frames: &a.frames,
        camera: &a.camera,
        poses: a.poses.as_deref(),
        log: a.log.as_deref(),
        rotation_from_attitude: a.rotation_from_attitude,
    })?;
    check_paths(&a, &inputs.frames)?;
    create_output_dirs(&a)?;
    let opts = VoRunOptions {
        frontend: frontend_options(&a),
        pair: pair_options(&a),
    };
    let mut obs = Observer {
        bar: super::progress::Progress::new("vo", "frames", inputs.frames.len()),
        debug: a.debug.as_deref(),
    };
    let run = vo_run::run(&inputs, &opts, &mut obs)?;
    obs.bar.finish();
    let csv = vo_csv(&run.rows, inputs.poses.is_some(), inputs.has_attitude)?;
    // The sensor log first (it can still fail on validation), then VO.csv.
    if let (Some(log), Some(p)) = (&a.log, &inputs.poses) {
        sensor_log::write(log, &log_rows(p, &run.rows)?)?;
    }
    let csv = String::from_utf8(csv).map_err(|e| Error::invalid("VO.csv", e.to_string()))?;
    fsio::write_csv(&a.out, &csv)?;
    let ok = run.rows.iter().filter(|r| r.motion.is_some()).count();
    let bad = if run.unreadable > 0 {
        format!(" ({} frame(s) unreadable)", run.unreadable)
    } else {
        String::new()
    };
    eprintln!(
        "{} pairs, {} with a displacement{bad}; wrote {}",
        run.rows.len(),
        ok,
        a.out.display()
    );
    Ok(())
}

/// The run's progress bar, warnings and `--debug` PNGs.
struct Observer<'a> {
    bar: super::progress::Progress,
    debug: Option<&'a Path>,
}

impl VoObserver for Observer<'_> {
    fn frame_done(&mut self, k: usize) {
        self.bar.set(k + 1);
    }

    fn unreadable(&mut self, e: &Error) {
        self.bar
            .suspend(|| eprintln!("warning: {e}; its pairs are `unreadable` rows"));
    }

    fn pair_done(&mut self, k: usize, row: &VoRow, f0: &Frame) -> Result<()> {
        let Some(dir) = self.debug else {
            return Ok(());
        };
        let none = Vec::new();
        let motion = row.motion.as_ref();
        let legend = crate::report::vo_debug::PairLegend {
            frame0: &row.frame0,
            frame1: &row.frame1,
            method: row.method,
            features: row.features,
            matches: row.matches,
            inliers: motion.map_or(0, |m| m.n_inliers),
            status: row.status,
        };
        let inliers = motion.map_or(&none, |m| &m.inliers);
        let png = crate::report::vo_debug::pair_png(f0.working(), f0.scale(), inliers, &legend);
        fsio::write_atomic(&dir.join(debug_png_name(k, row)), &png)
    }
}

/// Checks the output paths before any frame is processed: VO.csv and LOG.csv writable
/// ([`fsio::check_outputs`]) and neither one of the inputs (a frame, the camera file,
/// POSES.csv) nor the other; `--debug` a directory or nothing.
fn check_paths(a: &VoArgs, frames: &[PathBuf]) -> Result<()> {
    let mut inputs: Vec<(&str, &Path)> = vec![("--camera", &a.camera)];
    inputs.extend(a.poses.as_deref().map(|p| ("--poses", p)));
    inputs.extend(frames.iter().map(|f| ("--frames", f.as_path())));
    let mut outputs: Vec<(&str, &Path)> = vec![("--out", &a.out)];
    outputs.extend(a.log.as_deref().map(|p| ("--log", p)));
    fsio::check_outputs(&inputs, &outputs)?;
    a.debug.as_deref().map_or(Ok(()), fsio::check_output_dir)
}

/// Creates the directories of VO.csv, of LOG.csv and the `--debug` directory.
fn create_output_dirs(a: &VoArgs) -> Result<()> {
    fsio::create_parent_dir(&a.out)?;
    if let Some(l) = &a.log {
        fsio::create_parent_dir(l)?;
    }
    if let Some(d) = &a.debug {
        fsio::create_dir(d)?;
    }
    Ok(())
}

/// The front end's options from the command line.
fn frontend_options(a: &VoArgs) -> FrontendOptions {
    FrontendOptions {
        working_px: a.working_px as usize,
        detect: DetectOptions {
            max_features: a.max_corners as usize,
            ..Default::default()
        },
        lk_max_points: a.max_tracks as usize,
        seed: a.seed,
        ..Default::default()
    }
}

/// The pair solver's options from the command line.
fn pair_options(a: &VoArgs) -> PairOptions {
    PairOptions {
        ransac_px: a.ransac_px,
        rotation_from_attitude: a.rotation_from_attitude,
        seed: a.seed,
        ..Default::default()
    }
}
