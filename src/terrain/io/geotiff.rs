//! GeoTIFF elevation reader and writer.
//!
//! # Reading
//!
//! [`read()`] decodes the first image of a TIFF through the `tiff` crate (strips or
//! tiles; uncompressed, Deflate, LZW or PackBits; horizontal predictor) and accepts a
//! **single band** of int8/uint8/int16/uint16/int32/uint32/float32/float64 samples.
//! The georeference comes from the GeoTIFF tags:
//!
//! - ModelPixelScale (33550) and the first ModelTiepoint (33922), or else a
//!   ModelTransformation (34264; also the obsolete Intergraph matrix, 33920) without
//!   rotation or flip;
//! - the GeoKeyDirectory (34735): GTModelType (1024: 1 projected → [`Crs::Projected`],
//!   2 geographic → [`Crs::Geographic`]), GTRasterType (1025: 1 PixelIsArea, the
//!   default, or 2 PixelIsPoint), ProjectedCSType (3072: the EPSG code, 32767 =
//!   user-defined → `epsg: None`), VerticalCSType (4096: the vertical datum);
//! - GeoAsciiParams (34737): the citations (GTCitation 1026, PCSCitation 3073,
//!   GeogCitation 2049, or the whole block when no key points into it) become the
//!   projected CRS's description, `|` separators turned into `; `;
//! - GDAL_NODATA (42113, ASCII; surrounding whitespace and NULs ignored): samples equal
//!   to it (compared in the sample type: the nodata value cast to float32 for float32
//!   samples, exactly for integers) become voids (NaN), and NaN float samples are voids
//!   whatever the tag says.
//!
//! With PixelIsArea the tiepoint names the *corner* of pixel (0, 0), so the first post
//! centre is half a pixel in: `x0 = x_tie + ½·sx`, `y0 = y_tie − ½·sy`; with
//! PixelIsPoint the tiepoint is the centre. Downstream code only sees post centres
//! (see [`crate::terrain`]).
//!
//! Every failure is an [`Error::Format`] naming the file: `Header` (not a TIFF,
//! malformed structure), `Truncated` (the file ends before an announced strip, tile or
//! directory), `Missing` (no georeference tags), `Unsupported` (several bands, an
//! unsupported sample type, rotation, geocentric model), `BadValue` (non-positive
//! pixel scale, inconsistent geokeys, corrupt compressed data), `NotNumeric` (a
//! GDAL_NODATA that is not a number). The decoder runs under `catch_unwind`, so even a
//! panic inside the `tiff` crate on hostile input comes back as a `Header` error (the
//! `tiff` crate 0.10.3 does panic, e.g. on a SampleFormat tag with zero values; this
//! relies on the default `panic = "unwind"`).
//!
//! # Writing
//!
//! [`write()`] produces a float32, single-band, Deflate-compressed, stripped GeoTIFF that
//! GDAL/QGIS open directly: PixelIsArea, ModelPixelScale `(dx, dy, 0)`, ModelTiepoint
//! at the corner (post centre − ½ cell), a GeoKeyDirectory (version 1.1.0) with
//! 1024/1025 and either 2048 = 4326 (geographic), 3072 = the EPSG code (projected), or
//! 3072 = 32767 user-defined with linear unit metre (3076 = 9001) for a projected DEM
//! without an EPSG code. A projected CRS's description is stored as the GTCitation
//! (non-ASCII characters and `|` replaced by `?`), so it round-trips. The vertical
//! datum is stored as VerticalCSType (EGM96 → 5773, EGM2008 → 3855, NAVD88 → 5703,
//! `EPSG:n` → n, any other text except "unknown" as 32767 with a VerticalCitation).
//!
//! **Voids are written as NaN with GDAL_NODATA `nan`** (not −9999): no valid height can
//! collide with the nodata value, and every non-void height round-trips bit-exactly.
//! The file goes through [`write_atomic`], so a failed write leaves no partial file.
//! A geographic DEM's custom local frame ([`Dem::with_frame`]) is not stored: the
//! reader gives the default frame centred on the DEM.

use crate::error::{Error, FormatKind, Location, Result};
use crate::terrain::io::{read_bytes, write_atomic};
use crate::terrain::{Crs, Dem};
use std::io::Cursor;
use std::path::Path;
use tiff::decoder::{Decoder, DecodingResult};
use tiff::encoder::{colortype, Compression, DeflateLevel, TiffEncoder};
use tiff::tags::Tag;
use tiff::{ColorType, TiffError, TiffFormatError};

