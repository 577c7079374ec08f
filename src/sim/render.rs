//! Rendered camera frames: what a nadir camera over the DEM sees, pixel by pixel.
//!
//! # The scene
//!
//! The ground is the DEM's **bilinear height surface** `z = h(x, y)` (map frame: x east,
//! y north, z up, metres; [`Dem::bilinear`]). Beyond the map's outer posts the ground
//! is the horizontal plane at the DEM's mean height ([`Renderer::outside_height_m`]),
//! so a footprint that leaves the map still renders. A cell next to a void is
//! transparent: the ray goes on to the cells behind it, and one that meets no cell ends
//! on that plane.
//!
//! Its colour is an **albedo texture** ([`Albedo`]) in `[0.02, 0.98]`, a function of
//! the map position alone, built so that a 30–90 m DEM seen at ~2.6 m per pixel still
//! has corners at every scale:
//! - **fields**: Voronoi cells of jittered seeds on a 140 m lattice (rotated by a seeded
//!   angle), each with its own albedo in [0.18, 0.62], darker hedges 2 m wide along
//!   their borders; polygons with T- and Y-junctions;
//! - **roads**: the borders of a second, 650 m Voronoi tessellation, 6 m wide, bright
//!   (0.78);
//! - **patches**: one in four 36 m lattice cells holds a rectangle 6–24 m a side
//!   (buildings, ponds) of albedo in [0.05, 0.95];
//! - **fractal noise**: value noise on lattices of 64, 32, 16, 8, 4 and 2 m
//!   (smoothstep interpolation), amplitudes ∝ √scale, multiplying the above by
//!   `1 + 0.5 n`, `n ∈ [−1, 1]`.
//!
//! The texture is the bilinear interpolation of these values sampled on a 1 m lattice
//! at integer map coordinates ([`Albedo::texel`]), so a cached raster of texels
//! ([`AlbedoCache`], the flight's corridor) gives exactly the same values as evaluating
//! it on the fly. Every value is a pure function of the texture seed and the lattice
//! indices (a SplitMix64 hash, the same on every machine): no generator state, so
//! the texture is the same in any thread order.
//!
//! # Shading
//!
//! Lambertian with an ambient term, from a sun at azimuth `A` (clockwise from north)
//! and elevation `E`: with the unit surface normal `n` of the bilinear patch at the hit
//! point and `s = (sin A cos E, cos A cos E, sin E)`,
//! `I = albedo · (a + (1 − a) · max(0, n·s) / sin E)`, `a` = [`RenderOptions::ambient`];
//! flat ground shows the albedo itself.
//!
//! # One frame ([`Renderer::render`])
//!
//! Pixel `(i, j)` (column, row) covers `[i, i+1] × [j, j+1]` in the pixel convention of
//! [`crate::vision::camera`]. It is the mean of `S × S` rays through
//! `(i + (a + ½)/S, j + (b + ½)/S)`, `a, b = 0..S−1` (`S` =
//! [`RenderOptions::supersample`]), each cast from the camera centre along
//! `R_map←cam · A⁻¹ (u, v, 1)ᵀ` to its first intersection with the ground
//! ([`Renderer::cast`]: the DEM cells are walked along the ray between the heights of
//! the highest and the lowest post the frame can see (the cells under the bounding box
//! of the border rays between the DEM's extreme heights), a cell whose highest post is
//! below the ray where it leaves the cell is skipped, and in the others the ray meets
//! the bilinear patch where a quadratic in the ray parameter has its first root,
//! exactly). Then
//! sensor noise `N(0, σ²)` (σ = [`RenderOptions::noise_dn`] in 8-bit counts) is added
//! and the value is quantised to 8 bits: `q = clamp(round(255 I + σ z), 0, 255)`, and the
//! frame holds `q / 255`, which is what reading the frame back from an 8-bit PNG
//! gives. The noise of row `j` of frame `k` comes from its own ChaCha8 stream seeded
//! from `(noise seed, k, j)`, so rows render in parallel (rayon) with the same result
//! for any thread count.
//!
//! # True flow
//!
//! [`Renderer::ground_point`] casts the ray of any (sub-)pixel and returns the ground
//! point it hits, so the true position of a frame-0 pixel in frame 1
//! ([`Renderer::true_flow`]) is that point projected into camera 1: exact, parallax and
//! occlusion included.

