//! Per-pair accuracy of the visual odometry's input and output, where the truth is
//! known exactly: rendered frames ([`crate::sim::frames`]) through the image front end
//! beside the point model (feature pixels with `pixel_sigma_px` noise).
//!
//! For frame pair `k−1 → k` of a scenario's true track (level nadir camera, poses
//! from [`flight::camera_poses`]):
//! - **correspondence error** (px): for each correspondence `(p0, p1)`, the distance
//!   between `p1` and the true position of `p0`'s ground point in frame k. Rendered
//!   frames: the ground point is where `p0`'s ray meets the DEM surface, projected into
//!   camera k ([`crate::sim::frames::Renderer::true_flow`]; points hidden from camera k are skipped). Point
//!   model: `|(p1 − π1(X)) − (p0 − π0(X))|` with X the feature, the error of the
//!   displacement the pair measures (both pixels carry noise).
//! - **T error** (m): the horizontal norm of `Δ − Δ_true`, `Δ` the map displacement of
//!   [`measure_displacement_on_plane`] with the relative attitude of the scenario's
//!   AHRS (`ahrs_sigma_deg` noise, drawn from a seeded ChaCha8 stream, the same draws
//!   for both models) over the ground plane the flights use at the true position: the
//!   DEM's footprint plane ([`flight::footprint_plane`]) for the point model, the
//!   plane of an even pixel grid
//!   ([`crate::sim::frames::Renderer::image_ground_plane`]) for rendered frames; and
//!   `Δ_true` the true camera
//!   displacement; also its signed component along `Δ_true` (the scale error). With the
//!   scenario's `[camera] scale = "depth"` the displacement is
//!   [`measure_displacement_with_terrain`] from the true position instead of a plane. The rendered pairs use the options of a
//!   `model = "render"` flight ([`flight::rendered_vo_options`], MSAC at 2 px), the
//!   point pairs those of a `model = "points"` flight (all points, the known σ).