const TAG_PIXEL_SCALE: u16 = 33550;
const TAG_TIEPOINT: u16 = 33922;
const TAG_TRANSFORMATION: u16 = 34264;
const TAG_INTERGRAPH_MATRIX: u16 = 33920;
const TAG_GEOKEYS: u16 = 34735;
const TAG_GEO_ASCII: u16 = 34737;
const TAG_GDAL_NODATA: u16 = 42113;

const KEY_MODEL_TYPE: u16 = 1024;
const KEY_RASTER_TYPE: u16 = 1025;
const KEY_GT_CITATION: u16 = 1026;
const KEY_GEOGRAPHIC_TYPE: u16 = 2048;
const KEY_GEOG_CITATION: u16 = 2049;
const KEY_PROJECTED_CS: u16 = 3072;
const KEY_PCS_CITATION: u16 = 3073;
const KEY_PROJ_LINEAR_UNITS: u16 = 3076;
const KEY_VERTICAL_CS: u16 = 4096;
const KEY_VERTICAL_CITATION: u16 = 4097;

const USER_DEFINED: u16 = 32767;

/// Human-readable name of a tag for error locations, e.g. `ModelTiepoint (33922)`.
fn tag_name(code: u16) -> String {
    let name = match code {
        TAG_PIXEL_SCALE => "ModelPixelScale",
        TAG_TIEPOINT => "ModelTiepoint",
        TAG_TRANSFORMATION => "ModelTransformation",
        TAG_INTERGRAPH_MATRIX => "IntergraphMatrix",
        TAG_GEOKEYS => "GeoKeyDirectory",
        TAG_GEO_ASCII => "GeoAsciiParams",
        TAG_GDAL_NODATA => "GDAL_NODATA",
        273 => "StripOffsets",
        279 => "StripByteCounts",
        324 => "TileOffsets",
        325 => "TileByteCounts",
        262 => "PhotometricInterpretation",
        277 => "SamplesPerPixel",
        KEY_MODEL_TYPE => "GTModelTypeGeoKey",
        KEY_RASTER_TYPE => "GTRasterTypeGeoKey",
        KEY_GEOGRAPHIC_TYPE => "GeographicTypeGeoKey",
        KEY_PROJECTED_CS => "ProjectedCSTypeGeoKey",
        KEY_VERTICAL_CS => "VerticalCSTypeGeoKey",
        _ => return format!("{:?} ({code})", Tag::from_u16_exhaustive(code)),
    };
    format!("{name} ({code})")
}

fn at_tag(code: u16) -> Location {
    Location::Tag(tag_name(code))
}

/// Reads a GeoTIFF DEM (see the module documentation for what is accepted).
pub fn read(path: &Path) -> Result<Dem> {
    let bytes = read_bytes(path)?;
    decode(path, &bytes)
}

/// Decodes a GeoTIFF held in memory; `path` only names the source in errors.
/// Never panics: a panic inside the TIFF decoder is caught and reported as a
/// `Header` format error.
pub fn decode(path: &Path, bytes: &[u8]) -> Result<Dem> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| decode_inner(path, bytes))) {
        Ok(result) => result,
        Err(payload) => {
            let why = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(Error::format(
                path,
                Location::Whole,
                FormatKind::Header,
                format!("malformed TIFF structure (the decoder gave up: {why})"),
            ))
        }
    }
}

