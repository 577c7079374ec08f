//! SRTM HGT reader. (Being written.)
use crate::error::{Error, Result};
use crate::terrain::Dem;
use std::path::Path;

/// Reads an SRTM HGT file.
pub fn read(path: &Path) -> Result<Dem> {
    Err(Error::invalid(
        "format",
        format!("{}: HGT reader not written yet", path.display()),
    ))
}
