//! The file name of one VO pair's debug image (`vtrn vo --debug`; the image itself,
//! frame 0 with the inlier tracks and a legend, is [`crate::report::vo_debug`]'s).

use super::vo_csv::VoRow;
use std::path::Path;

/// The debug image's name of pair `k` (`row`): `kkkk_<frame0 stem>_<frame1 stem>.png`.
pub fn debug_png_name(k: usize, row: &VoRow) -> String {
    let stem = |n: &str| {
        Path::new(n)
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned()
    };
    format!("{:04}_{}_{}.png", k, stem(&row.frame0), stem(&row.frame1))
}