/// Maps a `tiff` crate error to a typed format error. `stage` says what was being read.
fn tiff_error(path: &Path, stage: &str, err: TiffError) -> Error {
    use FormatKind as K;
    let (at, kind) = match &err {
        TiffError::FormatError(f) => match f {
            TiffFormatError::TiffSignatureNotFound | TiffFormatError::TiffSignatureInvalid => {
                (Location::Byte(0), K::Header)
            }
            TiffFormatError::RequiredTagNotFound(tag) => (at_tag(tag.to_u16()), K::Missing),
            TiffFormatError::InvalidTagValueType(tag) => (at_tag(tag.to_u16()), K::BadValue),
            TiffFormatError::InvalidDimensions(..)
            | TiffFormatError::InconsistentSizesEncountered
            | TiffFormatError::UnknownPredictor(_)
            | TiffFormatError::UnknownPlanarConfiguration(_)
            | TiffFormatError::SamplesPerPixelIsZero
            | TiffFormatError::CompressedDataCorrupt(_) => (Location::Whole, K::BadValue),
            _ => (Location::Whole, K::Header),
        },
        TiffError::UnsupportedError(_) | TiffError::UsageError(_) => {
            (Location::Whole, K::Unsupported)
        }
        TiffError::LimitsExceeded => (Location::Whole, K::Unsupported),
        TiffError::IntSizeError => (Location::Whole, K::BadValue),
        TiffError::IoError(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
            (Location::Whole, K::Truncated)
        }
        TiffError::IoError(_) => (Location::Whole, K::Header),
    };
    let detail = match &err {
        TiffError::LimitsExceeded => {
            format!("{stage}: the image exceeds the TIFF decoder's memory limits")
        }
        TiffError::IoError(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
            format!("{stage}: the file ends early ({err})")
        }
        _ => format!("{stage}: {err}"),
    };
    Error::format(path, at, kind, detail)
}

/// Reads an optional tag of doubles.
fn f64_tag<R: std::io::Read + std::io::Seek>(
    path: &Path,
    dec: &mut Decoder<R>,
    code: u16,
) -> Result<Option<Vec<f64>>> {
    let bad = |e: TiffError| {
        Error::format(
            path,
            at_tag(code),
            FormatKind::BadValue,
            format!("expected DOUBLE values: {e}"),
        )
    };
    match dec.find_tag(Tag::from_u16_exhaustive(code)) {
        Ok(None) => Ok(None),
        Ok(Some(v)) => v.into_f64_vec().map(Some).map_err(bad),
        Err(e) => Err(match e {
            TiffError::IoError(_) | TiffError::LimitsExceeded => {
                tiff_error(path, &tag_name(code), e)
            }
            e => bad(e),
        }),
    }
}

/// The parsed GeoKeyDirectory.
struct GeoKeys {
    /// (key, location, count, value/offset)
    entries: Vec<[u16; 4]>,
    ascii: Option<String>,
}

impl GeoKeys {
    fn parse(path: &Path, dir: &[u16], ascii: Option<String>) -> Result<GeoKeys> {
        let bad =
            |detail: String| Error::format(path, at_tag(TAG_GEOKEYS), FormatKind::BadValue, detail);
        if dir.len() < 4 {
            return Err(bad(format!(
                "{} values: shorter than the 4-value header",
                dir.len()
            )));
        }
        if dir[0] != 1 {
            return Err(Error::format(
                path,
                at_tag(TAG_GEOKEYS),
                FormatKind::Unsupported,
                format!("key directory version {} (expected 1)", dir[0]),
            ));
        }
        let n = dir[3] as usize;
        if dir.len() < 4 + 4 * n {
            return Err(bad(format!(
                "announces {n} keys but holds {} values (expected {})",
                dir.len(),
                4 + 4 * n
            )));
        }
        let entries = dir[4..4 + 4 * n]
            .chunks_exact(4)
            .map(|k| [k[0], k[1], k[2], k[3]])
            .collect();
        Ok(GeoKeys { entries, ascii })
    }

    fn entry(&self, key: u16) -> Option<&[u16; 4]> {
        self.entries.iter().find(|e| e[0] == key)
    }

    /// A SHORT key stored in the directory itself.
    fn short(&self, path: &Path, key: u16) -> Result<Option<u16>> {
        match self.entry(key) {
            None => Ok(None),
            Some(&[_, 0, _, v]) => Ok(Some(v)),
            Some(&[_, loc, _, _]) => Err(Error::format(
                path,
                Location::Tag(tag_name(key)),
                FormatKind::BadValue,
                format!("expected a SHORT value in the key directory, found one in tag {loc}"),
            )),
        }
    }

    /// An ASCII key stored in GeoAsciiParams (trailing `|` removed); None if absent
    /// or unreadable (citations are only descriptive).
    fn ascii(&self, key: u16) -> Option<String> {
        let &[_, loc, count, off] = self.entry(key)?;
        if loc != TAG_GEO_ASCII {
            return None;
        }
        let s = self.ascii.as_deref()?;
        let (a, b) = (off as usize, off as usize + count as usize);
        let text = s.get(a..b.min(s.len()))?;
        let text = clean_citation(text);
        (!text.is_empty()).then_some(text)
    }
}

