//! What a renderer's pixels see, exactly: the ground point of a pixel, its true flow
//! into another camera, and the ground plane an even grid of pixels sees.

use super::renderer::Renderer;
use crate::vision::camera::CameraPose;
use nalgebra::{Vector2, Vector3};

impl Renderer {
    /// The ground point seen at pixel `p` (px, continuous) by a camera at `pose`.
    pub fn ground_point(&self, pose: &CameraPose, p: &Vector2<f64>) -> Option<Vector3<f64>> {
        self.cast(&pose.position, &self.ray(pose, p.x, p.y))
            .map(|h| h.point)
    }

    /// Where the ground seen at pixel `p` of the camera at `pose0` appears in the camera
    /// at `pose1`; `None` when it is behind camera 1 or hidden from it by terrain
    /// (camera 1's ray through the projection hits ground more than
    /// `occlusion_tol_m` from the point).
    pub fn true_flow(
        &self,
        pose0: &CameraPose,
        pose1: &CameraPose,
        p: &Vector2<f64>,
        occlusion_tol_m: f64,
    ) -> Option<Vector2<f64>> {
        let x = self.ground_point(pose0, p)?;
        let q = self.camera.project(&pose1.to_camera(&x))?;
        let y = self.ground_point(pose1, &q)?;
        ((y - x).norm() <= occlusion_tol_m).then_some(q)
    }

    /// The plane distance (m) that a homography fitted to features spread evenly over
    /// the image measures from the camera at `pose`: `d = 1 / mean(1/Z)` over the
    /// ground points of a 9 × 9 grid of pixels (cell centres of the image), `Z` their
    /// depth along the optical axis. (The flow of a point is `∝ T/Z`, so a least-squares
    /// fit of one `T/d` to evenly spread image points sees the mean of `1/Z`; the mean
    /// terrain height over the ground footprint instead weights the far terrain, where a
    /// ground area covers fewer pixels, as much as the near.) NaN when no ray hits.
    pub fn image_plane_distance(&self, pose: &CameraPose) -> f64 {
        let (w, h) = (self.camera.width_px, self.camera.height_px);
        let axis = pose.r_map_from_cam.column(2).into_owned();
        let (mut sum, mut n) = (0.0, 0usize);
        for j in 0..9 {
            for i in 0..9 {
                let (u, v) = ((i as f64 + 0.5) / 9.0 * w, (j as f64 + 0.5) / 9.0 * h);
                if let Some(hit) = self.cast(&pose.position, &self.ray(pose, u, v)) {
                    let z = (hit.point - pose.position).dot(&axis);
                    if z > 0.0 {
                        sum += 1.0 / z;
                        n += 1;
                    }
                }
            }
        }
        if n > 0 {
            n as f64 / sum
        } else {
            f64::NAN
        }
    }

    /// The plane a homography fitted to features spread evenly over the image sees from
    /// the camera at `pose` (map frame): the least-squares plane
    /// `z = z₀ + g_x (x − x_c) + g_y (y − y_c)` through the ground points of a 9 × 9 grid
    /// of pixels (cell centres; `(x_c, y_c)` the camera's horizontal position), as a
    /// normal towards the ground `(g_x, g_y, −1)/√(1 + g²)` and the camera's
    /// perpendicular distance `(z_cam − z₀)/√(1 + g²)` (the footprint plane of
    /// [`crate::sim::flight::footprint_plane`], sampled evenly in the image instead of
    /// on the ground). `None` when fewer than 3 rays hit or the camera is not above it.
    pub fn image_ground_plane(
        &self,
        pose: &CameraPose,
    ) -> Option<crate::vision::odometry::GroundPlane> {
        let (w, h) = (self.camera.width_px, self.camera.height_px);
        let c = pose.position;
        let mut samples = Vec::with_capacity(81);
        for j in 0..9 {
            for i in 0..9 {
                let (u, v) = ((i as f64 + 0.5) / 9.0 * w, (j as f64 + 0.5) / 9.0 * h);
                if let Some(hit) = self.cast(&c, &self.ray(pose, u, v)) {
                    samples.push((hit.point.x - c.x, hit.point.y - c.y, hit.point.z));
                }
            }
        }
        let (z0, (gx, gy)) = crate::terrain::plane::fit_plane(&samples);
        let norm = (1.0 + gx * gx + gy * gy).sqrt();
        let distance_m = (c.z - z0) / norm;
        (distance_m.is_finite() && distance_m > 0.0).then(|| crate::vision::odometry::GroundPlane {
            normal_map: Vector3::new(gx, gy, -1.0) / norm,
            distance_m,
        })
    }
}
