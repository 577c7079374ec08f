//! Ground features: static 3-D points on the DEM surface, and what a camera sees of
//! them.
//!
//! # The feature field
//!
//! The map is cut into square tiles of `tile_m` metres aligned with the map origin
//! (tile `(i, j)` spans `[i·tile, (i+1)·tile) × [j·tile, (j+1)·tile)`). A tile's points
//! come from its own generator, `ChaCha8Rng::seed_from_u64(tile_seed(seed, i, j))`: a
//! Poisson count of mean `density · tile²`, then uniform positions in the tile, and the
//! height from [`Dem::height_at`] (points over voids or outside the DEM are dropped).
//! Tiles are generated lazily, only where a camera looks, so the same point exists in
//! every frame that sees it and nothing depends on the order of the queries.
//!
//! The paper's density is 5 points per 100 m × 100 m ([`FeatureField::PAPER_DENSITY`]),
//! about 1000 points in the footprint of a 45° camera at 2 km.
//!
//! # Visibility
//!
//! A point is seen when it is in front of the camera and projects inside the image.
//! There is no occlusion test (terrain hiding terrain): at nadir from 2 km over 3″
//! terrain it is negligible.

use super::camera::{CameraPose, PinholeCamera};
use super::error::{VResult, VisionError};
use crate::terrain::Dem;
use nalgebra::{Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson, StandardNormal};

/// The identity of a feature: its tile and its index in the tile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct FeatureId {
    pub tile_x: i64,
    pub tile_y: i64,
    pub index: u32,
}

/// A static 3-D point on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feature {
    pub id: FeatureId,
    /// Map position (m): east, north, height.
    pub position: Vector3<f64>,
}

/// A seeded, lazily generated field of ground features (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureField {
    seed: u64,
    density_per_m2: f64,
    tile_m: f64,
}

/// SplitMix64's finaliser: a portable 64-bit mix.
#[inline]
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of tile `(ix, iy)` of a field with `seed`: a portable hash of the three.
pub fn tile_seed(seed: u64, ix: i64, iy: i64) -> u64 {
    let h = splitmix64(seed ^ 0x7674_726E_6665_6174); // "vtrnfeat"
    let h = splitmix64(h ^ ix as u64);
    splitmix64(h ^ (iy as u64).rotate_left(29))
}

/// At most this many tiles per query (a guard against absurd footprints).
const MAX_TILES: i64 = 1_000_000;

impl FeatureField {
    /// The paper's feature density: 5 per 100 m × 100 m (per m²).
    pub const PAPER_DENSITY: f64 = 5.0 / 10_000.0;
    /// The default tile size (m).
    pub const DEFAULT_TILE_M: f64 = 200.0;

    /// A field with `density_per_m2` features per square metre (≥ 0, finite) on tiles of
    /// `tile_m` metres (> 0, finite; the mean count per tile must stay below 10⁷).
    pub fn new(seed: u64, density_per_m2: f64, tile_m: f64) -> VResult<FeatureField> {
        if !(density_per_m2.is_finite() && density_per_m2 >= 0.0) {
            return Err(VisionError::param(
                "feature density",
                format!("{density_per_m2} per m²: must be finite and ≥ 0"),
            ));
        }
        if !(tile_m.is_finite() && tile_m > 0.0) {
            return Err(VisionError::param(
                "feature tile size",
                format!("{tile_m} m: must be finite and > 0"),
            ));
        }
        if density_per_m2 * tile_m * tile_m > 1e7 {
            return Err(VisionError::param(
                "feature density",
                format!("{density_per_m2} per m² on {tile_m} m tiles: over 10⁷ per tile"),
            ));
        }
        Ok(FeatureField {
            seed,
            density_per_m2,
            tile_m,
        })
    }

    /// The paper's field: 5 per 100 m × 100 m on 200 m tiles.
    pub fn paper(seed: u64) -> FeatureField {
        FeatureField::new(seed, Self::PAPER_DENSITY, Self::DEFAULT_TILE_M).expect("valid")
    }

    /// Features per square metre.
    pub fn density_per_m2(&self) -> f64 {
        self.density_per_m2
    }

    /// Tile size (m).
    pub fn tile_m(&self) -> f64 {
        self.tile_m
    }

