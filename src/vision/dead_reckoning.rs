//! Dead reckoning from visual odometry alone ([`VisualOdometry`]): the camera's position,
//! attitude and covariance advanced by one measurement per frame pair.

use super::camera::Intrinsics;
use super::error::VResult;
use super::measurement::{AttitudeInput, Displacement, VoOptions};
use super::odometry::{measure_displacement, measure_displacement_on_plane, GroundPlane};
use super::terrain_vo::{measure_displacement_with_terrain, TerrainView};
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};

/// Dead reckoning from visual odometry alone: the position and attitude of the camera
/// advanced by one [`measure_displacement`] per frame pair.
#[derive(Debug, Clone, PartialEq)]
pub struct VisualOdometry {
    /// Estimated camera centre (map, m).
    pub position: Vector3<f64>,
    /// Estimated camera-to-map rotation (chained between AHRS-less steps).
    pub r_map_from_cam: Matrix3<f64>,
    /// Sum of the steps' covariances (m²): the dead-reckoning covariance ignoring the
    /// attitude-error growth.
    pub cov_map: Matrix3<f64>,
    /// Steps taken.
    pub steps: usize,
    pub options: VoOptions,
}

impl VisualOdometry {
    /// Starts at a known camera centre and attitude.
    pub fn new(position: Vector3<f64>, r_map_from_cam: Matrix3<f64>, options: VoOptions) -> Self {
        VisualOdometry {
            position,
            r_map_from_cam,
            cov_map: Matrix3::zeros(),
            steps: 0,
            options,
        }
    }

    /// Advances by the frame pair `p0 ↔ p1` with the altimeter's range below camera 1.
    /// With `ahrs = Some((R_map←cam1, R_map←cam2))` the attitudes are the AHRS's;
    /// otherwise camera 1's is the current estimate and camera 2's is chained. On error
    /// the state is unchanged.
    pub fn step(
        &mut self,
        p0: &[Vector2<f64>],
        p1: &[Vector2<f64>],
        k: &Intrinsics,
        agl_m: f64,
        ahrs: Option<(Matrix3<f64>, Matrix3<f64>)>,
    ) -> VResult<Displacement> {
        let att = self.attitude_input(ahrs);
        let d = measure_displacement(p0, p1, k, agl_m, &att, &self.options)?;
        self.advance(d)
    }

    /// [`VisualOdometry::step`] over a known ground plane (see
    /// [`measure_displacement_on_plane`]) instead of level ground below the range.
    pub fn step_on_plane(
        &mut self,
        p0: &[Vector2<f64>],
        p1: &[Vector2<f64>],
        k: &Intrinsics,
        plane: &GroundPlane,
        ahrs: Option<(Matrix3<f64>, Matrix3<f64>)>,
    ) -> VResult<Displacement> {
        let att = self.attitude_input(ahrs);
        let d = measure_displacement_on_plane(p0, p1, k, plane, &att, &self.options)?;
        self.advance(d)
    }

    /// [`VisualOdometry::step`] with per-feature depths from a DEM (see
    /// [`measure_displacement_with_terrain`]); AHRS attitudes only.
    pub fn step_with_terrain(
        &mut self,
        p0: &[Vector2<f64>],
        p1: &[Vector2<f64>],
        k: &Intrinsics,
        view: &TerrainView<'_>,
        ahrs: Option<(Matrix3<f64>, Matrix3<f64>)>,
    ) -> VResult<Displacement> {
        let att = self.attitude_input(ahrs);
        let d = measure_displacement_with_terrain(p0, p1, k, view, &att, &self.options)?;
        self.advance(d)
    }

    fn attitude_input(&self, ahrs: Option<(Matrix3<f64>, Matrix3<f64>)>) -> AttitudeInput {
        match ahrs {
            Some((r1, r2)) => AttitudeInput::Ahrs {
                r_map_from_cam1: r1,
                r_map_from_cam2: r2,
            },
            None => AttitudeInput::Chained {
                r_map_from_cam1: self.r_map_from_cam,
            },
        }
    }

    fn advance(&mut self, d: Displacement) -> VResult<Displacement> {
        self.position += d.delta_map;
        // Re-orthonormalise the chained attitude so rounding cannot accumulate.
        self.r_map_from_cam = *Rotation3::from_matrix(&d.r_map_from_cam2).matrix();
        self.cov_map += d.cov_map;
        self.steps += 1;
        Ok(d)
    }
}
