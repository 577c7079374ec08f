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
//!   whatever the tag says;
//! - GDAL_METADATA (42112, XML): band 0's `scale` and `offset` items are applied
//!   (`height = raw · scale + offset`, after the nodata test), then VerticalUnitsGeoKey
//!   (4099: metre, foot, US survey foot) converts the heights to metres.
//!
//! Units and datums (see `units`): projected coordinates are converted to metres from
//! the linear unit of ProjLinearUnitsGeoKey (3076) or else of the EPSG definition of
//! the projected CRS (foot, US survey foot, kilometre; anything else refused, naming
//! it), and the conversion is noted in the CRS description. A geographic CRS must be
//! WGS84 in degrees: NAD27, WGS72, NTF (Paris) in grads and any other datum, prime
//! meridian or angular unit are refused, naming them, never relabelled as WGS84.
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
//! pixel scale, a georeference outside physics (see [`Dem::new`]), inconsistent
//! geokeys, corrupt compressed data, bad GDAL_METADATA), `NotNumeric` (a GDAL_NODATA
//! or band scale/offset that is not a number), `Unsupported` also for units and datums
//! that are not converted. The decoder runs under a quiet `catch_unwind`, so even a
//! panic inside the `tiff` crate on hostile input comes back as a one-line `Header`
//! error with no panic message on stderr (0.10.3 panicked on a SampleFormat tag with
//! zero values; 0.11.3 refuses it; this relies on the default `panic = "unwind"`).
//!
//! # Writing
//!
//! [`write()`] produces a float32, single-band, Deflate-compressed, stripped GeoTIFF that
//! GDAL/QGIS open directly: PixelIsArea, ModelPixelScale `(dx, dy, 0)`, ModelTiepoint
//! at the corner (post centre − ½ cell), a GeoKeyDirectory (version 1.1.0) with
//! 1024/1025 and either 2048 = 4326 (geographic), or 3072 = the EPSG code (32767
//! user-defined without one) with linear unit metre (3076 = 9001, always: coordinates
//! converted from feet stay metres) for a projected DEM. A projected CRS's description is stored as the GTCitation
//! (non-ASCII characters and `|` replaced by `?`), so it round-trips. The vertical
//! datum is stored as VerticalCSType (EGM96 → 5773, EGM2008 → 3855, NAVD88 → 5703,
//! `EPSG:n` → n, any other text except "unknown" as 32767 with a VerticalCitation).
//!
//! **Voids are written as NaN with GDAL_NODATA `nan`** (not −9999): no valid height can
//! collide with the nodata value, and every non-void height round-trips bit-exactly.
//! The file goes through [`write_atomic`], so a failed write leaves no partial file.
//! A geographic DEM's custom local frame ([`Dem::with_frame`]) is not stored: the
//! reader gives the default frame centred on the DEM.
//!
//! [`Crs::Projected`]: crate::terrain::Crs::Projected
//! [`Crs::Geographic`]: crate::terrain::Crs::Geographic

use crate::error::{Error, FormatKind, Location, Result};
use crate::fsio::{read_bytes, write_atomic};
use crate::terrain::Dem;
use std::io::Cursor;
use std::path::Path;
use tiff::decoder::{ifd, Decoder};
use tiff::tags::Tag;
use tiff::{TiffError, TiffFormatError};

mod georef;
mod layout;
mod samples;
mod units;
mod write;

pub use write::write;

/// The decoder, over the file's bytes in memory.
type Dec<'a> = Decoder<Cursor<&'a [u8]>>;

// TIFF tags checked for the image layout (baseline TIFF 6.0).
const TAG_PHOTOMETRIC: u16 = 262;
const TAG_STRIP_OFFSETS: u16 = 273;
const TAG_SAMPLES_PER_PIXEL: u16 = 277;
const TAG_STRIP_BYTE_COUNTS: u16 = 279;
const TAG_TILE_OFFSETS: u16 = 324;
const TAG_TILE_BYTE_COUNTS: u16 = 325;

