//! The writer: a float32, single-band, Deflate-compressed, stripped GeoTIFF (see the
//! [module documentation](super)).

use super::{
    is_epsg_code, write_atomic, IN_DIRECTORY, KEY_DIRECTORY_VERSION, KEY_GEOGRAPHIC_TYPE,
    KEY_GT_CITATION, KEY_MODEL_TYPE, KEY_PROJECTED_CS, KEY_PROJ_LINEAR_UNITS, KEY_RASTER_TYPE,
    KEY_REVISION, KEY_VERTICAL_CITATION, KEY_VERTICAL_CS, MODEL_GEOGRAPHIC, MODEL_PROJECTED,
    RASTER_PIXEL_IS_AREA, TAG_GDAL_NODATA, TAG_GEOKEYS, TAG_GEO_ASCII, TAG_PIXEL_SCALE,
    TAG_TIEPOINT, USER_DEFINED, VERTICAL_DATUMS,
};
use crate::error::{Error, Result};
use crate::terrain::{Crs, Dem};
use std::io::Cursor;
use std::path::Path;
use tiff::encoder::{colortype, Compression, DeflateLevel, TiffEncoder};
use tiff::tags::Tag;
use tiff::TiffError;

/// EPSG code of the metre (ProjLinearUnitsGeoKey of a user-defined projected CRS).
const LINEAR_UNIT_METRE: u16 = 9001;
/// EPSG code of WGS84, the geographic CRS written for every geographic DEM.
const WGS84: u16 = 4326;
/// The strip size aimed at, bytes: about 64 KiB, as GDAL likes them.
const STRIP_BYTES: usize = 65536;

/// Writes `dem` as a float32 GeoTIFF (see the module documentation), atomically.
pub fn write(dem: &Dem, path: &Path) -> Result<()> {
    let bytes = encode(dem).map_err(|e| match e {
        EncodeError::Invalid(e) => e,
        EncodeError::Tiff(e) => Error::io(
            path,
            std::io::Error::other(format!("GeoTIFF encoding failed: {e}")),
        ),
    })?;
    write_atomic(path, &bytes)
}

enum EncodeError {
    Invalid(Error),
    Tiff(TiffError),
}

impl From<TiffError> for EncodeError {
    fn from(e: TiffError) -> Self {
        EncodeError::Tiff(e)
    }
}

/// ASCII-only text without `|` (the GeoAsciiParams separator) or controls.
fn ascii_sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii() && !c.is_ascii_control() && c != '|' {
                c
            } else {
                '?'
            }
        })
        .collect()
}

/// The VerticalCSType code for a vertical datum name; None for none or "unknown".
pub(super) fn vertical_datum_code(name: &str) -> Option<u16> {
    match name.trim() {
        "" => None,
        n if n.eq_ignore_ascii_case("unknown") => None,
        n => match VERTICAL_DATUMS
            .iter()
            .find(|(_, known)| n.eq_ignore_ascii_case(known))
        {
            Some(&(code, _)) => Some(code),
            None => match n
                .strip_prefix("EPSG:")
                .and_then(|c| c.trim().parse::<u16>().ok())
            {
                Some(c) if is_epsg_code(c) => Some(c),
                _ => Some(USER_DEFINED),
            },
        },
    }
}

/// A key entry holding one SHORT value in the directory itself.
fn short(key: u16, value: u16) -> [u16; 4] {
    [key, IN_DIRECTORY, 1, value]
}

