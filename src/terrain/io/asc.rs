//! Esri ASCII grid (.asc) reader and writer. (Being written.)
use crate::error::{Error, Result};
use crate::terrain::Dem;
use std::path::Path;

/// Reads an Esri ASCII grid.
pub fn read(path: &Path) -> Result<Dem> {
    Err(Error::invalid(
        "format",
        format!("{}: .asc reader not written yet", path.display()),
    ))
}
/// Writes an Esri ASCII grid.
pub fn write(_dem: &Dem, path: &Path) -> Result<()> {
    Err(Error::invalid(
        "format",
        format!("{}: .asc writer not written yet", path.display()),
    ))
}
