//! Synthetic fractal terrain. (Being written.)
use crate::error::{Error, Result};
use crate::terrain::Dem;

/// Terrain roughness presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// Gentle terrain.
    Smooth,
    /// Mountainous terrain.
    Rough,
}

/// Generates terrain `width_m` × `height_m` with posts every `cell_m` metres.
pub fn generate(
    _preset: Preset,
    _width_m: f64,
    _height_m: f64,
    _cell_m: f64,
    _seed: u64,
) -> Result<Dem> {
    Err(Error::invalid("terrain generator", "not written yet"))
}