// `!(a > b)` is deliberate: it is also true when a value is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::terrain::{Dem, MapGrid};
use crate::vision::camera::{CameraPose, PinholeCamera};
use crate::vision::image::Gray;
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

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

/// `x.floor()` for finite `|x| < 2⁶³` without a libm call (x86-64 without SSE4.1 has no
/// rounding instruction): the truncation, one less where it rounded up.
#[inline]
fn floor(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// SplitMix64 finaliser: a portable 64-bit mix.
#[inline]
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of a lattice point of a texture layer.
#[inline]
fn hash(seed: u64, layer: u64, ix: i64, iy: i64) -> u64 {
    mix(seed
        .wrapping_add(layer.wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add((ix as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93))
        .wrapping_add((iy as u64).wrapping_mul(0xA076_1D64_78BD_642F))
        .wrapping_add(0x2545_F491_4F6C_DD1D))
}

/// The hash as a uniform number in [0, 1).
#[inline]
fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// The procedural albedo texture (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Albedo {
    seed: u64,
    /// Rotation (cos, sin) of the field lattice.
    rot_fields: (f64, f64),
    /// Rotation of the road lattice.
    rot_roads: (f64, f64),
}

/// Field lattice (m).
const FIELD_M: f64 = 140.0;
/// Hedge half-width (m) on the Voronoi border measure `(d2 − d1) / 2`.
const HEDGE_M: f64 = 1.0;
/// Road lattice (m).
const ROAD_M: f64 = 650.0;
/// Road half-width (m).
const ROAD_HALF_M: f64 = 3.0;
/// Patch lattice (m).
const PATCH_M: f64 = 36.0;
/// Value-noise octaves (lattice, m).
const OCTAVES_M: [f64; 6] = [64.0, 32.0, 16.0, 8.0, 4.0, 2.0];

impl Albedo {
    /// The texture of `seed`.
    pub fn new(seed: u64) -> Albedo {
        let a = unit(hash(seed, 100, 0, 0)) * std::f64::consts::PI;
        let b = unit(hash(seed, 101, 0, 0)) * std::f64::consts::PI;
        Albedo {
            seed,
            rot_fields: (a.cos(), a.sin()),
            rot_roads: (b.cos(), b.sin()),
        }
    }

    /// Nearest and second-nearest distances (m) to the jittered seeds of a Voronoi
    /// lattice of spacing `cell` (rotated by `rot`), and the nearest seed's hash.
    fn voronoi(&self, layer: u64, x: f64, y: f64, cell: f64, rot: (f64, f64)) -> (f64, f64, u64) {
        let (c, s) = rot;
        let (u, v) = ((c * x + s * y) / cell, (-s * x + c * y) / cell);
        let (iu, iv) = (floor(u) as i64, floor(v) as i64);
        let (mut d1, mut d2, mut id) = (f64::INFINITY, f64::INFINITY, 0u64);
        for dj in -1..=1 {
            for di in -1..=1 {
                let h = hash(self.seed, layer, iu + di, iv + dj);
                let jx = (h & 0xFFFF_FFFF) as f64 / 4_294_967_296.0;
                let jy = (h >> 32) as f64 / 4_294_967_296.0;
                let px = (iu + di) as f64 + 0.1 + 0.8 * jx;
                let py = (iv + dj) as f64 + 0.1 + 0.8 * jy;
                let d = ((u - px).powi(2) + (v - py).powi(2)).sqrt() * cell;
                if d < d1 {
                    d2 = d1;
                    d1 = d;
                    id = h;
                } else if d < d2 {
                    d2 = d;
                }
            }
        }
        (d1, d2, id)
    }

    /// Value noise of one octave in [−1, 1] (smoothstep between lattice values).
    fn value_noise(&self, layer: u64, x: f64, y: f64, cell: f64) -> f64 {
        let (u, v) = (x / cell, y / cell);
        let (iu, iv) = (floor(u), floor(v));
        let (fu, fv) = (u - iu, v - iv);
        let (iu, iv) = (iu as i64, iv as i64);
        let g = |i: i64, j: i64| 2.0 * unit(hash(self.seed, layer, i, j)) - 1.0;
        let (su, sv) = (fu * fu * (3.0 - 2.0 * fu), fv * fv * (3.0 - 2.0 * fv));
        let top = g(iu, iv) + su * (g(iu + 1, iv) - g(iu, iv));
        let bot = g(iu, iv + 1) + su * (g(iu + 1, iv + 1) - g(iu, iv + 1));
        top + sv * (bot - top)
    }

    /// The texture's defining value at a map point (m), before the 1 m lattice.
    pub fn procedural(&self, x: f64, y: f64) -> f64 {
        // Fields and hedges.
        let (d1, d2, id) = self.voronoi(1, x, y, FIELD_M, self.rot_fields);
        let mut a = 0.18 + 0.44 * unit(mix(id));
        if 0.5 * (d2 - d1) < HEDGE_M {
            a *= 0.55;
        }
        // Patches: a rectangle in one of four cells.
        let (pi, pj) = (floor(x / PATCH_M) as i64, floor(y / PATCH_M) as i64);
        let h = hash(self.seed, 2, pi, pj);
        if h & 3 == 0 {
            let r = |k: u32| ((h >> (8 * k + 2)) & 0xFF) as f64 / 255.0;
            let (w, hgt) = (6.0 + 18.0 * r(0), 6.0 + 18.0 * r(1));
            let ox = pi as f64 * PATCH_M + r(2) * (PATCH_M - w);
            let oy = pj as f64 * PATCH_M + r(3) * (PATCH_M - hgt);
            if x >= ox && x < ox + w && y >= oy && y < oy + hgt {
                a = 0.05 + 0.9 * r(4);
            }
        }
        // Roads.
        let (e1, e2, _) = self.voronoi(3, x, y, ROAD_M, self.rot_roads);
        if 0.5 * (e2 - e1) < ROAD_HALF_M {
            a = 0.78;
        }
        // Fractal noise.
        let (mut n, mut norm) = (0.0, 0.0);
        for (k, &cell) in OCTAVES_M.iter().enumerate() {
            let w = cell.sqrt();
            n += w * self.value_noise(10 + k as u64, x, y, cell);
            norm += w;
        }
        (a * (1.0 + 0.5 * n / norm)).clamp(0.02, 0.98)
    }

    /// The texel at integer map coordinates `(ix, iy)` (m).
    #[inline]
    pub fn texel(&self, ix: i64, iy: i64) -> f32 {
        self.procedural(ix as f64, iy as f64) as f32
    }

    /// The albedo at a map point: bilinear between the four texels around it.
    pub fn at(&self, x: f64, y: f64) -> f64 {
        let (fx, fy) = (floor(x), floor(y));
        let (ix, iy) = (fx as i64, fy as i64);
        let (ax, ay) = (x - fx, y - fy);
        let t = |i, j| self.texel(i, j) as f64;
        let top = t(ix, iy) + ax * (t(ix + 1, iy) - t(ix, iy));
        let bot = t(ix, iy + 1) + ax * (t(ix + 1, iy + 1) - t(ix, iy + 1));
        top + ay * (bot - top)
    }
}

/// The texels of an [`Albedo`] over a rectangle of the map, computed once (in parallel)
/// and looked up; outside it the texels are computed on the fly, so [`AlbedoCache::at`]
/// equals [`Albedo::at`] everywhere.
#[derive(Debug, Clone)]
pub struct AlbedoCache {
    pub albedo: Albedo,
    /// Texel indices of the first cached texel.
    ix0: i64,
    iy0: i64,
    w: usize,
    h: usize,
    /// Row-major, row 0 at `iy0` (south).
    data: Vec<f32>,
}

/// Most texels an [`AlbedoCache`] holds (64 M, 256 MiB); a larger rectangle is cached
/// only in part (its south-west corner) and the rest computed on the fly.
pub const MAX_CACHE_TEXELS: usize = 1 << 26;

impl AlbedoCache {
    /// The texels of `albedo` covering the map rectangle `x ∈ [x0, x1]`, `y ∈ [y0, y1]`
    /// (m).
    pub fn new(albedo: Albedo, x0: f64, x1: f64, y0: f64, y1: f64) -> AlbedoCache {
        let ix0 = x0.floor() as i64;
        let iy0 = y0.floor() as i64;
        let w = ((x1.ceil() as i64 - ix0 + 2).max(0) as usize).min(1 << 16);
        let h = ((y1.ceil() as i64 - iy0 + 2).max(0) as usize).min(MAX_CACHE_TEXELS / w.max(1));
        let mut data = vec![0f32; w * h];
        data.par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(j, row)| {
                for (i, v) in row.iter_mut().enumerate() {
                    *v = albedo.texel(ix0 + i as i64, iy0 + j as i64);
                }
            });
        AlbedoCache {
            albedo,
            ix0,
            iy0,
            w,
            h,
            data,
        }
    }

    #[inline]
    fn texel(&self, ix: i64, iy: i64) -> f64 {
        let (i, j) = (ix - self.ix0, iy - self.iy0);
        if i >= 0 && j >= 0 && (i as usize) < self.w && (j as usize) < self.h {
            self.data[j as usize * self.w + i as usize] as f64
        } else {
            self.albedo.texel(ix, iy) as f64
        }
    }

    /// The albedo at a map point (m), bilinear between texels (= [`Albedo::at`]).
    #[inline]
    pub fn at(&self, x: f64, y: f64) -> f64 {
        let (fx, fy) = (floor(x), floor(y));
        let (ix, iy) = (fx as i64, fy as i64);
        let (ax, ay) = (x - fx, y - fy);
        let (i, j) = (ix - self.ix0, iy - self.iy0);
        let (t00, t10, t01, t11) =
            if i >= 0 && j >= 0 && (i as usize) + 1 < self.w && (j as usize) + 1 < self.h {
                let k = j as usize * self.w + i as usize;
                let d = &self.data;
                (
                    d[k] as f64,
                    d[k + 1] as f64,
                    d[k + self.w] as f64,
                    d[k + self.w + 1] as f64,
                )
            } else {
                (
                    self.texel(ix, iy),
                    self.texel(ix + 1, iy),
                    self.texel(ix, iy + 1),
                    self.texel(ix + 1, iy + 1),
                )
            };
        let top = t00 + ax * (t10 - t00);
        let bot = t01 + ax * (t11 - t01);
        top + ay * (bot - top)
    }
}

