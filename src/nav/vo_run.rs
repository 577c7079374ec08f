//! The VO run of `vtrn vo`: every successive pair of a directory's frames through the
//! image front end and the pair solver, without a map or a filter.
//!
//! [`VoInputs::load`] validates every input before any frame is processed (the frame
//! list, the camera file, POSES.csv and its row for each frame, what the options need
//! from it, every frame's size from its header: an unreadable header is a one-line
//! error naming the file). [`run`] then measures the pairs in order: a frame whose
//! data fails to decode makes its pairs `unreadable` rows (the caller is told, to
//! warn); a pair that gives no displacement is a row with its status, never an abort;
//! any other error ends the run. [`log_rows`] turns the rows into the sensor log of
//! `vtrn replay` with the failed-pair policy ([`FAILED_PAIR_VARIANCE_M2`]).

// `!(a > b)` is deliberate: it is also true when a value is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::poses::{check_log_poses, file_name, frame_poses, Pose};
use super::vo_csv::VoRow;
use crate::error::{Error, FormatKind, Location, Result};
use crate::sensor_log::LogRow;
use crate::vision::camera_file::CameraModel;
use crate::vision::frontend::{associate, Frame, FrontendOptions, PairStatus};
use crate::vision::image::{image_size, load_luminance};
use crate::vision::pair::{measure_pair, PairOptions};
use nalgebra::Matrix3;
use std::path::{Path, PathBuf};

/// The status of a pair with a frame whose data does not decode.
pub const UNREADABLE: &str = "unreadable";

/// Per-axis variance (m²) of a failed pair in the sensor log: `dx = dy = 0` with
/// 1e4 m² (±100 m), no information.
pub const FAILED_PAIR_VARIANCE_M2: f64 = 1e4;

/// Where a run's inputs are and what it will be asked for.
#[derive(Debug, Clone, Copy)]
pub struct VoPaths<'a> {
    /// The frame directory (its images in file-name order).
    pub frames: &'a Path,
    pub camera: &'a Path,
    pub poses: Option<&'a Path>,
    /// The sensor log to be written, if any (it needs attitudes and altitudes).
    pub log: Option<&'a Path>,
    /// Whether the rotation is taken from the attitudes (it needs them).
    pub rotation_from_attitude: bool,
}

/// The inputs of a run, all validated before any frame is processed.
#[derive(Debug, Clone)]
pub struct VoInputs {
    /// The frames, in file-name order.
    pub frames: Vec<PathBuf>,
    pub camera: CameraModel,
    /// With POSES.csv: the pose of each frame, in frame order.
    pub poses: Option<Vec<Pose>>,
    /// Whether every frame has an attitude (then VO.csv has the map columns).
    pub has_attitude: bool,
}

impl VoInputs {
    /// Validates every input, in this order: the frame list, the camera file,
    /// POSES.csv and its row for each frame, what `rotation_from_attitude` and the
    /// log need from it, and every frame's size from its header.
    pub fn load(p: &VoPaths) -> Result<VoInputs> {
        let frames = list_frames(p.frames)?;
        let camera = CameraModel::load(p.camera)?;
        let poses = p.poses.map(|q| frame_poses(q, &frames)).transpose()?;
        let has_attitude = poses
            .as_ref()
            .is_some_and(|q| q.iter().all(|q| q.attitude.is_some()));
        if p.rotation_from_attitude && !has_attitude {
            return Err(Error::invalid(
                "--rotation-from-attitude",
                "needs --poses with roll_deg, pitch_deg, yaw_deg",
            ));
        }
        if let Some(log) = p.log {
            let poses_path = p.poses.unwrap_or(Path::new(""));
            check_log_poses("--log", log, poses_path, poses.as_deref(), &frames)?;
        }
        check_frame_sizes(p.camera, &frames, &camera)?;
        Ok(VoInputs {
            frames,
            camera,
            poses,
            has_attitude,
        })
    }
}

