//! `vtrn vo`: visual odometry over a directory of camera frames.
//!
//! Every input is validated before any frame is processed (the frame list, the camera
//! file, POSES.csv, every frame's size from its header: an unreadable header is a
//! one-line error naming the file); a frame whose data then fails to decode makes its
//! pairs `unreadable` rows, with a warning naming it. The outputs are written
//! atomically at the end, so a failed run leaves no VO.csv or LOG.csv behind. A pair
//! that gives no displacement is a row with its status, never an abort. `--debug`
//! PNGs are written one per pair as the run goes (each atomically).

// `!(a > b)` is deliberate: it is also true when a value is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod poses;

use crate::error::{Error, FormatKind, Location, Result};
use crate::fsio;
use crate::sensor_log::{self, LogRow};
use crate::vision::camera_file::CameraModel;
use crate::vision::detect::DetectOptions;
use crate::vision::frontend::{associate, Frame, FrontendOptions, PairStatus};
use crate::vision::image::{image_size, load_luminance, Gray};
use crate::vision::pair::{measure_pair, rotation_vector_deg, PairMotion, PairOptions};
use clap::Args;
use nalgebra::Matrix3;
use poses::{parse_poses, Pose};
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

/// The frames of a directory, in file-name order.
fn list_frames(dir: &Path) -> Result<Vec<PathBuf>> {
    let out = fsio::image_files(dir)?;
    if out.len() < 2 {
        return Err(Error::invalid(
            "frames",
            format!(
                "{}: {} frame(s) (PNG, JPEG or TIFF), need at least two",
                dir.display(),
                out.len()
            ),
        ));
    }
    Ok(out)
}

/// The file name of `p` (lossy UTF-8), empty when it has none.
pub(crate) fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The status of a pair with a frame whose data does not decode.
const UNREADABLE: &str = "unreadable";

/// One VO.csv row.
struct Row {
    frame0: String,
    frame1: String,
    t: Option<(f64, f64)>,
    features: usize,
    matches: usize,
    method: &'static str,
    motion: Option<PairMotion>,
    status: &'static str,
}

fn header(metric: bool, attitude: bool) -> String {
    let u = if metric { "m" } else { "h" };
    let mut s = format!(
        "frame0,frame1,t0_s,t1_s,features,matches,inliers,method,tx_{u},ty_{u},tz_{u},var_tx_{u}2,cov_txy_{u}2,cov_txz_{u}2,var_ty_{u}2,cov_tyz_{u}2,var_tz_{u}2,rot_x_deg,rot_y_deg,rot_z_deg,rms_px"
    );
    if attitude {
        s.push_str(",east_m,north_m,up_m,var_e_m2,cov_en_m2,var_n_m2");
    }
    s.push_str(",status\n");
    s
}

fn format_row(r: &Row, attitude: bool) -> String {
    let mut s = format!("{},{},", r.frame0, r.frame1);
    match r.t {
        Some((a, b)) => s.push_str(&format!("{a},{b},")),
        None => s.push_str(",,"),
    }
    let inl = r
        .motion
        .as_ref()
        .map(|m| m.n_inliers.to_string())
        .unwrap_or_default();
    s.push_str(&format!(
        "{},{},{},{},",
        r.features, r.matches, inl, r.method
    ));
    let n_empty = 13 + if attitude { 6 } else { 0 };
    match &r.motion {
        Some(m) => {
            let c = &m.c_cam0;
            let v = &m.cov_cam0;
            let rv = rotation_vector_deg(&m.r);
            let mut f = vec![
                c.x,
                c.y,
                c.z,
                v[(0, 0)],
                v[(0, 1)],
                v[(0, 2)],
                v[(1, 1)],
                v[(1, 2)],
                v[(2, 2)],
                rv.x,
                rv.y,
                rv.z,
                m.rms_px,
            ];
            if attitude {
                let d = m.delta_map.unwrap_or_default();
                let q = m.cov_map.unwrap_or_default();
                f.extend([d.x, d.y, d.z, q[(0, 0)], q[(0, 1)], q[(1, 1)]]);
            }
            for x in f {
                s.push_str(&format!("{x:.6},"));
            }
        }
        None => s.push_str(&",".repeat(n_empty)),
    }
    s.push_str(r.status);
    s.push('\n');
    s
}