/// A ray's intersection with the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// The ground point (map, m).
    pub point: Vector3<f64>,
    /// Unit surface normal there (pointing up).
    pub normal: Vector3<f64>,
}

/// A ray `o + t d` with its grid coordinates `c = c0 + t gc`, `r = r0 + t gr`.
#[derive(Debug, Clone, Copy)]
struct GridRay {
    o: Vector3<f64>,
    d: Vector3<f64>,
    c0: f64,
    r0: f64,
    gc: f64,
    gr: f64,
}

/// The origin of a frame's rays: its map position `o`, that position's (column, row)
/// in the DEM grid `oc`, and the heights (m) between which the rays can meet the DEM
/// surface (the footprint's lowest and highest posts, or the whole DEM's).
#[derive(Debug, Clone, Copy)]
struct Eye {
    o: Vector3<f64>,
    oc: (f64, f64),
    h_lo: f64,
    h_hi: f64,
}

/// Renders frames of one camera over one DEM (see the module docs).
#[derive(Debug)]
pub struct Renderer<'a> {
    /// Per DEM cell (row-major, `(rows − 1) × (cols − 1)`): the bilinear patch
    /// `h = h00 + a u + b v + k u v` as `[h00, a, b, k, max, min]` (NaN next to a void).
    cells: Vec<[f64; 6]>,
    grid: MapGrid,
    h_min: f64,
    h_max: f64,
    outside_h: f64,
    texture: &'a AlbedoCache,
    camera: PinholeCamera,
    k_inv: Matrix3<f64>,
    sun: Vector3<f64>,
    options: RenderOptions,
}