/// The frames of a directory, in file-name order; fewer than two is an error.
pub fn list_frames(dir: &Path) -> Result<Vec<PathBuf>> {
    let out = crate::fsio::image_files(dir)?;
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

/// Every frame must have the camera file's size (read from the frame's header).
pub fn check_frame_sizes(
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

/// What the run reports as it goes.
pub trait VoObserver {
    /// Frame `k` (0-based) was read (or failed to decode).
    fn frame_done(&mut self, _k: usize) {}
    /// A frame's data did not decode (`e` names it); its pairs are `unreadable` rows.
    fn unreadable(&mut self, _e: &Error) {}
    /// Pair `k` (frames k, k + 1) was measured into `row`, `f0` its first frame (a
    /// writer of debug images; an error ends the run).
    fn pair_done(&mut self, _k: usize, _row: &VoRow, _f0: &Frame) -> Result<()> {
        Ok(())
    }
}

/// What a run gave: one row per pair and how many frames did not decode.
#[derive(Debug, Clone)]
pub struct VoRun {
    pub rows: Vec<VoRow>,
    pub unreadable: usize,
}

/// The options every pair is measured with.
#[derive(Debug, Clone, Copy, Default)]
pub struct VoRunOptions {
    /// The image front end.
    pub frontend: FrontendOptions,
    /// The pair solver.
    pub pair: PairOptions,
}

/// Measures every successive pair of `inputs`' frames in order (module docs).
pub fn run(inputs: &VoInputs, opts: &VoRunOptions, obs: &mut dyn VoObserver) -> Result<VoRun> {
    let fo = &opts.frontend;
    let frames = &inputs.frames;
    // The previous frame; `None` before the first and after an unreadable one.
    let mut prev: Option<Frame> = None;
    let mut prediction: Option<Matrix3<f64>> = None;
    let mut rows = Vec::with_capacity(frames.len() - 1);
    let mut unreadable = 0usize;
    for (i, f) in frames.iter().enumerate() {
        let frame = match load_luminance(f) {
            Ok(img) => Some(Frame::new(img, fo)),
            Err(e) => {
                unreadable += 1;
                obs.unreadable(&e);
                None
            }
        };
        obs.frame_done(i);
        let f0 = std::mem::replace(&mut prev, frame);
        if i == 0 {
            continue;
        }
        let mut row = VoRow {
            frame0: file_name(&frames[i - 1]),
            frame1: file_name(f),
            t: inputs.poses.as_ref().map(|p| (p[i - 1].t_s, p[i].t_s)),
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
        prediction = measure(inputs, opts, &mut row, i, &f0, f1, prediction.as_ref())?;
        obs.pair_done(i - 1, &row, &f0)?;
        rows.push(row);
    }
    Ok(VoRun { rows, unreadable })
}

/// Associates and measures the pair of frames `i − 1` (`f0`) and `i` (`f1`) into
/// `row`, associating with `prediction` when there is one. Returns the prediction
/// for the next pair: this pair's homography when it gave a displacement, else
/// None. A failed pair is a status in `row`; any other error ends the run.
fn measure(
    inputs: &VoInputs,
    opts: &VoRunOptions,
    row: &mut VoRow,
    i: usize,
    f0: &Frame,
    f1: &Frame,
    prediction: Option<&Matrix3<f64>>,
) -> Result<Option<Matrix3<f64>>> {
    let corr = match associate(f0, f1, prediction, &opts.frontend) {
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
    let poses = inputs.poses.as_ref();
    let agl = poses.map(|p| p[i - 1].agl_m);
    let att = poses.and_then(|p| Some((p[i - 1].attitude.as_ref()?, p[i].attitude.as_ref()?)));
    match measure_pair(&corr, &inputs.camera, agl, att, &opts.pair) {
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

/// The sensor log of `vtrn replay`, one row per frame: the first row has no motion; a
/// pair with a map displacement gives its east/north and covariance, a failed pair
/// none (`dx = dy = 0` with [`FAILED_PAIR_VARIANCE_M2`] per axis: no information).
/// `poses` must have an altitude for every frame ([`check_log_poses`]); a frame
/// without one is an error.
pub fn log_rows(poses: &[Pose], rows: &[VoRow]) -> Result<Vec<LogRow>> {
    let failed = [
        [FAILED_PAIR_VARIANCE_M2, 0.0],
        [0.0, FAILED_PAIR_VARIANCE_M2],
    ];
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
                None => (0.0, 0.0, failed),
            }
        };
        let alt = pose
            .alt_m
            .ok_or_else(|| Error::invalid("--log", format!("frame {k} has no alt_m")))?;
        lr.push(LogRow {
            line: k + 2,
            t: pose.t_s,
            dx,
            dy,
            alt,
            agl: Some(pose.agl_m),
            truth: None,
            q: Some(q),
        });
    }
    Ok(lr)
}