/// A PNG of the working-level frame 0 with the inlier tracks drawn and a legend
/// ([`crate::report::vo_debug`]).
fn debug_png(img: &Gray, scale: f64, row: &Row) -> Vec<u8> {
    let none = Vec::new();
    let inliers = row.motion.as_ref().map_or(&none, |m| &m.inliers);
    let legend = crate::report::vo_debug::PairLegend {
        frame0: &row.frame0,
        frame1: &row.frame1,
        method: row.method,
        features: row.features,
        matches: row.matches,
        inliers: row.motion.as_ref().map_or(0, |m| m.n_inliers),
        status: row.status,
    };
    crate::report::vo_debug::pair_png(img, scale, inliers, &legend)
}

/// The inputs of a run, all validated before any frame is processed.
struct Inputs {
    /// The frames, in file-name order.
    frames: Vec<PathBuf>,
    camera: CameraModel,
    /// With POSES.csv: the pose of each frame, in frame order.
    poses: Option<Vec<Pose>>,
    /// Whether every frame has an attitude (then VO.csv has the map columns).
    has_attitude: bool,
}

/// Runs `vtrn vo`.
pub fn execute(a: VoArgs) -> Result<()> {
    let inputs = validate_inputs(&a)?;
    check_paths(&a, &inputs.frames)?;
    create_output_dirs(&a)?;
    let run = PairRun {
        args: &a,
        inputs: &inputs,
        fo: frontend_options(&a),
        po: pair_options(&a),
    };
    let (rows, unreadable) = run.run()?;
    let mut csv = header(inputs.poses.is_some(), inputs.has_attitude);
    for r in &rows {
        csv.push_str(&format_row(r, inputs.has_attitude));
    }
    // The sensor log first (it can still fail on validation), then VO.csv.
    if let (Some(log), Some(p)) = (&a.log, &inputs.poses) {
        sensor_log::write(log, &log_rows(p, &rows))?;
    }
    fsio::write_csv(&a.out, &csv)?;
    let ok = rows.iter().filter(|r| r.motion.is_some()).count();
    let bad = if unreadable > 0 {
        format!(" ({unreadable} frame(s) unreadable)")
    } else {
        String::new()
    };
    eprintln!(
        "{} pairs, {} with a displacement{bad}; wrote {}",
        rows.len(),
        ok,
        a.out.display()
    );
    Ok(())
}

/// Validates every input, in this order: `--ransac-px`, the frame list, the camera
/// file, POSES.csv and its row for each frame, what `--rotation-from-attitude` and
/// `--log` need from it, and every frame's size from its header.
fn validate_inputs(a: &VoArgs) -> Result<Inputs> {
    if !(a.ransac_px.is_finite() && a.ransac_px > 0.0) {
        return Err(Error::invalid(
            "--ransac-px",
            format!("{}: must be finite and > 0", a.ransac_px),
        ));
    }
    let frames = list_frames(&a.frames)?;
    let camera = CameraModel::load(&a.camera)?;
    let poses = a
        .poses
        .as_deref()
        .map(|p| frame_poses(p, &frames))
        .transpose()?;
    let has_attitude = poses
        .as_ref()
        .is_some_and(|p| p.iter().all(|q| q.attitude.is_some()));
    if a.rotation_from_attitude && !has_attitude {
        return Err(Error::invalid(
            "--rotation-from-attitude",
            "needs --poses with roll_deg, pitch_deg, yaw_deg",
        ));
    }
    if let Some(log) = &a.log {
        check_log_poses(a, log, poses.as_deref(), has_attitude, &frames)?;
    }
    check_frame_sizes(&a.camera, &frames, &camera)?;
    Ok(Inputs {
        frames,
        camera,
        poses,
        has_attitude,
    })
}

