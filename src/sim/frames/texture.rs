//! The procedural albedo texture of the simulated ground ([`Albedo`]) and its cached
//! texels over a flight's corridor ([`AlbedoCache`]).
//!
//! Fields (Voronoi cells with hedges), roads, rectangular patches and fractal value
//! noise, sampled on a 1 m lattice of texels and interpolated bilinearly between them;
//! every texel is a pure function of the seed and its indices ([`super::hash`]), so a
//! cached texel equals the one computed on the fly.

use super::hash::{hash, mix, unit};
use rayon::prelude::*;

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

/// The procedural albedo texture (fields, roads, patches and fractal noise; see
/// [`crate::sim::frames`]).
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
