//! The frame renderer of one camera over one DEM: its options, pixel rays, Lambertian
//! shading of the textured ground, supersampled pixels through the sensor.

// `!(a > b)` is deliberate: it is also true when a value is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::noise::RowSensor;
use super::raycast::{BilinearSurface, Eye, Hit};
use super::texture::AlbedoCache;
use crate::terrain::Dem;
use crate::vision::camera::{CameraPose, PinholeCamera};
use crate::vision::image::Gray;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use std::sync::Arc;

/// Options of the renderer (the `[camera]` keys of a scenario with `model = "render"`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Rays per pixel along each axis, [1, 4]. Default 2 (4 rays per pixel).
    pub supersample: u32,
    /// Sensor noise, 1σ in 8-bit counts, [0, 50]. Default 2.
    pub noise_dn: f64,
    /// Sun azimuth, degrees clockwise from north, [0, 360]. Default 150.
    pub sun_azimuth_deg: f64,
    /// Sun elevation above the horizon, degrees, [5, 90]. Default 40.
    pub sun_elevation_deg: f64,
    /// Ambient share of the shading, [0, 1]. Default 0.35.
    pub ambient: f64,
    /// Seed of the albedo texture (the same world in every Monte Carlo run). Default 1.
    pub texture_seed: u64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            supersample: 2,
            noise_dn: 2.0,
            sun_azimuth_deg: 150.0,
            sun_elevation_deg: 40.0,
            ambient: 0.35,
            texture_seed: 1,
        }
    }
}

/// Renders frames of one camera over one DEM (see [`crate::sim::frames`]).
#[derive(Debug)]
pub struct Renderer {
    /// The DEM surface the rays meet.
    pub(super) surface: BilinearSurface,
    texture: Arc<AlbedoCache>,
    pub(super) camera: PinholeCamera,
    k_inv: Matrix3<f64>,
    sun: Vector3<f64>,
    options: RenderOptions,
}

impl Renderer {
    /// A renderer of `camera` over `dem` with `texture`; `None` when the DEM has no
    /// finite height.
    pub fn new(
        dem: &Dem,
        texture: Arc<AlbedoCache>,
        camera: PinholeCamera,
        options: RenderOptions,
    ) -> Option<Renderer> {
        let surface = BilinearSurface::new(dem)?;
        let (az, el) = (
            options.sun_azimuth_deg.to_radians(),
            options.sun_elevation_deg.to_radians(),
        );
        Some(Renderer {
            surface,
            texture,
            camera,
            k_inv: camera.intrinsics.inverse(),
            sun: Vector3::new(az.sin() * el.cos(), az.cos() * el.cos(), el.sin()),
            options,
        })
    }

    /// The height (m) of the ground beyond the map (and under rays that pass through
    /// void cells without meeting the surface): the DEM's mean.
    pub fn outside_height_m(&self) -> f64 {
        self.surface.outside_h
    }

    /// The camera.
    pub fn camera(&self) -> &PinholeCamera {
        &self.camera
    }

    /// The first intersection of the ray `o + t d` (`t > 0`, map frame, `d` need not be
    /// unit) with the ground; `None` when the ray does not go down.
    pub fn cast(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<Hit> {
        self.surface.cast(o, d)
    }

    /// The map direction of the ray through pixel `p` (px) of a camera at `pose`.
    #[inline]
    pub(super) fn ray(&self, pose: &CameraPose, u: f64, v: f64) -> Vector3<f64> {
        let k = &self.k_inv;
        let x = Vector3::new(
            k[(0, 0)] * u + k[(0, 1)] * v + k[(0, 2)],
            k[(1, 1)] * v + k[(1, 2)],
            1.0,
        );
        pose.r_map_from_cam * x
    }

    /// The brightness (before noise, not clamped) of the ground hit by the ray `d`.
    #[inline]
    fn shade(&self, eye: &Eye, d: &Vector3<f64>) -> f64 {
        match self.surface.cast_within(eye, d) {
            Some(h) => {
                let a = self.options.ambient;
                let cos_i = h.normal.dot(&self.sun).max(0.0);
                self.texture.at(h.point.x, h.point.y) * (a + (1.0 - a) * cos_i / self.sun.z)
            }
            None => 0.0,
        }
    }

    /// The lowest and highest post (m) of the cells that any ray of the image at `pose`
    /// can meet: the rays through the image border, between the DEM's highest and
    /// lowest heights, span a ground region (the rays of a pinhole camera through a
    /// convex image fill the convex hull of its border rays); the bounds of the
    /// cells in its bounding box, one cell wider. The whole DEM's when a border ray
    /// does not descend.
    fn footprint_bounds(&self, pose: &CameraPose) -> (f64, f64) {
        let (w, h) = (self.camera.width_px, self.camera.height_px);
        let surface = &self.surface;
        let g = &surface.grid;
        let (mut c_lo, mut c_hi, mut r_lo, mut r_hi) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        let n = 16;
        for i in 0..=n {
            let f = i as f64 / n as f64;
            for (u, v) in [(f * w, 0.0), (f * w, h), (0.0, f * h), (w, f * h)] {
                let d = self.ray(pose, u, v);
                if !(d.z < 0.0) {
                    return (surface.h_min, surface.h_max);
                }
                for z in [surface.h_min, surface.h_max] {
                    let t = ((pose.position.z - z) / -d.z).max(0.0);
                    let p = pose.position + d * t;
                    let (c, r) = g.to_grid(p.x, p.y);
                    c_lo = c_lo.min(c);
                    c_hi = c_hi.max(c);
                    r_lo = r_lo.min(r);
                    r_hi = r_hi.max(r);
                }
            }
        }
        surface.post_range(c_lo, c_hi, r_lo, r_hi)
    }

    /// Renders the frame seen from `pose` (see [`crate::sim::frames`]); `noise_seed` and
    /// `frame` select the sensor-noise streams.
    pub fn render(&self, pose: &CameraPose, noise_seed: u64, frame: u64) -> Gray {
        let (w, h) = (
            self.camera.width_px as usize,
            self.camera.height_px as usize,
        );
        let s = self.options.supersample.clamp(1, 4) as usize;
        let inv = 1.0 / s as f64;
        let sigma = self.options.noise_dn;
        let (h_lo, h_hi) = self.footprint_bounds(pose);
        let eye = self.surface.eye(&pose.position, h_lo, h_hi);
        let mut data = vec![0f32; w * h];
        data.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
            let mut sensor = RowSensor::new(noise_seed, frame, j, sigma);
            for (i, out) in row.iter_mut().enumerate() {
                let mut acc = 0.0;
                for b in 0..s {
                    let v = j as f64 + (b as f64 + 0.5) * inv;
                    for a in 0..s {
                        let u = i as f64 + (a as f64 + 0.5) * inv;
                        acc += self.shade(&eye, &self.ray(pose, u, v));
                    }
                }
                let mean = acc * inv * inv;
                *out = sensor.read(mean);
            }
        });
        Gray {
            width: w,
            height: h,
            data,
        }
    }
}