use crate::error::Result;
use crate::sim::flight::{self, footprint_plane, frame_noise_seed, run_seed};
use crate::sim::scenario::{Scenario, Terrain, VoScale};
use crate::vision::camera::CameraPose;
use crate::vision::features::{FeatureField, World};
use crate::vision::frontend::{associate, Frame};
use crate::vision::odometry::{measure_displacement_on_plane, AttitudeInput, VoOptions};
use crate::vision::terrain_vo::{measure_displacement_with_terrain, TerrainView};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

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
    let poses = flight::camera_poses(scn, terrain)?;
    let cam = flight::scenario_camera(scn)?;
    let k_int = cam.intrinsics;
    let tex = flight::texture(scn, terrain)?;
    let renderer = flight::renderer(scn, terrain, &tex)?;
    let fo = flight::frontend_options(scn);
    let noise = frame_noise_seed(run_seed(seed, 0));
    let mut master = ChaCha8Rng::seed_from_u64(run_seed(seed, 0) ^ 0x5eed_acc0);
    let mut ahrs_rng = ChaCha8Rng::seed_from_u64(master.random::<u64>());
    let mut pixel_rng = ChaCha8Rng::seed_from_u64(master.random::<u64>());
    let world = World::new(
        &terrain.dem,
        FeatureField::new(
            master.random::<u64>(),
            scn.camera.feature_density_per_km2 * 1e-6,
            FeatureField::DEFAULT_TILE_M,
        )?,
    )?;
    let sigma = scn.attitude.ahrs_sigma_deg.to_radians();
    let mut perturb = |r: &Matrix3<f64>| -> Matrix3<f64> {
        let mut g = || -> f64 { StandardNormal.sample(&mut ahrs_rng) };
        let w = Vector3::new(g(), g(), g()) * sigma;
        Rotation3::new(w).matrix() * r
    };
    let (tan_h, tan_v) = (0.5 * cam.width_px / k_int.a, 0.5 * cam.height_px / k_int.b);
    let mut out = Vec::with_capacity(frames.len());
    for &k in frames {
        if k == 0 || k >= poses.len() {
            continue;
        }
        let (pa, pb): (&CameraPose, &CameraPose) = (&poses[k - 1], &poses[k]);
        let att = AttitudeInput::Ahrs {
            r_map_from_cam1: perturb(&pa.r_map_from_cam),
            r_map_from_cam2: perturb(&pb.r_map_from_cam),
        };
        let yaw = {
            let d = pb.position - pa.position;
            d.x.atan2(d.y)
        };
        // The scenario's VO: per-feature DEM depths, or a plane.
        let depth = scn.camera.scale == VoScale::Depth;
        let plane = match model {
            _ if depth => None,
            Model::Render => renderer.image_ground_plane(pa),
            Model::Points => footprint_plane(
                &terrain.dem,
                [pa.position.x, pa.position.y],
                pa.position.z,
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
        let view = TerrainView {
            dem: &terrain.dem,
            camera_map: pa.position,
        };
        let truth = pb.position - pa.position;
        let along = truth.xy().normalize();
        let t_err =
            |p0: &[nalgebra::Vector2<f64>], p1: &[nalgebra::Vector2<f64>], o: &VoOptions| {
                match &plane {
                    Some(plane) => measure_displacement_on_plane(p0, p1, &k_int, plane, &att, o),
                    None => measure_displacement_with_terrain(p0, p1, &k_int, &view, &att, o),
                }
                .ok()
                .map(|d| {
                    let e = (d.delta_map - truth).xy();
                    (e.norm(), e.dot(&along))
                })
            };
        match model {
            Model::Render => {
                let f0 = Frame::new(renderer.render(pa, noise, (k - 1) as u64), &fo);
                let f1 = Frame::new(renderer.render(pb, noise, k as u64), &fo);
                match associate(&f0, &f1, None, &fo) {
                    Err(fail) => out.push(PairAccuracy {
                        frame: k - 1,
                        method: fail.status.name().to_string(),
                        errors_px: Vec::new(),
                        t_error_m: None,
                        along_error_m: None,
                    }),
                    Ok(c) => {
                        let errors_px =
                            c.p0.iter()
                                .zip(&c.p1)
                                .filter_map(|(a, b)| {
                                    renderer.true_flow(pa, pb, a, 0.5).map(|q| (b - q).norm())
                                })
                                .collect();
                        let o = flight::rendered_vo_options(scn, k as u64);
                        let e = t_err(&c.p0, &c.p1, &o);
                        out.push(PairAccuracy {
                            frame: k - 1,
                            method: c.method.name().to_string(),
                            errors_px,
                            t_error_m: e.map(|e| e.0),
                            along_error_m: e.map(|e| e.1),
                        });
                    }
                }
            }
            Model::Points => {
                let obs =
                    world.observe_pair(&cam, pa, pb, scn.camera.pixel_sigma_px, &mut pixel_rng)?;
                let proj = cam.projector();
                let errors_px = obs
                    .points
                    .iter()
                    .zip(obs.p0.iter().zip(&obs.p1))
                    .filter_map(|(x, (a, b))| {
                        let t0 = proj.project(&pa.to_camera(x))?;
                        let t1 = proj.project(&pb.to_camera(x))?;
                        Some(((b - t1) - (a - t0)).norm())
                    })
                    .collect();
                let o = VoOptions {
                    pixel_sigma_px: Some(scn.camera.pixel_sigma_px.max(flight::MIN_PIXEL_SIGMA_PX)),
                    altimeter_sigma_m: scn.altimeter.sigma_m,
                    ahrs_sigma_deg: scn.attitude.ahrs_sigma_deg,
                    ..VoOptions::default()
                };
                let e = t_err(&obs.p0, &obs.p1, &o);
                out.push(PairAccuracy {
                    frame: k - 1,
                    method: "points".into(),
                    errors_px,
                    t_error_m: e.map(|e| e.0),
                    along_error_m: e.map(|e| e.1),
                });
            }
        }
    }
    Ok(out)
}

/// The `q`-quantile (0..1, linear between order statistics) of `v`; NaN when empty.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(|a, b| a.total_cmp(b));
    let x = q.clamp(0.0, 1.0) * (s.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    if i + 1 < s.len() {
        s[i] + f * (s[i + 1] - s[i])
    } else {
        s[i]
    }
}