    /// The features of tile `(ix, iy)` (deterministic in the seed and the tile).
    pub fn tile_features(&self, dem: &Dem, ix: i64, iy: i64) -> Vec<Feature> {
        let lambda = self.density_per_m2 * self.tile_m * self.tile_m;
        if lambda <= 0.0 {
            return Vec::new();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(tile_seed(self.seed, ix, iy));
        let count = Poisson::new(lambda)
            .map(|p| p.sample(&mut rng))
            .unwrap_or(0.0) as u32;
        let x0 = ix as f64 * self.tile_m;
        let y0 = iy as f64 * self.tile_m;
        let mut out = Vec::with_capacity(count as usize);
        for index in 0..count {
            let fx: f64 = rand::RngExt::random(&mut rng);
            let fy: f64 = rand::RngExt::random(&mut rng);
            let x = x0 + fx * self.tile_m;
            let y = y0 + fy * self.tile_m;
            let z = dem.height_at(x, y);
            if z.is_finite() {
                out.push(Feature {
                    id: FeatureId {
                        tile_x: ix,
                        tile_y: iy,
                        index,
                    },
                    position: Vector3::new(x, y, z),
                });
            }
        }
        out
    }

    /// All features in the map rectangle `[x_min, x_max] × [y_min, y_max]`, ordered by
    /// tile (x, then y) and index.
    pub fn features_in(
        &self,
        dem: &Dem,
        x_min: f64,
        x_max: f64,
        y_min: f64,
        y_max: f64,
    ) -> VResult<Vec<Feature>> {
        self.features_in_cached(dem, [x_min, x_max, y_min, y_max], &mut TileCache::default())
    }

    /// [`FeatureField::features_in`] for the rectangle `[x_min, x_max, y_min, y_max]`,
    /// taking the tiles of the previous query from `cache` instead of generating them
    /// again (successive frames of a flight share most of their tiles). The cache then
    /// holds this query's tiles. Same result as without a cache: a tile's points depend
    /// only on the seed and the tile. `cache` must only be used with this field and
    /// `dem`.
    pub fn features_in_cached(
        &self,
        dem: &Dem,
        rect: [f64; 4],
        cache: &mut TileCache,
    ) -> VResult<Vec<Feature>> {
        let [x_min, x_max, y_min, y_max] = rect;
        if !rect.iter().all(|v| v.is_finite()) {
            return Err(VisionError::NonFinite {
                what: "feature query rectangle".into(),
                index: 0,
            });
        }
        let ix0 = (x_min / self.tile_m).floor() as i64;
        let ix1 = (x_max / self.tile_m).floor() as i64;
        let iy0 = (y_min / self.tile_m).floor() as i64;
        let iy1 = (y_max / self.tile_m).floor() as i64;
        let tiles = (ix1 - ix0 + 1)
            .max(0)
            .saturating_mul((iy1 - iy0 + 1).max(0));
        if tiles > MAX_TILES {
            return Err(VisionError::param(
                "feature query",
                format!("{tiles} tiles of {} m, more than {MAX_TILES}", self.tile_m),
            ));
        }
        // The tiles in query order first, so that the output is allocated once.
        let mut order = Vec::with_capacity(tiles as usize);
        for ix in ix0..=ix1 {
            for iy in iy0..=iy1 {
                let tile = cache
                    .tiles
                    .remove(&(ix, iy))
                    .unwrap_or_else(|| self.tile_features(dem, ix, iy));
                order.push(((ix, iy), tile));
            }
        }
        let mut out = Vec::with_capacity(order.iter().map(|(_, t)| t.len()).sum());
        for (_, tile) in &order {
            out.extend(tile.iter().filter(|f| {
                let p = f.position;
                p.x >= x_min && p.x <= x_max && p.y >= y_min && p.y <= y_max
            }));
        }
        cache.tiles = order.into_iter().collect();
        Ok(out)
    }
}

/// The tiles of a [`FeatureField`]'s last query (see
/// [`FeatureField::features_in_cached`]).
#[derive(Debug, Clone, Default)]
pub struct TileCache {
    tiles: std::collections::HashMap<(i64, i64), Vec<Feature>>,
}

/// A DEM with a feature field on it: what the simulated camera looks at.
#[derive(Debug)]
pub struct World<'a> {
    pub dem: &'a Dem,
    pub features: FeatureField,
    z_min: f64,
    z_max: f64,
    extent: (f64, f64, f64, f64),
    /// The tiles of the last [`World::visible`] query (a flight's successive frames
    /// share most of them); a `Mutex` so that a `World` stays shareable between threads.
    tiles: std::sync::Mutex<TileCache>,
}

/// What a camera pair sees: the common features and their (noisy) pixels.
#[derive(Debug, Clone, Default)]
pub struct ObservedPair {
    /// Feature identities, one per correspondence.
    pub ids: Vec<FeatureId>,
    /// True map positions of the features (m).
    pub points: Vec<Vector3<f64>>,
    /// Pixels in frame 0 (with noise).
    pub p0: Vec<Vector2<f64>>,
    /// Pixels in frame 1 (with noise).
    pub p1: Vec<Vector2<f64>>,
}

impl Clone for World<'_> {
    /// A copy with an empty tile cache (the cache only saves work).
    fn clone(&self) -> Self {
        World {
            dem: self.dem,
            features: self.features,
            z_min: self.z_min,
            z_max: self.z_max,
            extent: self.extent,
            tiles: Default::default(),
        }
    }
}

