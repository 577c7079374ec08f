//! GeoTIFF elevation reader and writer. (Being written.)
use crate::error::{Error, Result};
use crate::terrain::Dem;
use std::path::Path;

/// Reads a GeoTIFF DEM.
pub fn read(path: &Path) -> Result<Dem> {
    Err(Error::invalid(
        "format",
        format!("{}: GeoTIFF reader not written yet", path.display()),
    ))
}
/// Writes a float32 GeoTIFF.
pub fn write(_dem: &Dem, path: &Path) -> Result<()> {
    Err(Error::invalid(
        "format",
        format!("{}: GeoTIFF writer not written yet", path.display()),
    ))
}
