//! The image structure a DEM needs, checked before any pixel is decoded: one band of
//! grey values, and every announced strip or tile inside the file.

use super::{
    at_tag, tag_name, tiff_error, Dec, BLACK_IS_ZERO, SAMPLE_BITS, TAG_PHOTOMETRIC,
    TAG_SAMPLES_PER_PIXEL, TAG_STRIP_BYTE_COUNTS, TAG_STRIP_OFFSETS, TAG_TILE_BYTE_COUNTS,
    TAG_TILE_OFFSETS,
};
use crate::error::{Error, FormatKind, Location, Result};
use std::path::Path;
use tiff::tags::Tag;
use tiff::ColorType;

/// A single band of plain grey values (BlackIsZero) of a width in [`SAMPLE_BITS`].
pub(super) fn check_single_band(path: &Path, dec: &mut Dec) -> Result<()> {
    let samples: u16 = dec
        .find_tag_unsigned(Tag::SamplesPerPixel)
        .map_err(|e| tiff_error(path, "SamplesPerPixel", e))?
        .unwrap_or(1);
    if samples != 1 {
        return Err(Error::format(
            path,
            at_tag(TAG_SAMPLES_PER_PIXEL),
            FormatKind::Unsupported,
            format!(
                "{samples} samples per pixel: only single-band elevation rasters are supported"
            ),
        ));
    }
    let photometric: Option<u16> = dec
        .find_tag_unsigned(Tag::PhotometricInterpretation)
        .map_err(|e| tiff_error(path, "PhotometricInterpretation", e))?;
    if let Some(p) = photometric.filter(|&p| p != BLACK_IS_ZERO) {
        return Err(Error::format(
            path,
            at_tag(TAG_PHOTOMETRIC),
            FormatKind::Unsupported,
            format!(
                "photometric interpretation {p}: an elevation raster must be BlackIsZero ({BLACK_IS_ZERO})"
            ),
        ));
    }
    let color = dec
        .colortype()
        .map_err(|e| tiff_error(path, "colour type", e))?;
    match color {
        ColorType::Gray(bits) if SAMPLE_BITS.contains(&bits) => Ok(()),
        other => Err(Error::format(
            path,
            Location::Whole,
            FormatKind::Unsupported,
            format!(
                "pixel layout {other:?}: only single-band 8/16/32/64-bit samples are supported"
            ),
        )),
    }
}

/// Truncation: every announced strip or tile must lie inside the file's `file_len` bytes.
pub(super) fn check_extents(path: &Path, dec: &mut Dec, file_len: u64) -> Result<()> {
    let chunks = [
        (TAG_STRIP_OFFSETS, TAG_STRIP_BYTE_COUNTS, "strip"),
        (TAG_TILE_OFFSETS, TAG_TILE_BYTE_COUNTS, "tile"),
    ];
    for (off_tag, cnt_tag, what) in chunks {
        let mut tag = |code: u16| {
            dec.find_tag_unsigned_vec::<u64>(Tag::from_u16_exhaustive(code))
                .map_err(|e| tiff_error(path, &tag_name(code), e))
        };
        let offsets = tag(off_tag)?;
        let counts = tag(cnt_tag)?;
        let (Some(offsets), Some(counts)) = (offsets, counts) else {
            continue;
        };
        for (k, (&o, &n)) in offsets.iter().zip(&counts).enumerate() {
            if o.checked_add(n).is_none_or(|end| end > file_len) {
                return Err(Error::format(
                    path,
                    Location::Byte(o),
                    FormatKind::Truncated,
                    format!(
                        "{what} {k} announces bytes {o}..{} but the file has {file_len} bytes",
                        o.saturating_add(n)
                    ),
                ));
            }
        }
    }
    Ok(())
}