impl<'a> World<'a> {
    /// A world over `dem`; errors when the DEM has no finite height.
    pub fn new(dem: &'a Dem, features: FeatureField) -> VResult<World<'a>> {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &h in dem.heights() {
            if h.is_finite() {
                lo = lo.min(h as f64);
                hi = hi.max(h as f64);
            }
        }
        if !(lo.is_finite() && hi.is_finite()) {
            return Err(VisionError::param("DEM", "no finite heights"));
        }
        Ok(World {
            dem,
            features,
            z_min: lo,
            z_max: hi,
            extent: dem.map_extent(),
            tiles: Default::default(),
        })
    }

    /// A map rectangle `(x_min, x_max, y_min, y_max)` that contains every ground point
    /// the camera can see: the image border rays intersected with horizontal planes at
    /// the DEM's lowest and highest heights, clipped to the DEM. Errors when a border ray
    /// does not point downwards or the camera is not above the lowest terrain.
    pub fn footprint(
        &self,
        camera: &PinholeCamera,
        pose: &CameraPose,
    ) -> VResult<(f64, f64, f64, f64)> {
        let c = pose.position;
        if !(c.z > self.z_min) {
            return Err(VisionError::param(
                "camera height",
                format!(
                    "{} m is not above the lowest terrain ({} m)",
                    c.z, self.z_min
                ),
            ));
        }
        let z_hi = self.z_max.min(c.z - 1e-3 * (c.z - self.z_min));
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        let (w, h) = (camera.width_px, camera.height_px);
        let mut border = Vec::with_capacity(16);
        for k in 0..4 {
            let f = k as f64 / 4.0;
            border.push(Vector2::new(f * w, 0.0));
            border.push(Vector2::new(w, f * h));
            border.push(Vector2::new(w - f * w, h));
            border.push(Vector2::new(0.0, h - f * h));
        }
        for p in &border {
            let ray = pose.dir_to_map(&camera.back_project(p));
            if !(ray.z < -1e-9) {
                return Err(VisionError::param(
                    "camera attitude",
                    "an image border ray does not point at the ground",
                ));
            }
            for zp in [self.z_min, z_hi] {
                let s = (zp - c.z) / ray.z;
                let g = c + s * ray;
                x0 = x0.min(g.x);
                x1 = x1.max(g.x);
                y0 = y0.min(g.y);
                y1 = y1.max(g.y);
            }
        }
        let (ex0, ex1, ey0, ey1) = self.extent;
        Ok((x0.max(ex0), x1.min(ex1), y0.max(ey0), y1.min(ey1)))
    }

    /// The features a camera sees, with their noise-free pixels.
    pub fn visible(
        &self,
        camera: &PinholeCamera,
        pose: &CameraPose,
    ) -> VResult<Vec<(Feature, Vector2<f64>)>> {
        let (x0, x1, y0, y1) = self.footprint(camera, pose)?;
        if !(x0 <= x1 && y0 <= y1) {
            return Ok(Vec::new());
        }
        let feats = {
            // A poisoned lock only means another thread panicked mid-query; the cache
            // is then merely incomplete, never wrong (tiles are deterministic).
            let mut cache = self.tiles.lock().unwrap_or_else(|e| e.into_inner());
            self.features
                .features_in_cached(self.dem, [x0, x1, y0, y1], &mut cache)?
        };
        let proj = camera.projector();
        let mut out = Vec::with_capacity(feats.len());
        for f in feats {
            if let Some(p) = proj.project(&pose.to_camera(&f.position)) {
                if camera.in_image(&p) {
                    out.push((f, p));
                }
            }
        }
        Ok(out)
    }

    /// The features seen by both poses, their pixels with independent Gaussian noise of
    /// `sigma_px` (px, ≥ 0) per coordinate drawn from `rng` (frame 0's u, v, then frame
    /// 1's u, v, point by point). A point counts as seen when its noise-free pixel is
    /// inside the image in both frames.
    pub fn observe_pair<R: rand::Rng + ?Sized>(
        &self,
        camera: &PinholeCamera,
        pose0: &CameraPose,
        pose1: &CameraPose,
        sigma_px: f64,
        rng: &mut R,
    ) -> VResult<ObservedPair> {
        if !(sigma_px.is_finite() && sigma_px >= 0.0) {
            return Err(VisionError::param(
                "pixel noise",
                format!("σ = {sigma_px} px: must be finite and ≥ 0"),
            ));
        }
        let mut out = ObservedPair::default();
        let proj = camera.projector();
        let seen = self.visible(camera, pose0)?;
        out.ids.reserve(seen.len());
        out.points.reserve(seen.len());
        out.p0.reserve(seen.len());
        out.p1.reserve(seen.len());
        for (f, p0) in seen {
            let Some(p1) = proj.project(&pose1.to_camera(&f.position)) else {
                continue;
            };
            if !camera.in_image(&p1) {
                continue;
            }
            let (mut q0, mut q1) = (p0, p1);
            if sigma_px > 0.0 {
                let mut n = || -> f64 { StandardNormal.sample(rng) };
                q0 += Vector2::new(n(), n()) * sigma_px;
                q1 += Vector2::new(n(), n()) * sigma_px;
            }
            out.ids.push(f.id);
            out.points.push(f.position);
            out.p0.push(q0);
            out.p1.push(q1);
        }
        Ok(out)
    }
}
