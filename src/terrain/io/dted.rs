//! DTED level 0/1/2 reader. (Being written.)
use crate::error::{Error, Result};
use crate::terrain::Dem;
use std::path::Path;

/// Reads a DTED file.
pub fn read(path: &Path) -> Result<Dem> {
    Err(Error::invalid(
        "format",
        format!("{}: DTED reader not written yet", path.display()),
    ))
}
