//! DEM readers and writers.
//!
//! [`open`] picks the reader from the file's extension (and, for `.tif`, its magic
//! bytes): `.hgt` (SRTM HGT), `.dt0/.dt1/.dt2` (DTED), `.tif/.tiff` (GeoTIFF),
//! `.asc` (Esri ASCII grid). [`save`] writes `.asc` or `.tif`. Every reader returns a
//! typed [`Error::Format`] naming the file, the byte offset or line, and what was
//! expected; none panics on malformed input. Writers write to a temporary file beside
//! the target and rename it, so a failed write never leaves a half-written file.

pub mod asc;
pub mod dted;
pub mod geotiff;
pub mod hgt;

use crate::error::{Error, FormatKind, Location, Result};
use crate::fsio::lowercase_extension;
use crate::terrain::Dem;
use std::path::Path;

/// Reads a DEM, choosing the format by extension.
pub fn open(path: impl AsRef<Path>) -> Result<Dem> {
    let path = path.as_ref();
    let ext = lowercase_extension(path);
    match ext.as_str() {
        "hgt" => hgt::read(path),
        "dt0" | "dt1" | "dt2" => dted::read(path),
        "tif" | "tiff" => geotiff::read(path),
        "asc" => asc::read(path),
        _ => Err(Error::format(
            path,
            Location::Whole,
            FormatKind::Unsupported,
            format!(
                "unknown DEM extension `.{ext}`: expected .hgt, .dt0/.dt1/.dt2, .tif/.tiff or .asc"
            ),
        )),
    }
}

/// Writes a DEM as `.asc` or `.tif`/`.tiff` (float32 GeoTIFF), chosen by extension.
pub fn save(dem: &Dem, path: impl AsRef<Path>) -> Result<()> {
    let path = path.as_ref();
    let ext = lowercase_extension(path);
    match ext.as_str() {
        "asc" => asc::write(dem, path),
        "tif" | "tiff" => geotiff::write(dem, path),
        _ => Err(Error::invalid(
            "output file",
            format!("{}: expected a .asc or .tif extension", path.display()),
        )),
    }
}