/// The pose of each of `frames` from POSES.csv at `path`; a frame without a row is an
/// error.
fn frame_poses(path: &Path, frames: &[PathBuf]) -> Result<Vec<Pose>> {
    let map = parse_poses(path)?;
    frames
        .iter()
        .map(|f| {
            map.get(&file_name(f)).copied().ok_or_else(|| {
                Error::format(
                    path,
                    Location::Whole,
                    FormatKind::Missing,
                    format!("no row for frame `{}` ({})", file_name(f), f.display()),
                )
            })
        })
        .collect()
}

/// What `--log` needs from POSES.csv: an attitude and an altitude for every frame, and
/// times that increase from frame to frame.
fn check_log_poses(
    a: &VoArgs,
    log: &Path,
    poses: Option<&[Pose]>,
    has_attitude: bool,
    frames: &[PathBuf],
) -> Result<()> {
    let ok = has_attitude && poses.is_some_and(|p| p.iter().all(|q| q.alt_m.is_some()));
    if !ok {
        return Err(Error::invalid(
            "--log",
            format!(
                "{}: needs --poses with roll_deg, pitch_deg, yaw_deg and alt_m (east/north need the attitude, the sensor log needs the altitude)",
                log.display()
            ),
        ));
    }
    let poses_path = a.poses.clone().unwrap_or_default();
    let p = poses.expect("checked");
    for w in p.windows(2).zip(&frames[1..]) {
        if !(w.0[1].t_s > w.0[0].t_s) {
            return Err(Error::format(
                &poses_path,
                Location::Whole,
                FormatKind::BadValue,
                format!(
                    "t_s of frame `{}` is not after the previous frame's (the sensor log needs increasing times)",
                    file_name(w.1)
                ),
            ));
        }
    }
    Ok(())
}

/// Every frame must have the camera file's size (read from the frame's header).
pub(crate) fn check_frame_sizes(
    camera_path: &Path,
    frames: &[PathBuf],
    camera: &CameraModel,
) -> Result<()> {
    for f in frames {
        let (w, h) = image_size(f)?;
        if (w, h) != (camera.width(), camera.height()) {
            return Err(Error::format(
                f,
                Location::Whole,
                FormatKind::WrongSize,
                format!(
                    "the frame is {w} × {h} px but the camera file {} says {} × {}",
                    camera_path.display(),
                    camera.width(),
                    camera.height()
                ),
            ));
        }
    }
    Ok(())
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

/// The pair loop: the arguments, the validated inputs and the options every pair is
/// measured with.
struct PairRun<'a> {
    args: &'a VoArgs,
    inputs: &'a Inputs,
    fo: FrontendOptions,
    po: PairOptions,
}