// GeoTIFF and GDAL tags.
const TAG_PIXEL_SCALE: u16 = 33550;
const TAG_TIEPOINT: u16 = 33922;
const TAG_TRANSFORMATION: u16 = 34264;
const TAG_INTERGRAPH_MATRIX: u16 = 33920;
const TAG_GEOKEYS: u16 = 34735;
const TAG_GEO_ASCII: u16 = 34737;
const TAG_GDAL_NODATA: u16 = 42113;
const TAG_GDAL_METADATA: u16 = 42112;

// GeoKeys.
const KEY_MODEL_TYPE: u16 = 1024;
const KEY_RASTER_TYPE: u16 = 1025;
const KEY_GT_CITATION: u16 = 1026;
const KEY_GEOGRAPHIC_TYPE: u16 = 2048;
const KEY_GEOG_CITATION: u16 = 2049;
const KEY_GEOG_DATUM: u16 = 2050;
const KEY_GEOG_PRIME_MERIDIAN: u16 = 2051;
const KEY_GEOG_ANGULAR_UNITS: u16 = 2054;
const KEY_PROJECTED_CS: u16 = 3072;
const KEY_PCS_CITATION: u16 = 3073;
const KEY_PROJ_LINEAR_UNITS: u16 = 3076;
const KEY_VERTICAL_CS: u16 = 4096;
const KEY_VERTICAL_CITATION: u16 = 4097;
const KEY_VERTICAL_UNITS: u16 = 4099;

/// The GeoKey value meaning "user-defined" (no EPSG code).
const USER_DEFINED: u16 = 32767;

/// Whether a GeoKey CRS or datum code names an EPSG entry: neither 0 (undefined) nor
/// [`USER_DEFINED`].
fn is_epsg_code(code: u16) -> bool {
    code > 0 && code != USER_DEFINED
}

/// The only GeoKeyDirectory version there is (GeoTIFF 1.0 and 1.1).
const KEY_DIRECTORY_VERSION: u16 = 1;
/// The key revision (major, minor) written: 1.0 (GeoTIFF 1.0 key codes).
const KEY_REVISION: [u16; 2] = [1, 0];
/// Values of the GeoKeyDirectory header: version, revision, minor revision, key count.
const KEY_HEADER_LEN: usize = 4;
/// Values of one key entry: key, location, count, value or offset.
const KEY_ENTRY_LEN: usize = 4;
/// The location of a key whose (SHORT) value is stored in the directory itself.
const IN_DIRECTORY: u16 = 0;

/// GTModelTypeGeoKey values.
const MODEL_PROJECTED: u16 = 1;
const MODEL_GEOGRAPHIC: u16 = 2;
const MODEL_GEOCENTRIC: u16 = 3;
/// GTRasterTypeGeoKey values: the tiepoint names a pixel's corner (area) or centre
/// (point).
const RASTER_PIXEL_IS_AREA: u16 = 1;
const RASTER_PIXEL_IS_POINT: u16 = 2;

/// The PhotometricInterpretation of an elevation raster: grey values, 0 the lowest.
const BLACK_IS_ZERO: u16 = 1;
/// The sample widths (bits) the reader converts; which sample types of those widths
/// it accepts is decided by the decoded type (see the module documentation).
const SAMPLE_BITS: [u8; 4] = [8, 16, 32, 64];

/// VerticalCSType codes with a name of their own (EPSG vertical datums), both ways;
/// other codes are named `EPSG:n`.
const VERTICAL_DATUMS: [(u16, &str); 3] = [(5773, "EGM96"), (3855, "EGM2008"), (5703, "NAVD88")];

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
        TAG_GDAL_METADATA => "GDAL_METADATA",
        TAG_STRIP_OFFSETS => "StripOffsets",
        TAG_STRIP_BYTE_COUNTS => "StripByteCounts",
        TAG_TILE_OFFSETS => "TileOffsets",
        TAG_TILE_BYTE_COUNTS => "TileByteCounts",
        TAG_PHOTOMETRIC => "PhotometricInterpretation",
        TAG_SAMPLES_PER_PIXEL => "SamplesPerPixel",
        KEY_MODEL_TYPE => "GTModelTypeGeoKey",
        KEY_RASTER_TYPE => "GTRasterTypeGeoKey",
        KEY_GEOGRAPHIC_TYPE => "GeographicTypeGeoKey",
        KEY_GEOG_DATUM => "GeogGeodeticDatumGeoKey",
        KEY_GEOG_PRIME_MERIDIAN => "GeogPrimeMeridianGeoKey",
        KEY_GEOG_ANGULAR_UNITS => "GeogAngularUnitsGeoKey",
        KEY_PROJ_LINEAR_UNITS => "ProjLinearUnitsGeoKey",
        KEY_VERTICAL_UNITS => "VerticalUnitsGeoKey",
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
    match catch_quietly(|| decode_inner(path, bytes)) {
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

thread_local! {
    /// Whether this thread is inside [`catch_quietly`].
    static QUIET: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// `catch_unwind` without the panic message: a panic inside `f` on this thread is not
/// printed (the caller turns it into a one-line error); panics elsewhere still reach
/// the previous hook. The process-wide hook is installed once and defers to the one it
/// replaced whenever the flag is off.
fn catch_quietly<R>(f: impl FnOnce() -> R) -> std::thread::Result<R> {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(|q| q.get()) {
                previous(info);
            }
        }));
    });
    let was = QUIET.with(|q| q.replace(true));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    QUIET.with(|q| q.set(was));
    result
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

