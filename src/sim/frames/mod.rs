//! Simulated camera frames: what a nadir camera over the DEM sees, pixel by pixel
//! (albedo texture, ray caster, shading, sensor noise, PNG encoding).
//!
//! # The scene
//!
//! The ground is the DEM's **bilinear height surface** `z = h(x, y)` (map frame: x east,
//! y north, z up, metres; [`Dem::bilinear`](crate::terrain::Dem::bilinear)). Beyond the
//! map's outer posts the ground is the horizontal plane at the DEM's mean height
//! ([`Renderer::outside_height_m`]), so a footprint that leaves the map still renders.
//! A cell next to a void is transparent: the ray goes on to the cells behind it, and
//! one that meets no cell ends on that plane.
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
//!
//! # Files
//!
//! - `texture.rs`: the albedo texture ([`Albedo`]) and its cached texels
//!   ([`AlbedoCache`]); `hash.rs`: the SplitMix64 hashes they are made of.
//! - `raycast.rs`: the ray caster over the DEM's bilinear surface ([`Renderer::cast`],
//!   [`Hit`]).
//! - `renderer.rs`: the [`Renderer`] and its [`RenderOptions`]: pixel rays, shading,
//!   supersampling, one frame ([`Renderer::render`]).
//! - `noise.rs`: the sensor noise and 8-bit quantisation of a frame row.
//! - `truth.rs`: what a pixel sees, exactly ([`Renderer::ground_point`],
//!   [`Renderer::true_flow`], [`Renderer::image_ground_plane`]).
//! - `png.rs`: a frame as an 8-bit grey PNG ([`encode_png`]).

mod hash;
mod noise;
mod png;
mod raycast;
mod renderer;
mod texture;
mod truth;

pub use png::encode_png;
pub use raycast::Hit;
pub use renderer::{RenderOptions, Renderer};
pub use texture::{Albedo, AlbedoCache, MAX_CACHE_TEXELS};

#[cfg(test)]
mod tests;