impl PairRun<'_> {
    /// Measures every successive pair of frames in order, writing the `--debug` PNGs as
    /// it goes: one VO.csv row per pair, and how many frames did not decode.
    fn run(&self) -> Result<(Vec<Row>, usize)> {
        let frames = &self.inputs.frames;
        let bar = super::progress::Progress::new("vo", "frames", frames.len());
        // The previous frame; `None` before the first and after an unreadable one.
        let mut prev: Option<Frame> = None;
        let mut prediction: Option<Matrix3<f64>> = None;
        let mut rows = Vec::with_capacity(frames.len() - 1);
        let mut unreadable = 0usize;
        for (i, f) in frames.iter().enumerate() {
            // A frame whose header was valid but whose data does not decode (truncated,
            // corrupt): its pairs are rows with status `unreadable`, and one warning line
            // names the file.
            let frame = match load_luminance(f) {
                Ok(img) => Some(Frame::new(img, &self.fo)),
                Err(e) => {
                    unreadable += 1;
                    bar.suspend(|| eprintln!("warning: {e}; its pairs are `unreadable` rows"));
                    None
                }
            };
            bar.set(i + 1);
            let f0 = std::mem::replace(&mut prev, frame);
            if i == 0 {
                continue;
            }
            let mut row = Row {
                frame0: file_name(&frames[i - 1]),
                frame1: file_name(f),
                t: self.inputs.poses.as_ref().map(|p| (p[i - 1].t_s, p[i].t_s)),
                features: f0.as_ref().map_or(0, |f| f.corners.len()),
                matches: 0,
                method: "",
                motion: None,
                status: "ok",
            };
            let (Some(f0), Some(f1)) = (f0, prev.as_ref()) else {
                row.status = UNREADABLE;
                prediction = None;
                rows.push(row);
                continue;
            };
            prediction = self.measure(&mut row, i, &f0, f1, prediction.as_ref())?;
            if let Some(d) = &self.args.debug {
                write_debug_png(d, i - 1, &row, &f0)?;
            }
            rows.push(row);
        }
        bar.finish();
        Ok((rows, unreadable))
    }

    /// Associates and measures the pair of frames `i − 1` (`f0`) and `i` (`f1`) into
    /// `row`, associating with `prediction` when there is one. Returns the prediction
    /// for the next pair: this pair's homography when it gave a displacement, else
    /// None. A failed pair is a status in `row`; any other error ends the run.
    fn measure(
        &self,
        row: &mut Row,
        i: usize,
        f0: &Frame,
        f1: &Frame,
        prediction: Option<&Matrix3<f64>>,
    ) -> Result<Option<Matrix3<f64>>> {
        let corr = match associate(f0, f1, prediction, &self.fo) {
            Err(fail) => {
                row.features = fail.features;
                row.matches = fail.matches;
                row.method = fail.method.map(|m| m.name()).unwrap_or("");
                row.status = fail.status.name();
                return Ok(None);
            }
            Ok(corr) => corr,
        };
        row.matches = corr.matches;
        row.method = corr.method.name();
        let poses = self.inputs.poses.as_ref();
        let agl = poses.map(|p| p[i - 1].agl_m);
        let att = poses.and_then(|p| Some((p[i - 1].attitude.as_ref()?, p[i].attitude.as_ref()?)));
        match measure_pair(&corr, &self.inputs.camera, agl, att, &self.po) {
            Ok(m) => {
                row.motion = Some(m);
                Ok(Some(corr.g))
            }
            Err(e) => match PairStatus::of_error(&e) {
                Some(s) => {
                    row.status = s.name();
                    Ok(None)
                }
                None => Err(e.into()),
            },
        }
    }
}

/// Writes the `--debug` PNG of pair `k` (`row`, whose first frame is `f0`) into `dir`,
/// named `kkkk_<frame0 stem>_<frame1 stem>.png`.
fn write_debug_png(dir: &Path, k: usize, row: &Row, f0: &Frame) -> Result<()> {
    let name = format!(
        "{:04}_{}_{}.png",
        k,
        Path::new(&row.frame0)
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy(),
        Path::new(&row.frame1)
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
    );
    fsio::write_atomic(&dir.join(name), &debug_png(f0.working(), f0.scale(), row))
}

/// The sensor log of `vtrn replay`, one row per frame: the first row has no motion; a
/// pair with a map displacement gives its east/north and covariance, a failed pair
/// none (dx = dy = 0 with 1e4 m² variances: no information).
fn log_rows(poses: &[Pose], rows: &[Row]) -> Vec<LogRow> {
    let mut lr = Vec::with_capacity(poses.len());
    for (k, pose) in poses.iter().enumerate() {
        let (dx, dy, q) = if k == 0 {
            (0.0, 0.0, [[0.0, 0.0], [0.0, 0.0]])
        } else {
            match rows[k - 1]
                .motion
                .as_ref()
                .and_then(|m| Some((m.delta_map?, m.cov_map?)))
            {
                Some((d, c)) => (d.x, d.y, [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]]),
                None => (0.0, 0.0, [[1e4, 0.0], [0.0, 1e4]]),
            }
        };
        lr.push(LogRow {
            line: k + 2,
            t: pose.t_s,
            dx,
            dy,
            alt: pose.alt_m.expect("checked"),
            agl: Some(pose.agl_m),
            truth: None,
            q: Some(q),
        });
    }
    lr
}