impl<'a> Renderer<'a> {
    /// A renderer of `camera` over `dem` with `texture`; `None` when the DEM has no
    /// finite height.
    pub fn new(
        dem: &'a Dem,
        texture: &'a AlbedoCache,
        camera: PinholeCamera,
        options: RenderOptions,
    ) -> Option<Renderer<'a>> {
        let (mut lo, mut hi, mut sum, mut n) = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0usize);
        for &h in dem.heights() {
            if h.is_finite() {
                lo = lo.min(h as f64);
                hi = hi.max(h as f64);
                sum += h as f64;
                n += 1;
            }
        }
        if n == 0 {
            return None;
        }
        let (az, el) = (
            options.sun_azimuth_deg.to_radians(),
            options.sun_elevation_deg.to_radians(),
        );
        let g = dem.map_grid();
        let mut cells = Vec::with_capacity((g.rows - 1) * (g.cols - 1));
        for r in 0..g.rows - 1 {
            for c in 0..g.cols - 1 {
                let h00 = dem.post(r, c) as f64;
                let h01 = dem.post(r, c + 1) as f64;
                let h10 = dem.post(r + 1, c) as f64;
                let h11 = dem.post(r + 1, c + 1) as f64;
                cells.push([
                    h00,
                    h01 - h00,
                    h10 - h00,
                    h00 - h01 - h10 + h11,
                    h00.max(h01).max(h10).max(h11),
                    h00.min(h01).min(h10).min(h11),
                ]);
            }
        }
        Some(Renderer {
            cells,
            grid: g,
            h_min: lo,
            h_max: hi,
            outside_h: sum / n as f64,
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
        self.outside_h
    }

    /// The camera.
    pub fn camera(&self) -> &PinholeCamera {
        &self.camera
    }

    /// The first intersection of the ray `o + t d` (`t > 0`, map frame, `d` need not be
    /// unit) with the ground; `None` when the ray does not go down.
    pub fn cast(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<Hit> {
        self.cast_within(&self.eye(o, self.h_min, self.h_max), d)
    }

    /// The origin `o` of rays known to meet the DEM surface, if at all, between the
    /// heights `h_lo` and `h_hi` (m).
    fn eye(&self, o: &Vector3<f64>, h_lo: f64, h_hi: f64) -> Eye {
        Eye {
            o: *o,
            oc: self.grid.to_grid(o.x, o.y),
            h_lo,
            h_hi,
        }
    }

    /// [`Renderer::cast`] of the ray `d` from `eye`.
    #[inline]
    fn cast_within(&self, eye: &Eye, d: &Vector3<f64>) -> Option<Hit> {
        let Eye { o, oc, h_lo, h_hi } = *eye;
        if !(d.z < 0.0) {
            return None;
        }
        let g = &self.grid;
        // The ray between the heights of the highest and the lowest post.
        let t_top = ((o.z - h_hi) / -d.z).max(0.0);
        let t_bot = (o.z - h_lo) / -d.z;
        // In grid coordinates: c = c0 + t·gc, r = r0 + t·gr.
        let (c0, r0) = oc;
        let (gc, gr) = (d.x / g.dx, -d.y / g.dy);
        let (cmax, rmax) = ((g.cols - 1) as f64, (g.rows - 1) as f64);
        // Slab clip to the grid box.
        let (mut ta, mut tb) = (t_top, t_bot);
        for (p, dp, hi) in [(c0, gc, cmax), (r0, gr, rmax)] {
            if dp.abs() < 1e-300 {
                if p < 0.0 || p > hi {
                    ta = f64::INFINITY;
                }
            } else {
                let (t1, t2) = ((0.0 - p) / dp, (hi - p) / dp);
                ta = ta.max(t1.min(t2));
                tb = tb.min(t1.max(t2));
            }
        }
        let ray = GridRay {
            o,
            d: *d,
            c0,
            r0,
            gc,
            gr,
        };
        if ta <= tb {
            if let Some(hit) = self.walk(&ray, ta, tb) {
                return Some(hit);
            }
        }
        // Beyond the map, or through voids: the plane at the mean height.
        let t = (o.z - self.outside_h) / -d.z;
        (t > 0.0).then(|| Hit {
            point: o + d * t,
            normal: Vector3::z(),
        })
    }

    /// Walks the cells crossed by the ray for `t ∈ [ta, tb]` (inside the grid).
    fn walk(&self, ray: &GridRay, ta: f64, tb: f64) -> Option<Hit> {
        let GridRay { c0, r0, gc, gr, .. } = *ray;
        let g = &self.grid;
        let (cols, rows) = (g.cols, g.rows);
        let c_at = |t: f64| c0 + t * gc;
        let r_at = |t: f64| r0 + t * gr;
        // floor(v) clamped to [0, n − 2]; for v ≥ 0 the cast is the floor, and below 0
        // (or NaN) both give 0, so this is `v.floor().max(0.0)` without a libm call.
        let cell = |v: f64, n: usize| (v.max(0.0) as usize).min(n - 2);
        // Start cell: from a point just inside the interval.
        let t_probe = ta + 1e-9 * (tb - ta);
        let mut ci = cell(c_at(t_probe), cols) as i64;
        let mut ri = cell(r_at(t_probe), rows) as i64;
        let step_c: i64 = if gc > 0.0 { 1 } else { -1 };
        let step_r: i64 = if gr > 0.0 { 1 } else { -1 };
        let next = |i: i64, step: i64, p: f64, dp: f64| -> f64 {
            if dp.abs() < 1e-300 {
                f64::INFINITY
            } else {
                let b = if step > 0 { i + 1 } else { i } as f64;
                (b - p) / dp
            }
        };
        let mut t0 = ta;
        let mut guard = 0usize;
        // The ray parameter at the next column and row boundary; only the axis that
        // steps is recomputed (the other's boundary is the same).
        let (mut tc, mut tr) = (next(ci, step_c, c0, gc), next(ri, step_r, r0, gr));
        loop {
            let t1 = tc.min(tr).min(tb);
            if let Some(h) = self.in_cell(ray, ci as usize, ri as usize, t0, t1) {
                return Some(h);
            }
            if t1 >= tb {
                return None;
            }
            if tc <= tr {
                ci += step_c;
                tc = next(ci, step_c, c0, gc);
            } else {
                ri += step_r;
                tr = next(ri, step_r, r0, gr);
            }
            if ci < 0 || ri < 0 || ci as usize > cols - 2 || ri as usize > rows - 2 {
                return None;
            }
            t0 = t1;
            guard += 1;
            if guard > 4 * (cols + rows) {
                return None;
            }
        }
    }

    /// The ray's first intersection with the bilinear patch of cell (`ci`, `ri`) for
    /// `t ∈ [t0, t1]`: `z(t) − h(u(t), v(t))` is quadratic in t.
    fn in_cell(&self, ray: &GridRay, ci: usize, ri: usize, t0: f64, t1: f64) -> Option<Hit> {
        let GridRay {
            o,
            d,
            c0,
            r0,
            gc,
            gr,
        } = *ray;
        let [h00, a, b, k, h_max, _] = self.cells[ri * (self.grid.cols - 1) + ci];
        // The ray descends: above the cell's highest post at the exit, it misses the
        // patch (also false next to a void, whose NaN fails every comparison).
        if !(o.z + t1 * d.z <= h_max) {
            return None;
        }
        // u = u0 + t·gc, v = v0 + t·gr (cell-local), h = h00 + a u + b v + k u v.
        let (u0, v0) = (c0 - ci as f64, r0 - ri as f64);
        // f(t) = o.z + t d.z − h(u, v) = A t² + B t + C.
        let qa = -k * gc * gr;
        let qb = d.z - a * gc - b * gr - k * (u0 * gr + v0 * gc);
        let qc = o.z - h00 - a * u0 - b * v0 - k * u0 * v0;
        let f = |t: f64| (qa * t + qb) * t + qc;
        let t = if f(t0) <= 0.0 {
            t0
        } else {
            // Smallest root in [t0, t1] (the stable form of the quadratic formula: with
            // a tiny A the small root is C / q, accurate).
            let mut best = f64::INFINITY;
            if qa == 0.0 {
                if qb != 0.0 {
                    best = -qc / qb;
                }
            } else {
                let disc = qb * qb - 4.0 * qa * qc;
                if disc >= 0.0 {
                    let sq = disc.sqrt();
                    let q = -0.5 * (qb + qb.signum() * sq);
                    for r in [q / qa, if q != 0.0 { qc / q } else { f64::INFINITY }] {
                        if r >= t0 && r <= t1 && r < best {
                            best = r;
                        }
                    }
                }
            }
            if !(best >= t0 && best <= t1) {
                return None;
            }
            best
        };
        if !h00.is_finite() {
            return None;
        }
        let (u, v) = (u0 + t * gc, v0 + t * gr);
        // Gradient in (u, v), then in metres (u grows east, v grows south).
        let hu = a + k * v;
        let hv = b + k * u;
        let (hx, hy) = (hu / self.grid.dx, -hv / self.grid.dy);
        let n = Vector3::new(-hx, -hy, 1.0).normalize();
        let p = o + d * t;
        Some(Hit {
            point: p,
            normal: n,
        })
    }

    /// The map direction of the ray through pixel `p` (px) of a camera at `pose`.
    #[inline]
    fn ray(&self, pose: &CameraPose, u: f64, v: f64) -> Vector3<f64> {
        let k = &self.k_inv;
        let x = Vector3::new(
            k[(0, 0)] * u + k[(0, 1)] * v + k[(0, 2)],
            k[(1, 1)] * v + k[(1, 2)],
            1.0,
        );
        pose.r_map_from_cam * x
    }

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

    /// The brightness (before noise, not clamped) of the ground hit by the ray `d`.
    #[inline]
    fn shade(&self, eye: &Eye, d: &Vector3<f64>) -> f64 {
        match self.cast_within(eye, d) {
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
        let g = &self.grid;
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
                    return (self.h_min, self.h_max);
                }
                for z in [self.h_min, self.h_max] {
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
        let (nc, nr) = (g.cols - 1, g.rows - 1);
        let clamp = |v: f64, n: usize| v.clamp(0.0, (n - 1) as f64) as usize;
        let (c0, c1) = (clamp(c_lo.floor() - 1.0, nc), clamp(c_hi.ceil() + 1.0, nc));
        let (r0, r1) = (clamp(r_lo.floor() - 1.0, nr), clamp(r_hi.ceil() + 1.0, nr));
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for r in r0..=r1 {
            for c in c0..=c1 {
                let cell = &self.cells[r * nc + c];
                if cell[4].is_finite() {
                    hi = hi.max(cell[4]);
                    lo = lo.min(cell[5]);
                }
            }
        }
        if lo <= hi {
            (lo, hi)
        } else {
            (self.h_min, self.h_max)
        }
    }

    /// Renders the frame seen from `pose` (see the module docs); `noise_seed` and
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
        let eye = self.eye(&pose.position, h_lo, h_hi);
        let mut data = vec![0f32; w * h];
        data.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
            let mut rng = ChaCha8Rng::seed_from_u64(mix(
                noise_seed ^ mix(frame.wrapping_add(1)).wrapping_add(j as u64)
            ));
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
                let z: f64 = if sigma > 0.0 {
                    StandardNormal.sample(&mut rng)
                } else {
                    0.0
                };
                let q = (255.0 * mean + sigma * z).round().clamp(0.0, 255.0);
                *out = q as f32 / 255.0;
            }
        });
        Gray {
            width: w,
            height: h,
            data,
        }
    }
}