/// `a|b||` → `a; b`: pieces trimmed, empty ones dropped, NULs ignored.
fn clean_citation(s: &str) -> String {
    s.split('|')
        .map(|p| p.trim_matches(|c: char| c.is_whitespace() || c == '\0'))
        .filter(|p| !p.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

fn vertical_datum_name(code: u16, citation: Option<String>) -> String {
    match code {
        0 => "unknown".into(),
        5773 => "EGM96".into(),
        3855 => "EGM2008".into(),
        5703 => "NAVD88".into(),
        USER_DEFINED => citation.unwrap_or_else(|| "user-defined".into()),
        c => format!("EPSG:{c}"),
    }
}

fn vertical_datum_code(name: &str) -> Option<u16> {
    match name.trim() {
        "" => None,
        n if n.eq_ignore_ascii_case("unknown") => None,
        n if n.eq_ignore_ascii_case("EGM96") => Some(5773),
        n if n.eq_ignore_ascii_case("EGM2008") => Some(3855),
        n if n.eq_ignore_ascii_case("NAVD88") => Some(5703),
        n => match n
            .strip_prefix("EPSG:")
            .and_then(|c| c.trim().parse::<u16>().ok())
        {
            Some(c) if c > 0 && c != USER_DEFINED => Some(c),
            _ => Some(USER_DEFINED),
        },
    }
}

/// Whether a sample width (bits) is one the reader converts.
fn sample_bits_ok(bits: u8) -> bool {
    matches!(bits, 8 | 16 | 32 | 64)
}

fn decode_inner(path: &Path, bytes: &[u8]) -> Result<Dem> {
    let file_len = bytes.len() as u64;
    let mut dec =
        Decoder::new(Cursor::new(bytes)).map_err(|e| tiff_error(path, "TIFF header", e))?;
    let (width, height) = dec
        .dimensions()
        .map_err(|e| tiff_error(path, "image dimensions", e))?;
    let (rows, cols) = (height as usize, width as usize);

    // Single band, plain grey values.
    let samples: u16 = dec
        .find_tag_unsigned(Tag::SamplesPerPixel)
        .map_err(|e| tiff_error(path, "SamplesPerPixel", e))?
        .unwrap_or(1);
    if samples != 1 {
        return Err(Error::format(
            path,
            at_tag(277),
            FormatKind::Unsupported,
            format!(
                "{samples} samples per pixel: only single-band elevation rasters are supported"
            ),
        ));
    }
    let photometric: Option<u16> = dec
        .find_tag_unsigned(Tag::PhotometricInterpretation)
        .map_err(|e| tiff_error(path, "PhotometricInterpretation", e))?;
    if let Some(p) = photometric {
        if p != 1 {
            return Err(Error::format(
                path,
                at_tag(262),
                FormatKind::Unsupported,
                format!(
                    "photometric interpretation {p}: an elevation raster must be BlackIsZero (1)"
                ),
            ));
        }
    }
    let color = dec
        .colortype()
        .map_err(|e| tiff_error(path, "colour type", e))?;
    match color {
        ColorType::Gray(bits) if sample_bits_ok(bits) => {}
        other => {
            return Err(Error::format(
                path,
                Location::Whole,
                FormatKind::Unsupported,
                format!(
                    "pixel layout {other:?}: only single-band 8/16/32/64-bit samples are supported"
                ),
            ))
        }
    }

    // Truncation: every announced strip or tile must lie inside the file.
    for (off_tag, cnt_tag, what) in [(273u16, 279u16, "strip"), (324, 325, "tile")] {
        let offsets: Option<Vec<u64>> = dec
            .find_tag_unsigned_vec(Tag::from_u16_exhaustive(off_tag))
            .map_err(|e| tiff_error(path, &tag_name(off_tag), e))?;
        let counts: Option<Vec<u64>> = dec
            .find_tag_unsigned_vec(Tag::from_u16_exhaustive(cnt_tag))
            .map_err(|e| tiff_error(path, &tag_name(cnt_tag), e))?;
        if let (Some(offsets), Some(counts)) = (offsets, counts) {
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
    }

    // Georeference.
    let (corner_x, corner_y, sx, sy) = read_affine(path, &mut dec)?;
    let geokeys = match dec.find_tag(Tag::from_u16_exhaustive(TAG_GEOKEYS)) {
        Ok(Some(v)) => v.into_u16_vec().map_err(|e| {
            Error::format(
                path,
                at_tag(TAG_GEOKEYS),
                FormatKind::BadValue,
                format!("expected SHORT values: {e}"),
            )
        })?,
        Ok(None) => {
            return Err(Error::format(
                path,
                at_tag(TAG_GEOKEYS),
                FormatKind::Missing,
                "no GeoKeyDirectory: the coordinate reference system is unknown",
            ))
        }
        Err(e) => return Err(tiff_error(path, &tag_name(TAG_GEOKEYS), e)),
    };
    // GeoAsciiParams is descriptive only: an unreadable one is ignored.
    let ascii = dec
        .find_tag(Tag::from_u16_exhaustive(TAG_GEO_ASCII))
        .ok()
        .flatten()
        .and_then(|v| v.into_string().ok());
    let keys = GeoKeys::parse(path, &geokeys, ascii)?;

    let model = match keys.short(path, KEY_MODEL_TYPE)? {
        Some(m) => m,
        // Infer from the CRS keys, as GDAL does.
        None if keys.entry(KEY_PROJECTED_CS).is_some() => 1,
        None if keys.entry(KEY_GEOGRAPHIC_TYPE).is_some() => 2,
        None => {
            return Err(Error::format(
                path,
                Location::Tag(tag_name(KEY_MODEL_TYPE)),
                FormatKind::Missing,
                "no model type (and no geographic or projected CRS key) in the GeoKeyDirectory",
            ))
        }
    };
    let crs = match model {
        1 => {
            let epsg = match keys.short(path, KEY_PROJECTED_CS)? {
                Some(c) if c > 0 && c != USER_DEFINED => Some(c as u32),
                _ => None,
            };
            let citations: Vec<String> = [KEY_GT_CITATION, KEY_PCS_CITATION, KEY_GEOG_CITATION]
                .iter()
                .filter_map(|&k| keys.ascii(k))
                .collect();
            let description = if !citations.is_empty() {
                citations.join("; ")
            } else {
                match keys.ascii.as_deref().map(clean_citation) {
                    Some(s) if !s.is_empty() => s,
                    _ => match epsg {
                        Some(c) => format!("EPSG:{c}"),
                        None => "user-defined projected CRS".into(),
                    },
                }
            };
            Crs::Projected { epsg, description }
        }
        2 => Crs::Geographic,
        3 => {
            return Err(Error::format(
                path,
                Location::Tag(tag_name(KEY_MODEL_TYPE)),
                FormatKind::Unsupported,
                "geocentric model type (3): only geographic or projected DEMs are supported",
            ))
        }
        m => {
            return Err(Error::format(
                path,
                Location::Tag(tag_name(KEY_MODEL_TYPE)),
                FormatKind::Unsupported,
                format!("model type {m}: expected 1 (projected) or 2 (geographic)"),
            ))
        }
    };
    let half = match keys.short(path, KEY_RASTER_TYPE)? {
        None | Some(1) => 0.5, // PixelIsArea: the tiepoint is a pixel corner
        Some(2) => 0.0,        // PixelIsPoint: the tiepoint is a pixel centre
        Some(r) => {
            return Err(Error::format(
                path,
                Location::Tag(tag_name(KEY_RASTER_TYPE)),
                FormatKind::BadValue,
                format!("raster type {r}: expected 1 (PixelIsArea) or 2 (PixelIsPoint)"),
            ))
        }
    };
    let vertical_datum = match keys.short(path, KEY_VERTICAL_CS)? {
        None => "unknown".to_string(),
        Some(c) => vertical_datum_name(c, keys.ascii(KEY_VERTICAL_CITATION)),
    };
    let x0 = corner_x + half * sx;
    let y0 = corner_y - half * sy;

    // Nodata.
    let nodata: Option<f64> = match dec.find_tag(Tag::from_u16_exhaustive(TAG_GDAL_NODATA)) {
        Ok(None) => None,
        Ok(Some(v)) => {
            let s = v.into_string().map_err(|e| {
                Error::format(
                    path,
                    at_tag(TAG_GDAL_NODATA),
                    FormatKind::BadValue,
                    format!("expected ASCII: {e}"),
                )
            })?;
            let t = s.trim_matches(|c: char| c.is_whitespace() || c == '\0');
            if t.is_empty() {
                None
            } else {
                Some(t.parse::<f64>().map_err(|_| {
                    Error::format(
                        path,
                        at_tag(TAG_GDAL_NODATA),
                        FormatKind::NotNumeric,
                        format!("`{t}` is not a number"),
                    )
                })?)
            }
        }
        Err(e) => {
            return Err(match e {
                TiffError::IoError(_) | TiffError::LimitsExceeded => {
                    tiff_error(path, &tag_name(TAG_GDAL_NODATA), e)
                }
                e => Error::format(
                    path,
                    at_tag(TAG_GDAL_NODATA),
                    FormatKind::BadValue,
                    format!("unreadable: {e}"),
                ),
            })
        }
    };

    // Pixels.
    let data = dec
        .read_image()
        .map_err(|e| tiff_error(path, "image data", e))?;
    let int_void = |v: f64| nodata.is_some_and(|nd| v == nd);
    let heights: Vec<f32> = match data {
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
    };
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

    let mut dem = Dem::new(rows, cols, heights, crs, x0, y0, sx, sy)
        .map_err(|e| Error::format(path, Location::Whole, FormatKind::BadValue, e.to_string()))?;
    dem.format = "GeoTIFF".into();
    dem.vertical_datum = vertical_datum;
    Ok(dem)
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

/// The raster → model affine: (x, y) of pixel (0, 0)'s raster origin (the corner for
/// PixelIsArea) and the positive pixel sizes (sx, sy).
fn read_affine<R: std::io::Read + std::io::Seek>(
    path: &Path,
    dec: &mut Decoder<R>,
) -> Result<(f64, f64, f64, f64)> {
    let tie = f64_tag(path, dec, TAG_TIEPOINT)?;
    let scale = f64_tag(path, dec, TAG_PIXEL_SCALE)?;
    if let Some(tie) = tie {
        if tie.len() < 6 {
            return Err(Error::format(
                path,
                at_tag(TAG_TIEPOINT),
                FormatKind::BadValue,
                format!(
                    "{} values (expected 6 per tiepoint: i, j, k, x, y, z)",
                    tie.len()
                ),
            ));
        }
        match scale {
            Some(scale) => {
                if scale.len() < 2 {
                    return Err(Error::format(
                        path,
                        at_tag(TAG_PIXEL_SCALE),
                        FormatKind::BadValue,
                        format!("{} values (expected sx, sy, sz)", scale.len()),
                    ));
                }
                let (sx, sy) = (scale[0], scale[1]);
                if !(sx > 0.0 && sy > 0.0 && sx.is_finite() && sy.is_finite()) {
                    return Err(Error::format(
                        path,
                        at_tag(TAG_PIXEL_SCALE),
                        FormatKind::BadValue,
                        format!("pixel scale ({sx}, {sy}): both must be finite and > 0"),
                    ));
                }
                let (i, j, x, y) = (tie[0], tie[1], tie[3], tie[4]);
                if !(i.is_finite() && j.is_finite() && x.is_finite() && y.is_finite()) {
                    return Err(Error::format(
                        path,
                        at_tag(TAG_TIEPOINT),
                        FormatKind::BadValue,
                        format!("tiepoint ({i}, {j}) → ({x}, {y}) is not finite"),
                    ));
                }
                // Model point of raster (0, 0).
                return Ok((x - i * sx, y + j * sy, sx, sy));
            }
            None if tie.len() > 6 => {
                return Err(Error::format(
                    path,
                    at_tag(TAG_TIEPOINT),
                    FormatKind::Unsupported,
                    format!(
                        "{} tiepoints without a pixel scale (ground-control-point warping)",
                        tie.len() / 6
                    ),
                ))
            }
            None => {} // fall through to a transformation matrix, if any
        }
    }
    let (mtag, matrix) = match f64_tag(path, dec, TAG_TRANSFORMATION)? {
        Some(m) => (TAG_TRANSFORMATION, Some(m)),
        None => (
            TAG_INTERGRAPH_MATRIX,
            f64_tag(path, dec, TAG_INTERGRAPH_MATRIX)?,
        ),
    };
    let Some(m) = matrix else {
        let (code, what) = if scale.is_none() && dec_has_tiepoint(path, dec)? {
            (
                TAG_PIXEL_SCALE,
                "a tiepoint without ModelPixelScale or ModelTransformation",
            )
        } else {
            (
                TAG_TIEPOINT,
                "no ModelTiepoint/ModelPixelScale or ModelTransformation: not a GeoTIFF",
            )
        };
        return Err(Error::format(path, at_tag(code), FormatKind::Missing, what));
    };
    if m.len() < 16 {
        return Err(Error::format(
            path,
            at_tag(mtag),
            FormatKind::BadValue,
            format!("{} values (expected a 4×4 matrix, 16)", m.len()),
        ));
    }
    let (a, b, d, e, f, h) = (m[0], m[1], m[3], m[4], m[5], m[7]);
    if ![a, b, d, e, f, h].iter().all(|v| v.is_finite()) {
        return Err(Error::format(
            path,
            at_tag(mtag),
            FormatKind::BadValue,
            "non-finite transformation",
        ));
    }
    if b != 0.0 || e != 0.0 {
        return Err(Error::format(
            path,
            at_tag(mtag),
            FormatKind::Unsupported,
            format!(
                "rotated or sheared raster (terms {b}, {e}): only north-up grids are supported"
            ),
        ));
    }
    if a == 0.0 || f == 0.0 {
        return Err(Error::format(
            path,
            at_tag(mtag),
            FormatKind::BadValue,
            format!("zero pixel size ({a}, {f})"),
        ));
    }
    if a < 0.0 || f > 0.0 {
        return Err(Error::format(
            path,
            at_tag(mtag),
            FormatKind::Unsupported,
            format!("mirrored raster (pixel sizes {a}, {f}): only north-up, west-to-east grids are supported"),
        ));
    }
    Ok((d, h, a, -f))
}

fn dec_has_tiepoint<R: std::io::Read + std::io::Seek>(
    path: &Path,
    dec: &mut Decoder<R>,
) -> Result<bool> {
    Ok(f64_tag(path, dec, TAG_TIEPOINT)?.is_some())
}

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
            keys.push([KEY_MODEL_TYPE, 0, 1, 2]);
            keys.push([KEY_RASTER_TYPE, 0, 1, 1]);
            keys.push([KEY_GEOGRAPHIC_TYPE, 0, 1, 4326]);
        }
        Crs::Projected { epsg, description } => {
            keys.push([KEY_MODEL_TYPE, 0, 1, 1]);
            keys.push([KEY_RASTER_TYPE, 0, 1, 1]);
            if !description.trim().is_empty() {
                push_ascii(&mut keys, KEY_GT_CITATION, description.trim());
            }
            match epsg
                .and_then(|c| u16::try_from(c).ok())
                .filter(|&c| c > 0 && c != USER_DEFINED)
            {
                Some(code) => keys.push([KEY_PROJECTED_CS, 0, 1, code]),
                None => {
                    keys.push([KEY_PROJECTED_CS, 0, 1, USER_DEFINED]);
                    keys.push([KEY_PROJ_LINEAR_UNITS, 0, 1, 9001]); // metre
                }
            }
        }
    }
    match vertical_datum_code(&dem.vertical_datum) {
        None => {}
        Some(USER_DEFINED) => {
            keys.push([KEY_VERTICAL_CS, 0, 1, USER_DEFINED]);
            push_ascii(&mut keys, KEY_VERTICAL_CITATION, dem.vertical_datum.trim());
        }
        Some(code) => keys.push([KEY_VERTICAL_CS, 0, 1, code]),
    }
    keys.sort_by_key(|k| k[0]);
    let mut dir = vec![1u16, 1, 0, keys.len() as u16];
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
    if (dem.rows() * dem.cols()).saturating_mul(4) >= u32::MAX as usize {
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
        // Strips of about 64 KiB, as GDAL likes them.
        let rows_per_strip = (65536 / (4 * dem.cols())).clamp(1, dem.rows()) as u32;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn citation_cleaning() {
        assert_eq!(clean_citation("a|b||"), "a; b");
        assert_eq!(clean_citation(" x \0"), "x");
        assert_eq!(clean_citation("||"), "");
    }

    #[test]
    fn vertical_datum_codes_round_trip() {
        for name in ["EGM96", "EGM2008", "NAVD88", "EPSG:5714"] {
            let code = vertical_datum_code(name).unwrap();
            assert_eq!(vertical_datum_name(code, None), name);
        }
        assert_eq!(vertical_datum_code("unknown"), None);
        assert_eq!(vertical_datum_code("mean sea level"), Some(USER_DEFINED));
        assert_eq!(
            vertical_datum_name(USER_DEFINED, Some("mean sea level".into())),
            "mean sea level"
        );
    }
}
