//! Per-pair accuracy of the visual odometry's input and output, where the truth is
//! known exactly: rendered frames ([`crate::sim::frames`]) through the image front end
//! beside the point model (feature pixels with `pixel_sigma_px` noise).
//!
//! For frame pair `k−1 → k` of a scenario's true track (level nadir camera, poses
//! and frames of run 0 from [`RunCamera`]):
//! - **correspondence error** (px): for each correspondence `(p0, p1)`, the distance
//!   between `p1` and the true position of `p0`'s ground point in frame k. Rendered
//!   frames: the ground point is where `p0`'s ray meets the DEM surface, projected into
//!   camera k ([`crate::sim::frames::Renderer::true_flow`]; points hidden from camera k
//!   are skipped). Point model: `|(p1 − π1(X)) − (p0 − π0(X))|` with X the feature,
//!   the error of the displacement the pair measures (both pixels carry noise).
//! - **T error** (m): the horizontal norm of `Δ − Δ_true`, `Δ` the map displacement of
//!   [`measure_displacement_on_plane`] with the relative attitude of the scenario's
//!   AHRS (`ahrs_sigma_deg` noise, drawn from a seeded ChaCha8 stream, the same draws
//!   for both models) over the ground plane the flights use at the true position: the
//!   DEM's footprint plane ([`flight::footprint_plane`]) for the point model, the
//!   plane of an even pixel grid
//!   ([`crate::sim::frames::Renderer::image_ground_plane`]) for rendered frames; and
//!   `Δ_true` the true camera displacement; also its signed component along `Δ_true`
//!   (the scale error). With the scenario's `[camera] scale = "depth"` the
//!   displacement is [`measure_displacement_with_terrain`] from the true position
//!   instead of a plane. The rendered pairs use the options of a `model = "render"`
//!   flight ([`flight::rendered_vo_options`], MSAC at 2 px), the point pairs those of a
//!   `model = "points"` flight ([`flight::point_vo_options`]: all points, the known σ).

use crate::error::Result;
use crate::sim::flight::{self, ahrs_reading, footprint_plane, run_seed};
use crate::sim::run_camera::RunCamera;
use crate::sim::scenario::{Scenario, Terrain, VoScale};
use crate::vision::camera::{CameraPose, Intrinsics, PinholeCamera};
use crate::vision::features::{FeatureField, World};
use crate::vision::frontend::{associate, Frame, FrontendOptions};
use crate::vision::odometry::{
    measure_displacement_on_plane, AttitudeInput, GroundPlane, VoOptions,
};
use crate::vision::terrain_vo::{measure_displacement_with_terrain, TerrainView};
use nalgebra::{Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One pair's accuracy.
#[derive(Debug, Clone, PartialEq)]
pub struct PairAccuracy {
    /// The pair's first frame index.
    pub frame: usize,
    /// How the front end associated the pair (`lk`, `descriptor`; `points` for the
    /// point model), or why it failed.
    pub method: String,
    /// Correspondence errors (px), one per correspondence with a visible truth.
    pub errors_px: Vec<f64>,
    /// Horizontal error of the displacement (m); `None` when the pair failed.
    pub t_error_m: Option<f64>,
    /// Its component along the true displacement (m, signed: > 0 overestimates).
    pub along_error_m: Option<f64>,
}

/// The frame model to measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Model {
    Render,
    Points,
}

/// Measures the pairs `k−1 → k` for `k` in `frames` (see the module docs) of run 0 of
/// `seed`.
pub fn measure(
    scn: &Scenario,
    terrain: &Terrain,
    seed: u64,
    frames: &[usize],
    model: Model,
) -> Result<Vec<PairAccuracy>> {
    let mut measurement = Measurement::new(scn, terrain, seed)?;
    let mut out = Vec::with_capacity(frames.len());
    for &k in frames {
        if k == 0 || k >= measurement.camera.poses.len() {
            continue;
        }
        out.push(measurement.pair(k, model)?);
    }
    Ok(out)
}

