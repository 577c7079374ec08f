//! The pixels: GDAL_NODATA, the samples decoded (per strip or tile, by the `tiff` crate)
//! and converted to f32 heights with voids as NaN.

use super::{at_tag, find_tag, tiff_error, Dec, TAG_GDAL_METADATA, TAG_GDAL_NODATA};
use crate::error::{Error, FormatKind, Location, Result};
use std::path::Path;
use tiff::decoder::DecodingResult;

/// The GDAL_NODATA value: ASCII, surrounding whitespace and NULs ignored; None when the
/// tag is absent or blank.
pub(super) fn nodata(path: &Path, dec: &mut Dec) -> Result<Option<f64>> {
    let bad = |kind: FormatKind, detail: String| {
        Error::format(path, at_tag(TAG_GDAL_NODATA), kind, detail)
    };
    let value = find_tag(path, dec, TAG_GDAL_NODATA, |e| {
        bad(FormatKind::BadValue, format!("unreadable: {e}"))
    })?;
    let Some(v) = value else {
        return Ok(None);
    };
    let s = v
        .into_string()
        .map_err(|e| bad(FormatKind::BadValue, format!("expected ASCII: {e}")))?;
    let t = s.trim_matches(|c: char| c.is_whitespace() || c == '\0');
    if t.is_empty() {
        return Ok(None);
    }
    t.parse::<f64>()
        .map(Some)
        .map_err(|_| bad(FormatKind::NotNumeric, format!("`{t}` is not a number")))
}

/// GDAL's band scale and offset (`raw · scale + offset` is the height), from the
/// GDAL_METADATA XML (`<Item name="SCALE" sample="0" role="scale">`, `role="offset"`)
/// of band 0; (1, 0) when the tag or the items are absent. Malformed XML, or a scale
/// or offset that is not a finite number (a zero scale included), is refused: ignoring
/// them would give heights off by the factor.
pub(super) fn scale_offset(path: &Path, dec: &mut Dec) -> Result<(f64, f64)> {
    let bad = |kind: FormatKind, detail: String| {
        Error::format(path, at_tag(TAG_GDAL_METADATA), kind, detail)
    };
    let Some(v) = find_tag(path, dec, TAG_GDAL_METADATA, |e| {
        bad(FormatKind::BadValue, format!("unreadable: {e}"))
    })?
    else {
        return Ok((1.0, 0.0));
    };
    let xml = v
        .into_string()
        .map_err(|e| bad(FormatKind::BadValue, format!("expected ASCII: {e}")))?;
    let xml = xml.trim_matches(|c: char| c.is_whitespace() || c == '\0');
    let doc = roxmltree::Document::parse(xml)
        .map_err(|e| bad(FormatKind::BadValue, format!("malformed XML: {e}")))?;
    let (mut scale, mut offset) = (1.0, 0.0);
    for item in doc.descendants().filter(|n| n.has_tag_name("Item")) {
        let Some(role) = item.attribute("role") else {
            continue;
        };
        if item.attribute("sample").is_some_and(|s| s.trim() != "0") {
            continue;
        }
        let slot = match role {
            "scale" => &mut scale,
            "offset" => &mut offset,
            _ => continue,
        };
        let text = item.text().unwrap_or("").trim();
        let value = text.parse::<f64>().map_err(|_| {
            bad(
                FormatKind::NotNumeric,
                format!("band {role} `{text}` is not a number"),
            )
        })?;
        if !value.is_finite() || (role == "scale" && value == 0.0) {
            return Err(bad(
                FormatKind::BadValue,
                format!(
                    "band {role} {value}: must be finite{}",
                    if role == "scale" { " and non-zero" } else { "" }
                ),
            ));
        }
        *slot = value;
    }
    Ok((scale, offset))
}

/// The `rows × cols` heights, row-major: samples equal to `nodata` (compared in the
/// sample type) and NaN samples are voids; an infinite sample is an error.
pub(super) fn heights(
    path: &Path,
    dec: &mut Dec,
    nodata: Option<f64>,
    rows: usize,
    cols: usize,
) -> Result<Vec<f32>> {
    let data = dec
        .read_image()
        .map_err(|e| tiff_error(path, "image data", e))?;
    let heights = to_heights(path, data, nodata)?;
    if heights.len() != rows * cols {
        return Err(Error::format(
            path,
            Location::Whole,
            FormatKind::BadValue,
            format!(
                "decoded {} samples for a {cols}×{rows} image",
                heights.len()
            ),
        ));
    }
    if let Some(k) = heights.iter().position(|h| h.is_infinite()) {
        return Err(Error::format(
            path,
            Location::Whole,
            FormatKind::BadValue,
            format!(
                "pixel (row {}, column {}) is {} (not a height, and not the nodata value)",
                k / cols,
                k % cols,
                heights[k]
            ),
        ));
    }
    Ok(heights)
}

/// Decoded samples → f32 heights, voids NaN. The nodata value is compared exactly for
/// integers and f64, and cast to f32 for f32 samples.
fn to_heights(path: &Path, data: DecodingResult, nodata: Option<f64>) -> Result<Vec<f32>> {
    let int_void = |v: f64| nodata.is_some_and(|nd| v == nd);
    Ok(match data {
        DecodingResult::I8(v) => ints(v, int_void),
        DecodingResult::U8(v) => ints(v, int_void),
        DecodingResult::I16(v) => ints(v, int_void),
        DecodingResult::U16(v) => ints(v, int_void),
        DecodingResult::I32(v) => ints(v, int_void),
        DecodingResult::U32(v) => ints(v, int_void),
        DecodingResult::F32(v) => {
            let nd = nodata.map(|n| n as f32);
            v.into_iter()
                .map(|h| if h.is_nan() || Some(h) == nd { f32::NAN } else { h })
                .collect()
        }
        DecodingResult::F64(v) => v
            .into_iter()
            .map(|h| {
                if h.is_nan() || Some(h) == nodata {
                    f32::NAN
                } else {
                    h as f32
                }
            })
            .collect(),
        other => {
            return Err(Error::format(
                path,
                Location::Whole,
                FormatKind::Unsupported,
                format!(
                    "sample type {}: supported are int8/uint8/int16/uint16/int32/uint32/float32/float64",
                    match other {
                        DecodingResult::I64(_) => "int64",
                        DecodingResult::U64(_) => "uint64",
                        DecodingResult::F16(_) => "float16",
                        _ => "other",
                    }
                ),
            ))
        }
    })
}

/// Integer samples → f32 heights, voids where `is_void(sample as f64)`.
fn ints<T: Copy + Into<f64>>(v: Vec<T>, is_void: impl Fn(f64) -> bool) -> Vec<f32> {
    v.into_iter()
        .map(|s| {
            let h: f64 = s.into();
            if is_void(h) {
                f32::NAN
            } else {
                h as f32
            }
        })
        .collect()
}
