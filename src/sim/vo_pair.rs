//! One simulated frame pair measured by the visual odometry: the features seen with
//! pixel noise, the altimeter's range and the attitudes (chained or noisy AHRS), then
//! [`measure_displacement`].

use crate::vision::camera::{CameraPose, PinholeCamera};
use crate::vision::error::{VResult, VisionError};
use crate::vision::features::{ObservedPair, World};
use crate::vision::measurement::{AttitudeInput, Displacement, VoOptions};
use crate::vision::odometry::measure_displacement;
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand_distr::{Distribution, StandardNormal};

/// How [`simulate_displacement`] senses a frame pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairSimOptions {
    /// Pixel noise (px, 1σ per coordinate, ≥ 0). Default 0.5 (the paper).
    pub sigma_px: f64,
    /// Altimeter range noise (m, 1σ, ≥ 0) added to the true range. Default 0.
    pub altimeter_sigma_m: f64,
    /// Altimeter bias (m) added to the true range. Default 0.
    pub altimeter_bias_m: f64,
    /// `None` (default): chained attitude, camera 1's true attitude given. `Some(σ)`:
    /// AHRS attitudes for both frames, each the truth rotated by independent Gaussian
    /// angles of σ degrees per axis (σ ≥ 0).
    pub ahrs_sigma_deg: Option<f64>,
    /// The estimator's options.
    pub vo: VoOptions,
}

impl Default for PairSimOptions {
    fn default() -> Self {
        PairSimOptions {
            sigma_px: 0.5,
            altimeter_sigma_m: 0.0,
            altimeter_bias_m: 0.0,
            ahrs_sigma_deg: None,
            vo: VoOptions::default(),
        }
    }
}

/// A simulated frame pair and what the odometry made of it.
#[derive(Debug, Clone)]
pub struct SimulatedPair {
    /// The correspondences (with pixel noise) and the true points.
    pub observed: ObservedPair,
    /// True displacement of the camera centre (map, m).
    pub truth_delta_map: Vector3<f64>,
    /// True vertical range from camera 1 to the terrain below (m).
    pub agl_true_m: f64,
    /// Range given to the estimator (m).
    pub agl_measured_m: f64,
    /// The attitudes given to the estimator.
    pub attitude: AttitudeInput,
    /// The measurement.
    pub displacement: Displacement,
}

impl SimulatedPair {
    /// Error of the measured displacement (m, map frame).
    pub fn error(&self) -> Vector3<f64> {
        self.displacement.delta_map - self.truth_delta_map
    }
}

/// A small rotation by Gaussian angles of `sigma_rad` per axis, applied in the map
/// frame on the left: `exp(ω̂) · r`.
fn perturb<R: rand::Rng + ?Sized>(r: &Matrix3<f64>, sigma_rad: f64, rng: &mut R) -> Matrix3<f64> {
    if sigma_rad == 0.0 {
        return *r;
    }
    let mut g = || -> f64 { StandardNormal.sample(rng) };
    let w = Vector3::new(g(), g(), g()) * sigma_rad;
    Rotation3::new(w).matrix() * r
}

/// Simulates one frame pair of a camera over `world` at `pose1` then `pose2` and
/// measures it: the features seen in both frames with pixel noise, the altimeter's
/// range below camera 1 (truth + bias + noise), the attitudes (camera 1's truth for
/// chained attitude, or noisy AHRS attitudes for both), then
/// [`measure_displacement`]. The random draws, in order: the pixel noise (see
/// [`World::observe_pair`]), the altimeter noise, the AHRS noise of frame 1 then 2.
///
/// This is the sensor model the flight simulation uses for the VO input `u_t`.
/// Errors: the observation's and the measurement's errors, and a camera centre whose
/// ground height is not defined (outside the DEM or over a void).
pub fn simulate_displacement<R: rand::Rng + ?Sized>(
    world: &World<'_>,
    camera: &PinholeCamera,
    pose1: &CameraPose,
    pose2: &CameraPose,
    opts: &PairSimOptions,
    rng: &mut R,
) -> VResult<SimulatedPair> {
    for (what, v) in [
        ("altimeter sigma", opts.altimeter_sigma_m),
        ("AHRS sigma", opts.ahrs_sigma_deg.unwrap_or(0.0)),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(VisionError::param(
                what,
                format!("{v}: must be finite and ≥ 0"),
            ));
        }
    }
    if !opts.altimeter_bias_m.is_finite() {
        return Err(VisionError::param("altimeter bias", "must be finite"));
    }
    let observed = world.observe_pair(camera, pose1, pose2, opts.sigma_px, rng)?;
    let ground = world.dem.height_at(pose1.position.x, pose1.position.y);
    if !ground.is_finite() {
        return Err(VisionError::param(
            "camera position",
            "no terrain height below camera 1 (outside the DEM or a void)",
        ));
    }
    let agl_true_m = pose1.position.z - ground;
    let noise: f64 = if opts.altimeter_sigma_m > 0.0 {
        let z: f64 = StandardNormal.sample(rng);
        z * opts.altimeter_sigma_m
    } else {
        0.0
    };
    let agl_measured_m = agl_true_m + opts.altimeter_bias_m + noise;
    let attitude = match opts.ahrs_sigma_deg {
        None => AttitudeInput::Chained {
            r_map_from_cam1: pose1.r_map_from_cam,
        },
        Some(s) => {
            let s = s.to_radians();
            let r1 = perturb(&pose1.r_map_from_cam, s, rng);
            let r2 = perturb(&pose2.r_map_from_cam, s, rng);
            AttitudeInput::Ahrs {
                r_map_from_cam1: r1,
                r_map_from_cam2: r2,
            }
        }
    };
    let displacement = measure_displacement(
        &observed.p0,
        &observed.p1,
        &camera.intrinsics,
        agl_measured_m,
        &attitude,
        &opts.vo,
    )?;
    Ok(SimulatedPair {
        truth_delta_map: pose2.position - pose1.position,
        observed,
        agl_true_m,
        agl_measured_m,
        attitude,
        displacement,
    })
}