/// What every pair of a measurement shares: run 0's rendered camera, the feature world
/// of the point model, and the AHRS and pixel noise streams (seeded from run 0's seed,
/// the same draws for both models).
struct Measurement<'a> {
    scn: &'a Scenario,
    terrain: &'a Terrain,
    camera: RunCamera,
    pinhole: PinholeCamera,
    frontend: FrontendOptions,
    world: World<'a>,
    ahrs_rng: ChaCha8Rng,
    pixel_rng: ChaCha8Rng,
}

impl<'a> Measurement<'a> {
    fn new(scn: &'a Scenario, terrain: &'a Terrain, seed: u64) -> Result<Measurement<'a>> {
        let camera = RunCamera::new(scn, terrain, run_seed(seed, 0))?;
        let pinhole = flight::scenario_camera(scn)?;
        let frontend = flight::frontend_options(scn);
        let mut master = ChaCha8Rng::seed_from_u64(run_seed(seed, 0) ^ 0x5eed_acc0);
        let ahrs_rng = ChaCha8Rng::seed_from_u64(master.random::<u64>());
        let pixel_rng = ChaCha8Rng::seed_from_u64(master.random::<u64>());
        let world = World::new(
            &terrain.dem,
            FeatureField::new(
                master.random::<u64>(),
                scn.camera.feature_density_per_km2 * 1e-6,
                FeatureField::DEFAULT_TILE_M,
            )?,
        )?;
        Ok(Measurement {
            scn,
            terrain,
            camera,
            pinhole,
            frontend,
            world,
            ahrs_rng,
            pixel_rng,
        })
    }

    /// The accuracy of pair `k−1 → k` (`1 ≤ k < poses.len()`) under `model`.
    fn pair(&mut self, k: usize, model: Model) -> Result<PairAccuracy> {
        let (before, after) = (self.camera.poses[k - 1], self.camera.poses[k]);
        let sigma = self.scn.attitude.ahrs_sigma_deg.to_radians();
        let attitude = AttitudeInput::Ahrs {
            r_map_from_cam1: ahrs_reading(&before.r_map_from_cam, sigma, &mut self.ahrs_rng),
            r_map_from_cam2: ahrs_reading(&after.r_map_from_cam, sigma, &mut self.ahrs_rng),
        };
        let plane = self.ground_plane(&before, &after, model)?;
        let truth = after.position - before.position;
        let solve = PairSolve {
            intrinsics: self.pinhole.intrinsics,
            plane,
            view: TerrainView {
                dem: &self.terrain.dem,
                camera_map: before.position,
            },
            attitude,
            truth,
            along: truth.xy().normalize(),
        };
        match model {
            Model::Render => Ok(self.rendered_pair(k, &before, &after, &solve)),
            Model::Points => self.point_pair(k, &before, &after, &solve),
        }
    }

    /// The plane the scenario's VO solves pair `before → after` over: the plane of an
    /// even pixel grid for rendered frames, the DEM's footprint plane for the point
    /// model; `None` with per-feature DEM depths (`scale = "depth"`).
    fn ground_plane(
        &self,
        before: &CameraPose,
        after: &CameraPose,
        model: Model,
    ) -> Result<Option<GroundPlane>> {
        let yaw = {
            let d = after.position - before.position;
            d.x.atan2(d.y)
        };
        let k_int = self.pinhole.intrinsics;
        let (tan_h, tan_v) = (
            0.5 * self.pinhole.width_px / k_int.a,
            0.5 * self.pinhole.height_px / k_int.b,
        );
        let depth = self.scn.camera.scale == VoScale::Depth;
        let plane = match model {
            _ if depth => None,
            Model::Render => self.camera.renderer.image_ground_plane(before),
            Model::Points => footprint_plane(
                &self.terrain.dem,
                [before.position.x, before.position.y],
                before.position.z,
                yaw,
                tan_h,
                tan_v,
            ),
        };
        if !depth && plane.is_none() {
            return Err(crate::Error::invalid(
                "trajectory",
                "no ground plane under the camera",
            ));
        }
        Ok(plane)
    }

    /// Pair `k−1 → k` of rendered frames through the image front end, its
    /// correspondences scored against the true flow.
    fn rendered_pair(
        &self,
        k: usize,
        before: &CameraPose,
        after: &CameraPose,
        solve: &PairSolve,
    ) -> PairAccuracy {
        let f0 = Frame::new(self.camera.frame(k - 1), &self.frontend);
        let f1 = Frame::new(self.camera.frame(k), &self.frontend);
        match associate(&f0, &f1, None, &self.frontend) {
            Err(fail) => PairAccuracy {
                frame: k - 1,
                method: fail.status.name().to_string(),
                errors_px: Vec::new(),
                t_error_m: None,
                along_error_m: None,
            },
            Ok(c) => {
                let renderer = &self.camera.renderer;
                let errors_px =
                    c.p0.iter()
                        .zip(&c.p1)
                        .filter_map(|(a, b)| {
                            renderer
                                .true_flow(before, after, a, 0.5)
                                .map(|q| (b - q).norm())
                        })
                        .collect();
                let options = flight::rendered_vo_options(self.scn, k as u64);
                let error = solve.error(&c.p0, &c.p1, &options);
                scored(k - 1, c.method.name().to_string(), errors_px, error)
            }
        }
    }

    /// Pair `k−1 → k` of the point model: the features seen from both cameras with the
    /// scenario's pixel noise, each scored by the error of the displacement it measures.
    fn point_pair(
        &mut self,
        k: usize,
        before: &CameraPose,
        after: &CameraPose,
        solve: &PairSolve,
    ) -> Result<PairAccuracy> {
        let observed = self.world.observe_pair(
            &self.pinhole,
            before,
            after,
            self.scn.camera.pixel_sigma_px,
            &mut self.pixel_rng,
        )?;
        let proj = self.pinhole.projector();
        let errors_px = observed
            .points
            .iter()
            .zip(observed.p0.iter().zip(&observed.p1))
            .filter_map(|(x, (a, b))| {
                let t0 = proj.project(&before.to_camera(x))?;
                let t1 = proj.project(&after.to_camera(x))?;
                Some(((b - t1) - (a - t0)).norm())
            })
            .collect();
        let options = flight::point_vo_options(self.scn);
        let error = solve.error(&observed.p0, &observed.p1, &options);
        Ok(scored(k - 1, "points".into(), errors_px, error))
    }
}

