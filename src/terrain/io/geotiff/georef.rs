//! The georeference: the raster → model affine (ModelPixelScale + ModelTiepoint, or a
//! ModelTransformation) and the GeoKeyDirectory (→ CRS, raster type, vertical datum).

use super::units::{self, DEGREE_UNITS, GREENWICH, WGS84_DATUM, WGS84_GCS};
use super::{
    at_tag, f64_tag, find_tag, is_epsg_code, tag_name, Dec, IN_DIRECTORY, KEY_DIRECTORY_VERSION,
    KEY_ENTRY_LEN, KEY_GEOGRAPHIC_TYPE, KEY_GEOG_ANGULAR_UNITS, KEY_GEOG_CITATION, KEY_GEOG_DATUM,
    KEY_GEOG_PRIME_MERIDIAN, KEY_GT_CITATION, KEY_HEADER_LEN, KEY_MODEL_TYPE, KEY_PCS_CITATION,
    KEY_PROJECTED_CS, KEY_PROJ_LINEAR_UNITS, KEY_RASTER_TYPE, KEY_VERTICAL_CITATION,
    KEY_VERTICAL_CS, KEY_VERTICAL_UNITS, MODEL_GEOCENTRIC, MODEL_GEOGRAPHIC, MODEL_PROJECTED,
    RASTER_PIXEL_IS_AREA, RASTER_PIXEL_IS_POINT, TAG_GEOKEYS, TAG_GEO_ASCII, TAG_INTERGRAPH_MATRIX,
    TAG_PIXEL_SCALE, TAG_TIEPOINT, TAG_TRANSFORMATION, USER_DEFINED, VERTICAL_DATUMS,
};
use crate::error::{Error, FormatKind, Location, Result};
use crate::terrain::Crs;
use std::path::Path;
use tiff::tags::Tag;

/// Values per ModelTiepoint: raster (i, j, k) → model (x, y, z).
const TIEPOINT_LEN: usize = 6;
/// Values of a ModelTransformation: a 4×4 matrix, row-major.
const MATRIX_LEN: usize = 16;

/// Where the DEM lies: its CRS and the post-centre affine of [`crate::terrain::Dem`].
pub(super) struct Georef {
    pub crs: Crs,
    /// Native coordinates of the centre of pixel (0, 0).
    pub x0: f64,
    pub y0: f64,
    /// Positive pixel sizes.
    pub sx: f64,
    pub sy: f64,
    pub vertical_datum: String,
    /// Metres per unit of the stored heights (VerticalUnitsGeoKey; 1 when absent).
    pub vertical_m_per_unit: f64,
}

/// The affine, then the GeoKeys, read and checked in that order.
pub(super) fn read(path: &Path, dec: &mut Dec) -> Result<Georef> {
    let (corner_x, corner_y, sx, sy) = read_affine(path, dec)?;
    let keys = GeoKeys::read(path, dec)?;
    let (crs, m_per_unit) = keys.crs(path)?;
    let half = keys.half_pixel(path)?;
    let vertical_m_per_unit = keys.vertical_unit(path)?;
    let vertical_datum = match keys.short(path, KEY_VERTICAL_CS)? {
        None => "unknown".to_string(),
        Some(c) => vertical_datum_name(c, keys.ascii(KEY_VERTICAL_CITATION)),
    };
    // Native coordinates in metres (a no-op for metre CRSs).
    let k = m_per_unit;
    Ok(Georef {
        crs,
        x0: (corner_x + half * sx) * k,
        y0: (corner_y - half * sy) * k,
        sx: sx * k,
        sy: sy * k,
        vertical_datum,
        vertical_m_per_unit,
    })
}