/// The GeoKeyDirectory and GeoAsciiParams for a DEM.
fn geokeys_for(dem: &Dem) -> (Vec<u16>, String) {
    let mut keys: Vec<[u16; 4]> = Vec::new();
    let mut ascii = String::new();
    let mut push_ascii = |keys: &mut Vec<[u16; 4]>, key: u16, text: &str| {
        let text = format!("{}|", ascii_sanitize(text));
        keys.push([key, TAG_GEO_ASCII, text.len() as u16, ascii.len() as u16]);
        ascii.push_str(&text);
    };
    match dem.crs() {
        Crs::Geographic => {
            keys.push(short(KEY_MODEL_TYPE, MODEL_GEOGRAPHIC));
            keys.push(short(KEY_RASTER_TYPE, RASTER_PIXEL_IS_AREA));
            keys.push(short(KEY_GEOGRAPHIC_TYPE, WGS84));
        }
        Crs::Projected { epsg, description } => {
            keys.push(short(KEY_MODEL_TYPE, MODEL_PROJECTED));
            keys.push(short(KEY_RASTER_TYPE, RASTER_PIXEL_IS_AREA));
            if !description.trim().is_empty() {
                push_ascii(&mut keys, KEY_GT_CITATION, description.trim());
            }
            let code = epsg
                .and_then(|c| u16::try_from(c).ok())
                .filter(|&c| is_epsg_code(c));
            keys.push(short(KEY_PROJECTED_CS, code.unwrap_or(USER_DEFINED)));
            // Always stated: the coordinates are metres even where the EPSG CRS's own
            // unit is the foot (the reader converted them).
            keys.push(short(KEY_PROJ_LINEAR_UNITS, LINEAR_UNIT_METRE));
        }
    }
    match vertical_datum_code(&dem.vertical_datum) {
        None => {}
        Some(USER_DEFINED) => {
            keys.push(short(KEY_VERTICAL_CS, USER_DEFINED));
            push_ascii(&mut keys, KEY_VERTICAL_CITATION, dem.vertical_datum.trim());
        }
        Some(code) => keys.push(short(KEY_VERTICAL_CS, code)),
    }
    keys.sort_by_key(|k| k[0]);
    let [revision, minor] = KEY_REVISION;
    let mut dir = vec![KEY_DIRECTORY_VERSION, revision, minor, keys.len() as u16];
    dir.extend(keys.iter().flatten());
    (dir, ascii)
}

/// Encodes `dem` as a float32 GeoTIFF in memory.
fn encode(dem: &Dem) -> std::result::Result<Vec<u8>, EncodeError> {
    let too_big = || {
        EncodeError::Invalid(Error::invalid(
            "GeoTIFF output",
            format!(
                "{}×{} posts exceed the TIFF size limits",
                dem.rows(),
                dem.cols()
            ),
        ))
    };
    let width = u32::try_from(dem.cols()).map_err(|_| too_big())?;
    let height = u32::try_from(dem.rows()).map_err(|_| too_big())?;
    if (dem.rows() * dem.cols()).saturating_mul(std::mem::size_of::<f32>()) >= u32::MAX as usize {
        return Err(too_big());
    }
    let (x0, y0, dx, dy) = dem.native_geometry();
    let (dir, ascii) = geokeys_for(dem);
    let heights: Vec<f32> = dem
        .heights()
        .iter()
        .map(|&h| if h.is_nan() { f32::NAN } else { h })
        .collect();

    let mut cursor = Cursor::new(Vec::new());
    {
        let mut enc = TiffEncoder::new(&mut cursor)?
            .with_compression(Compression::Deflate(DeflateLevel::Balanced));
        let mut image = enc.new_image::<colortype::Gray32Float>(width, height)?;
        let row_bytes = std::mem::size_of::<f32>() * dem.cols();
        let rows_per_strip = (STRIP_BYTES / row_bytes).clamp(1, dem.rows()) as u32;
        image.rows_per_strip(rows_per_strip)?;
        let d = image.encoder();
        d.write_tag(Tag::Software, "vtrn")?;
        d.write_tag(
            Tag::from_u16_exhaustive(TAG_PIXEL_SCALE),
            &[dx, dy, 0.0][..],
        )?;
        // PixelIsArea: the tiepoint is the corner of pixel (0, 0), half a cell out.
        d.write_tag(
            Tag::from_u16_exhaustive(TAG_TIEPOINT),
            &[0.0, 0.0, 0.0, x0 - 0.5 * dx, y0 + 0.5 * dy, 0.0][..],
        )?;
        d.write_tag(Tag::from_u16_exhaustive(TAG_GEOKEYS), &dir[..])?;
        if !ascii.is_empty() {
            d.write_tag(Tag::from_u16_exhaustive(TAG_GEO_ASCII), ascii.as_str())?;
        }
        d.write_tag(Tag::from_u16_exhaustive(TAG_GDAL_NODATA), "nan")?;
        image.write_data(&heights)?;
    }
    Ok(cursor.into_inner())
}