/// How one pair's displacement is solved (the scenario's VO over `plane`, or with
/// per-feature DEM depths from `view` when there is none) and scored against the true
/// camera displacement.
struct PairSolve<'a> {
    intrinsics: Intrinsics,
    plane: Option<GroundPlane>,
    view: TerrainView<'a>,
    attitude: AttitudeInput,
    /// The true camera displacement (map, m).
    truth: Vector3<f64>,
    /// The unit horizontal direction of `truth`.
    along: Vector2<f64>,
}

impl PairSolve<'_> {
    /// The horizontal error (m) of the displacement the correspondences `p0 ↔ p1`
    /// measure with `options`, and its component along the true displacement; `None`
    /// when the solve fails.
    fn error(
        &self,
        p0: &[Vector2<f64>],
        p1: &[Vector2<f64>],
        options: &VoOptions,
    ) -> Option<(f64, f64)> {
        let k = &self.intrinsics;
        match &self.plane {
            Some(plane) => measure_displacement_on_plane(p0, p1, k, plane, &self.attitude, options),
            None => {
                measure_displacement_with_terrain(p0, p1, k, &self.view, &self.attitude, options)
            }
        }
        .ok()
        .map(|d| {
            let e = (d.delta_map - self.truth).xy();
            (e.norm(), e.dot(&self.along))
        })
    }
}

/// A measured pair's accuracy from its correspondence errors and its displacement
/// error (horizontal, along-track).
fn scored(
    frame: usize,
    method: String,
    errors_px: Vec<f64>,
    error: Option<(f64, f64)>,
) -> PairAccuracy {
    PairAccuracy {
        frame,
        method,
        errors_px,
        t_error_m: error.map(|e| e.0),
        along_error_m: error.map(|e| e.1),
    }
}