/// The raster → model affine: (x, y) of pixel (0, 0)'s raster origin (the corner for
/// PixelIsArea) and the positive pixel sizes (sx, sy).
fn read_affine(path: &Path, dec: &mut Dec) -> Result<(f64, f64, f64, f64)> {
    let tie = f64_tag(path, dec, TAG_TIEPOINT)?;
    let scale = f64_tag(path, dec, TAG_PIXEL_SCALE)?;
    if let Some(tie) = tie {
        if let Some(affine) = tiepoint_affine(path, &tie, scale.as_deref())? {
            return Ok(affine);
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
        let (code, what) = if scale.is_none() && f64_tag(path, dec, TAG_TIEPOINT)?.is_some() {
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
    matrix_affine(path, mtag, &m)
}

/// The affine from the first tiepoint and the pixel scale; None (to fall through to a
/// transformation matrix) for a single tiepoint without a scale.
fn tiepoint_affine(
    path: &Path,
    tie: &[f64],
    scale: Option<&[f64]>,
) -> Result<Option<(f64, f64, f64, f64)>> {
    let bad =
        |code: u16, detail: String| Error::format(path, at_tag(code), FormatKind::BadValue, detail);
    let &[i, j, _, x, y, _, ..] = tie else {
        return Err(bad(
            TAG_TIEPOINT,
            format!(
                "{} values (expected {TIEPOINT_LEN} per tiepoint: i, j, k, x, y, z)",
                tie.len()
            ),
        ));
    };
    let Some(scale) = scale else {
        if tie.len() > TIEPOINT_LEN {
            return Err(Error::format(
                path,
                at_tag(TAG_TIEPOINT),
                FormatKind::Unsupported,
                format!(
                    "{} tiepoints without a pixel scale (ground-control-point warping)",
                    tie.len() / TIEPOINT_LEN
                ),
            ));
        }
        return Ok(None);
    };
    let &[sx, sy, ..] = scale else {
        return Err(bad(
            TAG_PIXEL_SCALE,
            format!("{} values (expected sx, sy, sz)", scale.len()),
        ));
    };
    if !(sx > 0.0 && sy > 0.0 && sx.is_finite() && sy.is_finite()) {
        return Err(bad(
            TAG_PIXEL_SCALE,
            format!("pixel scale ({sx}, {sy}): both must be finite and > 0"),
        ));
    }
    if !(i.is_finite() && j.is_finite() && x.is_finite() && y.is_finite()) {
        return Err(bad(
            TAG_TIEPOINT,
            format!("tiepoint ({i}, {j}) → ({x}, {y}) is not finite"),
        ));
    }
    // Model point of raster (0, 0).
    Ok(Some((x - i * sx, y + j * sy, sx, sy)))
}

/// The affine from a transformation matrix `m` (read from tag `mtag`): north-up,
/// west-to-east, without rotation or shear.
fn matrix_affine(path: &Path, mtag: u16, m: &[f64]) -> Result<(f64, f64, f64, f64)> {
    let err = |kind: FormatKind, detail: String| Error::format(path, at_tag(mtag), kind, detail);
    if m.len() < MATRIX_LEN {
        return Err(err(
            FormatKind::BadValue,
            format!("{} values (expected a 4×4 matrix, {MATRIX_LEN})", m.len()),
        ));
    }
    // x = a·i + b·j + d, y = e·i + f·j + h (the first two rows; the rest is z and w).
    let (a, b, d, e, f, h) = (m[0], m[1], m[3], m[4], m[5], m[7]);
    if ![a, b, d, e, f, h].iter().all(|v| v.is_finite()) {
        return Err(err(
            FormatKind::BadValue,
            "non-finite transformation".into(),
        ));
    }
    if b != 0.0 || e != 0.0 {
        return Err(err(
            FormatKind::Unsupported,
            format!(
                "rotated or sheared raster (terms {b}, {e}): only north-up grids are supported"
            ),
        ));
    }
    if a == 0.0 || f == 0.0 {
        return Err(err(
            FormatKind::BadValue,
            format!("zero pixel size ({a}, {f})"),
        ));
    }
    if a < 0.0 || f > 0.0 {
        return Err(err(
            FormatKind::Unsupported,
            format!("mirrored raster (pixel sizes {a}, {f}): only north-up, west-to-east grids are supported"),
        ));
    }
    Ok((d, h, a, -f))
}

/// The parsed GeoKeyDirectory.
struct GeoKeys {
    /// (key, location, count, value/offset)
    entries: Vec<[u16; 4]>,
    ascii: Option<String>,
}

impl GeoKeys {
    /// The GeoKeyDirectory tag (required) and GeoAsciiParams (descriptive only: an
    /// unreadable one is ignored).
    fn read(path: &Path, dec: &mut Dec) -> Result<GeoKeys> {
        let bad =
            |detail: String| Error::format(path, at_tag(TAG_GEOKEYS), FormatKind::BadValue, detail);
        let Some(dir) = find_tag(path, dec, TAG_GEOKEYS, |e| {
            super::tiff_error(path, &tag_name(TAG_GEOKEYS), e)
        })?
        else {
            return Err(Error::format(
                path,
                at_tag(TAG_GEOKEYS),
                FormatKind::Missing,
                "no GeoKeyDirectory: the coordinate reference system is unknown",
            ));
        };
        let dir = dir
            .into_u16_vec()
            .map_err(|e| bad(format!("expected SHORT values: {e}")))?;
        let ascii = dec
            .find_tag(Tag::from_u16_exhaustive(TAG_GEO_ASCII))
            .ok()
            .flatten()
            .and_then(|v| v.into_string().ok());
        GeoKeys::parse(path, &dir, ascii)
    }

    /// The directory: a [`KEY_HEADER_LEN`]-value header and as many entries as it
    /// announces, [`KEY_ENTRY_LEN`] values each.
    fn parse(path: &Path, dir: &[u16], ascii: Option<String>) -> Result<GeoKeys> {
        let bad =
            |detail: String| Error::format(path, at_tag(TAG_GEOKEYS), FormatKind::BadValue, detail);
        let head = KEY_HEADER_LEN;
        if dir.len() < head {
            return Err(bad(format!(
                "{} values: shorter than the {head}-value header",
                dir.len()
            )));
        }
        if dir[0] != KEY_DIRECTORY_VERSION {
            return Err(Error::format(
                path,
                at_tag(TAG_GEOKEYS),
                FormatKind::Unsupported,
                format!(
                    "key directory version {} (expected {KEY_DIRECTORY_VERSION})",
                    dir[0]
                ),
            ));
        }
        let n = dir[3] as usize;
        let len = head + KEY_ENTRY_LEN * n;
        if dir.len() < len {
            return Err(bad(format!(
                "announces {n} keys but holds {} values (expected {len})",
                dir.len()
            )));
        }
        let entries = dir[head..len]
            .chunks_exact(KEY_ENTRY_LEN)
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
            Some(&[_, IN_DIRECTORY, _, v]) => Ok(Some(v)),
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

    /// The CRS from GTModelType (inferred from the CRS keys when absent, as GDAL does)
    /// and the metres per native unit (1 for geographic CRSs, whose unit is checked to
    /// be the degree).
    fn crs(&self, path: &Path) -> Result<(Crs, f64)> {
        let at_model = || Location::Tag(tag_name(KEY_MODEL_TYPE));
        let model =
            match self.short(path, KEY_MODEL_TYPE)? {
                Some(m) => m,
                None if self.entry(KEY_PROJECTED_CS).is_some() => MODEL_PROJECTED,
                None if self.entry(KEY_GEOGRAPHIC_TYPE).is_some() => MODEL_GEOGRAPHIC,
                None => return Err(Error::format(
                    path,
                    at_model(),
                    FormatKind::Missing,
                    "no model type (and no geographic or projected CRS key) in the GeoKeyDirectory",
                )),
            };
        match model {
            MODEL_PROJECTED => self.projected(path),
            MODEL_GEOGRAPHIC => self.geographic(path).map(|()| (Crs::Geographic, 1.0)),
            MODEL_GEOCENTRIC => Err(Error::format(
                path,
                at_model(),
                FormatKind::Unsupported,
                format!("geocentric model type ({MODEL_GEOCENTRIC}): only geographic or projected DEMs are supported"),
            )),
            m => Err(Error::format(
                path,
                at_model(),
                FormatKind::Unsupported,
                format!("model type {m}: expected {MODEL_PROJECTED} (projected) or {MODEL_GEOGRAPHIC} (geographic)"),
            )),
        }
    }

    /// A geographic CRS must be WGS84 longitude/latitude in degrees (see [`units`]):
    /// anything else is refused, naming the datum, prime meridian or unit.
    fn geographic(&self, path: &Path) -> Result<()> {
        let refuse = |key: u16, what: String| {
            Error::format(
                path,
                Location::Tag(tag_name(key)),
                FormatKind::Unsupported,
                format!("{what}: only WGS84 longitude/latitude in degrees (EPSG:4326) is supported; reproject the DEM to EPSG:4326 (e.g. gdalwarp -t_srs EPSG:4326)"),
            )
        };
        if let Some(u) = self.short(path, KEY_GEOG_ANGULAR_UNITS)? {
            if !DEGREE_UNITS.contains(&u) {
                return Err(refuse(
                    KEY_GEOG_ANGULAR_UNITS,
                    format!("angular unit {} (code {u})", units::angular_unit_name(u)),
                ));
            }
        }
        if let Some(p) = self.short(path, KEY_GEOG_PRIME_MERIDIAN)? {
            if p != GREENWICH {
                return Err(refuse(
                    KEY_GEOG_PRIME_MERIDIAN,
                    format!("prime meridian code {p} (not Greenwich, {GREENWICH})"),
                ));
            }
        }
        match self.short(path, KEY_GEOGRAPHIC_TYPE)? {
            Some(WGS84_GCS) => return Ok(()),
            Some(c) if is_epsg_code(c) => {
                return Err(refuse(
                    KEY_GEOGRAPHIC_TYPE,
                    format!("geographic CRS {}", units::describe_geographic(c)),
                ))
            }
            _ => {}
        }
        // User-defined or absent CRS: the datum decides (absent: WGS84, as GDAL).
        match self.short(path, KEY_GEOG_DATUM)? {
            None | Some(0) | Some(WGS84_DATUM) => Ok(()),
            Some(USER_DEFINED) => Err(refuse(KEY_GEOG_DATUM, "user-defined geodetic datum".into())),
            Some(d) => Err(refuse(KEY_GEOG_DATUM, format!("geodetic datum EPSG:{d}"))),
        }
    }

    /// Metres per unit of the projected coordinates: ProjLinearUnitsGeoKey, else the
    /// EPSG definition of the projected CRS, else metre for a user-defined CRS; any
    /// other unit is refused, naming it.
    fn linear_unit(&self, path: &Path, epsg: Option<u16>) -> Result<(String, f64)> {
        let refuse = |key: u16, what: String| {
            Error::format(
                path,
                Location::Tag(tag_name(key)),
                FormatKind::Unsupported,
                format!(
                    "{what}: supported linear units are metre, kilometre, foot and US survey foot"
                ),
            )
        };
        if let Some(u) = self.short(path, KEY_PROJ_LINEAR_UNITS)? {
            return match units::linear_unit(u) {
                Some((name, m)) => Ok((name.to_string(), m)),
                None => Err(refuse(
                    KEY_PROJ_LINEAR_UNITS,
                    format!("linear unit code {u}"),
                )),
            };
        }
        let Some(code) = epsg else {
            return Ok(("metre".into(), 1.0));
        };
        match units::epsg_linear_unit(code) {
            Some(Ok(unit)) => Ok(unit),
            Some(Err(name)) => Err(refuse(
                KEY_PROJECTED_CS,
                format!("EPSG:{code} has linear unit {name}"),
            )),
            None => Err(Error::format(
                path,
                Location::Tag(tag_name(KEY_PROJECTED_CS)),
                FormatKind::Unsupported,
                format!("EPSG:{code} is not in the built-in EPSG table and the file has no ProjLinearUnitsGeoKey (3076): the linear unit is unknown"),
            )),
        }
    }

    /// Metres per unit of the heights, from VerticalUnitsGeoKey (absent: metre).
    fn vertical_unit(&self, path: &Path) -> Result<f64> {
        match self.short(path, KEY_VERTICAL_UNITS)? {
            None => Ok(1.0),
            Some(u) => units::linear_unit(u).map(|(_, m)| m).ok_or_else(|| {
                Error::format(
                    path,
                    Location::Tag(tag_name(KEY_VERTICAL_UNITS)),
                    FormatKind::Unsupported,
                    format!("vertical unit code {u}: supported are metre, kilometre, foot and US survey foot"),
                )
            }),
        }
    }

    /// A projected CRS: the EPSG code (none when user-defined), a description from
    /// the citations, else the whole GeoAsciiParams, else the code (plus the unit
    /// conversion when not metres), and the metres per unit.
    fn projected(&self, path: &Path) -> Result<(Crs, f64)> {
        let code = self
            .short(path, KEY_PROJECTED_CS)?
            .filter(|&c| is_epsg_code(c));
        let epsg = code.map(u32::from);
        let (unit, m_per_unit) = self.linear_unit(path, code)?;
        let citations: Vec<String> = [KEY_GT_CITATION, KEY_PCS_CITATION, KEY_GEOG_CITATION]
            .iter()
            .filter_map(|&k| self.ascii(k))
            .collect();
        let description = if !citations.is_empty() {
            citations.join("; ")
        } else {
            match self.ascii.as_deref().map(clean_citation) {
                Some(s) if !s.is_empty() => s,
                _ => match epsg {
                    Some(c) => units::epsg_name(c as u16)
                        .map_or_else(|| format!("EPSG:{c}"), str::to_string),
                    None => "user-defined projected CRS".into(),
                },
            }
        };
        let description = if m_per_unit == 1.0 {
            description
        } else {
            format!("{description}; coordinates converted from {unit} to metres")
        };
        Ok((Crs::Projected { epsg, description }, m_per_unit))
    }

    /// How far the tiepoint's pixel origin is from the pixel centre, in pixels, from
    /// GTRasterType.
    fn half_pixel(&self, path: &Path) -> Result<f64> {
        match self.short(path, KEY_RASTER_TYPE)? {
            None | Some(RASTER_PIXEL_IS_AREA) => Ok(0.5), // the tiepoint is a pixel corner
            Some(RASTER_PIXEL_IS_POINT) => Ok(0.0),       // the tiepoint is a pixel centre
            Some(r) => Err(Error::format(
                path,
                Location::Tag(tag_name(KEY_RASTER_TYPE)),
                FormatKind::BadValue,
                format!("raster type {r}: expected {RASTER_PIXEL_IS_AREA} (PixelIsArea) or {RASTER_PIXEL_IS_POINT} (PixelIsPoint)"),
            )),
        }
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

/// The name of a VerticalCSType code (a user-defined one is named by its citation).
fn vertical_datum_name(code: u16, citation: Option<String>) -> String {
    match code {
        0 => "unknown".into(),
        USER_DEFINED => citation.unwrap_or_else(|| "user-defined".into()),
        c => match VERTICAL_DATUMS.iter().find(|&&(k, _)| k == c) {
            Some((_, name)) => (*name).into(),
            None => format!("EPSG:{c}"),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::super::write::vertical_datum_code;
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