/// Looks up an optional tag. A failure to read the file (I/O, memory limits) is a
/// [`tiff_error`]; any other failure is `bad(e)`.
fn find_tag(
    path: &Path,
    dec: &mut Dec,
    code: u16,
    bad: impl FnOnce(TiffError) -> Error,
) -> Result<Option<ifd::Value>> {
    dec.find_tag(Tag::from_u16_exhaustive(code))
        .map_err(|e| match e {
            TiffError::IoError(_) | TiffError::LimitsExceeded => {
                tiff_error(path, &tag_name(code), e)
            }
            e => bad(e),
        })
}

/// Reads an optional tag of doubles.
fn f64_tag(path: &Path, dec: &mut Dec, code: u16) -> Result<Option<Vec<f64>>> {
    let bad = |e: TiffError| {
        Error::format(
            path,
            at_tag(code),
            FormatKind::BadValue,
            format!("expected DOUBLE values: {e}"),
        )
    };
    match find_tag(path, dec, code, bad)? {
        None => Ok(None),
        Some(v) => v.into_f64_vec().map(Some).map_err(bad),
    }
}

/// Decodes the first image: its layout checked, then georeference, nodata and pixels.
fn decode_inner(path: &Path, bytes: &[u8]) -> Result<Dem> {
    let mut dec =
        Decoder::new(Cursor::new(bytes)).map_err(|e| tiff_error(path, "TIFF header", e))?;
    let (width, height) = dec
        .dimensions()
        .map_err(|e| tiff_error(path, "image dimensions", e))?;
    let (rows, cols) = (height as usize, width as usize);
    layout::check_single_band(path, &mut dec)?;
    layout::check_extents(path, &mut dec, bytes.len() as u64)?;
    let g = georef::read(path, &mut dec)?;
    let nodata = samples::nodata(path, &mut dec)?;
    let (scale, offset) = samples::scale_offset(path, &mut dec)?;
    let mut heights = samples::heights(path, &mut dec, nodata, rows, cols)?;
    // Band scale/offset, then the vertical unit: metres (voids stay NaN).
    let k = g.vertical_m_per_unit;
    if (scale, offset, k) != (1.0, 0.0, 1.0) {
        for h in &mut heights {
            *h = ((*h as f64 * scale + offset) * k) as f32;
        }
        if let Some(i) = heights.iter().position(|h| h.is_infinite()) {
            return Err(Error::format(
                path,
                at_tag(TAG_GDAL_METADATA),
                FormatKind::BadValue,
                format!("band scale {scale} and offset {offset} (× {k} m per unit) make pixel {i} infinite"),
            ));
        }
    }
    let mut dem = Dem::new(rows, cols, heights, g.crs, g.x0, g.y0, g.sx, g.sy).map_err(|e| {
        Error::format(
            path,
            at_tag(TAG_PIXEL_SCALE),
            FormatKind::BadValue,
            format!("georeference (ModelPixelScale, ModelTiepoint or ModelTransformation): {e}"),
        )
    })?;
    dem.format = "GeoTIFF".into();
    dem.vertical_datum = g.vertical_datum;
    Ok(dem)
}
