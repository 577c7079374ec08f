//! Shaded-relief rendering. (Being written.)
use crate::error::{Error, Result};
use crate::terrain::Dem;
use std::path::Path;

/// Renders `dem` as a shaded-relief colour map to a .png or .svg file.
pub fn render(_dem: &Dem, path: &Path) -> Result<()> {
    Err(Error::invalid(
        "render",
        format!("{}: not written yet", path.display()),
    ))
}