/// A frame as an 8-bit grey PNG (the values are multiples of 1/255, as
/// [`Renderer::render`] makes them, so reading it back gives the same frame).
pub fn encode_png(img: &Gray) -> Vec<u8> {
    let buf = image::GrayImage::from_fn(img.width as u32, img.height as u32, |x, y| {
        let v = img.data[y as usize * img.width + x as usize];
        image::Luma([(v * 255.0).round().clamp(0.0, 255.0) as u8])
    });
    let mut bytes = Vec::new();
    // Encoding an in-memory buffer fails only on allocation.
    let _ = buf.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    );
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::terrain::Crs;
    use crate::vision::camera::Attitude;

    fn planar_dem(slope_x: f64) -> Dem {
        let (rows, cols) = (41, 41);
        let mut h = Vec::with_capacity(rows * cols);
        for _ in 0..rows {
            for c in 0..cols {
                h.push((100.0 + slope_x * 50.0 * c as f64) as f32);
            }
        }
        Dem::new(
            rows,
            cols,
            h,
            Crs::Projected {
                epsg: None,
                description: "test".into(),
            },
            0.0,
            2000.0,
            50.0,
            50.0,
        )
        .unwrap()
    }

    #[test]
    fn cache_equals_procedural() {
        let a = Albedo::new(7);
        let c = AlbedoCache::new(a, 10.0, 60.0, -20.0, 30.0);
        for k in 0..200 {
            let x = -5.0 + 0.37 * k as f64;
            let y = -25.0 + 0.29 * k as f64;
            assert_eq!(c.at(x, y), a.at(x, y), "at ({x}, {y})");
        }
    }

    #[test]
    fn cast_hits_planes_exactly() {
        for slope in [0.0, 0.3] {
            let dem = planar_dem(slope);
            let tex = AlbedoCache::new(Albedo::new(1), 0.0, 1.0, 0.0, 1.0);
            let cam = PinholeCamera::from_fov(64.0, 48.0, 45f64.to_radians()).unwrap();
            let r = Renderer::new(&dem, &tex, cam, RenderOptions::default()).unwrap();
            let o = Vector3::new(1000.0, 1000.0, 2500.0);
            for d in [
                Vector3::new(0.0, 0.0, -1.0),
                Vector3::new(0.3, -0.2, -1.0),
                Vector3::new(-0.41, 0.05, -1.0),
            ] {
                let hit = r.cast(&o, &d).unwrap();
                let want = 100.0 + slope * hit.point.x;
                assert!((hit.point.z - want).abs() < 1e-6, "{slope} {d:?}: {hit:?}");
                // On the ray.
                let t = (o.z - hit.point.z) / -d.z;
                assert!((o + d * t - hit.point).norm() < 1e-6);
                let n_want = Vector3::new(-slope, 0.0, 1.0).normalize();
                assert!((hit.normal - n_want).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn true_flow_over_a_plane_is_the_analytic_shift() {
        // Flat ground at 100 m, cameras 2000 m above it, 30 m apart east: a nadir
        // camera heading north has image x east, so the ground moves by −f·30/2000 px.
        let dem = planar_dem(0.0);
        let tex = AlbedoCache::new(Albedo::new(1), 0.0, 1.0, 0.0, 1.0);
        let cam = PinholeCamera::from_fov(640.0, 480.0, 45f64.to_radians()).unwrap();
        let r = Renderer::new(&dem, &tex, cam, RenderOptions::default()).unwrap();
        let p0 = CameraPose::nadir(Vector3::new(1000.0, 1000.0, 2100.0), &Attitude::default());
        let p1 = CameraPose::nadir(Vector3::new(1030.0, 1000.0, 2100.0), &Attitude::default());
        // A level camera over flat ground: every depth is the height above it.
        assert!((r.image_plane_distance(&p0) - 2000.0).abs() < 1e-6);
        let g = r.image_ground_plane(&p0).unwrap();
        assert!((g.distance_m - 2000.0).abs() < 1e-6 && (g.normal_map.z + 1.0).abs() < 1e-12);
        let f = cam.intrinsics.a;
        for p in [
            Vector2::new(320.0, 240.0),
            Vector2::new(13.3, 470.1),
            Vector2::new(600.0, 5.0),
        ] {
            let q = r.true_flow(&p0, &p1, &p, 1e-6).unwrap();
            assert!(
                (q - p - Vector2::new(-f * 30.0 / 2000.0, 0.0)).norm() < 1e-9,
                "{p} → {q}"
            );
        }
    }

    #[test]
    fn render_is_deterministic_and_textured() {
        let dem = planar_dem(0.1);
        let tex = AlbedoCache::new(Albedo::new(3), 0.0, 2000.0, 0.0, 2000.0);
        let cam = PinholeCamera::from_fov(80.0, 60.0, 45f64.to_radians()).unwrap();
        let r = Renderer::new(&dem, &tex, cam, RenderOptions::default()).unwrap();
        let pose = CameraPose::nadir(Vector3::new(1000.0, 1000.0, 400.0), &Attitude::default());
        let a = r.render(&pose, 5, 0);
        let b = r.render(&pose, 5, 0);
        assert_eq!(a, b);
        let c = r.render(&pose, 5, 1);
        assert_ne!(a, c, "another frame draws other noise");
        let (_, sd) = a.mean_std();
        assert!(sd > 0.03, "texture contrast {sd}");
        assert!(a
            .data
            .iter()
            .all(|v| (v * 255.0 - (v * 255.0).round()).abs() < 1e-4));
    }
}
