//! SRTM HGT reader: headerless big-endian int16 tiles, sized by the file length and
//! georeferenced by the file name.
//!
//! - **No header:** big-endian two's-complement int16 heights in metres, row-major,
//!   row 0 the northern edge. The grid size comes from the file length: 1201 × 1201
//!   (3″, 2,884,802 bytes), 3601 × 3601 (1″, 25,934,402 bytes) or 3601 rows × 1801
//!   columns (1″ × 2″, 12,970,802 bytes, as GDAL accepts). Any other length is a
//!   [`FormatKind::WrongSize`] error listing the sizes allowed.
//! - **Georeference from the file name only:** its first 7 characters are
//!   `[NS]yy[EW]xxx` (case-insensitive), the south-west corner in whole degrees;
//!   anything may follow (`N47E009.hgt`, `N47E009.SRTMGL3.hgt`). A name that does not
//!   parse is a [`FormatKind::Header`] error.
//! - Posts are points: [`Crs::Geographic`], `x0 = lon0`, `y0 = lat0 + 1`,
//!   `dx = 1/(cols − 1)`, `dy = 1/(rows − 1)` degrees; the edge posts duplicate the
//!   neighbouring tiles'.
//! - Void −32768 becomes NaN. [`Dem::format`] is `"SRTM HGT"`, the vertical datum
//!   `"EGM96"`.
use crate::error::{Error, FormatKind, Location, Result};
use crate::terrain::{Crs, Dem};
use std::path::Path;

/// The void value.
const VOID: i16 = -32768;

/// Bytes per post: a big-endian int16.
const POST_BYTES: usize = std::mem::size_of::<i16>();

/// The (rows, cols) layouts accepted, by file length.
const LAYOUTS: [(usize, usize); 3] = [(1201, 1201), (3601, 3601), (3601, 1801)];

/// Extent of a tile north and east of its south-west corner, degrees.
const TILE_DEG: f64 = 1.0;

/// Length of the name's `[NS]yy[EW]xxx` prefix.
const NAME_PREFIX_LEN: usize = 7;
/// Valid south-west corners, whole degrees: a tile spans one degree north and east of
/// its corner, so the corner is at most 89° N and 179° E.
const LAT_RANGE: std::ops::RangeInclusive<i32> = -90..=89;
const LON_RANGE: std::ops::RangeInclusive<i32> = -180..=179;

/// Reads an SRTM HGT file.
pub fn read(path: &Path) -> Result<Dem> {
    let bytes = crate::fsio::read_bytes(path)?;
    parse(&bytes, path)
}

/// Parses HGT bytes; the south-west corner comes from `path`'s file name.
pub fn parse(bytes: &[u8], path: &Path) -> Result<Dem> {
    let (lat0, lon0) = corner_from_name(path)?;
    let Some(&(rows, cols)) = LAYOUTS
        .iter()
        .find(|(r, c)| POST_BYTES * r * c == bytes.len())
    else {
        let allowed: Vec<String> = LAYOUTS
            .iter()
            .map(|(r, c)| format!("{} ({r} rows × {c} columns)", POST_BYTES * r * c))
            .collect();
        return Err(Error::format(
            path,
            Location::Whole,
            FormatKind::WrongSize,
            format!(
                "file is {} bytes; an HGT file holds big-endian int16 posts, {} bytes",
                bytes.len(),
                allowed.join(" or ")
            ),
        ));
    };
    let heights: Vec<f32> = bytes
        .chunks_exact(POST_BYTES)
        .map(|b| match i16::from_be_bytes([b[0], b[1]]) {
            VOID => f32::NAN,
            v => v as f32,
        })
        .collect();
    let dx = TILE_DEG / (cols - 1) as f64;
    let dy = TILE_DEG / (rows - 1) as f64;
    let mut dem = Dem::new(
        rows,
        cols,
        heights,
        Crs::Geographic,
        lon0 as f64,
        lat0 as f64 + TILE_DEG,
        dx,
        dy,
    )
    .map_err(|e| Error::format(path, Location::Whole, FormatKind::BadValue, e.to_string()))?;
    dem.format = "SRTM HGT".into();
    dem.vertical_datum = "EGM96".into();
    Ok(dem)
}

/// The south-west corner (lat0, lon0) in whole degrees from a `[NS]yy[EW]xxx…` name.
pub fn corner_from_name(path: &Path) -> Result<(i32, i32)> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let bad = |why: &str| {
        Error::format(
            path,
            Location::Whole,
            FormatKind::Header,
            format!(
                "file name `{name}` {why}: an HGT file's name must start with the south-west corner as [NS]yy[EW]xxx, e.g. N47E009.hgt"
            ),
        )
    };
    let b = name.as_bytes();
    if b.len() < NAME_PREFIX_LEN {
        return Err(bad("is too short"));
    }
    let digits = |s: &[u8]| -> Option<i32> {
        s.iter()
            .all(u8::is_ascii_digit)
            .then(|| s.iter().fold(0i32, |v, &d| v * 10 + (d - b'0') as i32))
    };
    let lat_sign = match b[0].to_ascii_uppercase() {
        b'N' => 1,
        b'S' => -1,
        _ => return Err(bad("does not start with N or S")),
    };
    let lon_sign = match b[3].to_ascii_uppercase() {
        b'E' => 1,
        b'W' => -1,
        _ => return Err(bad("has no E or W at its 4th character")),
    };
    let lat = digits(&b[1..3]).ok_or_else(|| bad("has no 2-digit latitude"))? * lat_sign;
    let lon = digits(&b[4..7]).ok_or_else(|| bad("has no 3-digit longitude"))? * lon_sign;
    if !LAT_RANGE.contains(&lat) || !LON_RANGE.contains(&lon) {
        let range = |r: &std::ops::RangeInclusive<i32>| {
            format!("{}..{}", minus_sign(*r.start()), minus_sign(*r.end()))
        };
        return Err(Error::format(
            path,
            Location::Whole,
            FormatKind::BadValue,
            format!(
                "file name `{name}`: corner {lat}° {lon}° out of range (latitude {}, longitude {})",
                range(&LAT_RANGE),
                range(&LON_RANGE)
            ),
        ));
    }
    Ok((lat, lon))
}

/// An integer written with a true minus sign (−), as in the messages' ranges.
fn minus_sign(v: i32) -> String {
    if v < 0 {
        format!("−{}", v.unsigned_abs())
    } else {
        v.to_string()
    }
}
