//! [`GeoConvert`]: the navigator's map frame (metres, x east, y north) ↔ WGS84
//! latitude/longitude, for `GPS_INPUT` and for resets given in latitude/longitude.
//!
//! - A geographic DEM is navigated in its local east/north frame
//!   ([`crate::geo::LocalFrame`], the one [`Dem::frame`] holds): converted exactly by
//!   that frame's own affine map.
//! - A projected DEM in UTM on WGS84 (EPSG 32601–32660 north, 32701–32760 south, or a
//!   citation naming the zone on WGS84 or GRS80: [`utm_from_description`]) is
//!   navigated in its own easting/northing: converted by [`super::utm`] (Krüger's
//!   series, about 1 mm).
//! - Any other CRS is an error naming it: vtrn carries no general projection library.

use super::utm::UtmZone;
use crate::error::{Error, Result};
use crate::geo::LocalFrame;
use crate::terrain::{Crs, Dem};

/// Largest distance (degrees of longitude) from a UTM zone's central meridian that a
/// conversion accepts: the series keeps its millimetre accuracy well past the zone's
/// ±3°, and a fix further out is far off the DEM.
pub const UTM_MAX_OFFSET_DEG: f64 = 10.0;

/// A map-frame ↔ WGS84 conversion (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoConvert {
    kind: Kind,
    /// A point of interest in map metres: the DEM's centre from [`GeoConvert::for_dem`],
    /// else (0, 0). The origin of vtrn's `ODOMETRY` frame.
    pub origin_xy_m: [f64; 2],
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Local(LocalFrame),
    Utm(UtmZone),
}

impl GeoConvert {
    /// The conversion of `dem`'s map frame (module docs); an error naming the CRS when
    /// it is neither geographic nor UTM on WGS84.
    pub fn for_dem(dem: &Dem) -> Result<GeoConvert> {
        let (x0, x1, y0, y1) = dem.map_extent();
        let centre = [0.5 * (x0 + x1), 0.5 * (y0 + y1)];
        let geo = match dem.frame() {
            Some(f) => Ok(GeoConvert::local(*f)),
            None => GeoConvert::for_projected(dem.crs()),
        };
        geo.map(|g| GeoConvert {
            origin_xy_m: centre,
            ..g
        })
    }

    fn for_projected(crs: &Crs) -> Result<GeoConvert> {
        match crs {
            Crs::Projected {
                epsg: Some(code),
                description,
            } => match code {
                32601..=32660 => GeoConvert::utm((*code - 32600) as u8, true),
                32701..=32760 => GeoConvert::utm((*code - 32700) as u8, false),
                _ => Err(unsupported(&format!("EPSG:{code} ({description})"))),
            },
            Crs::Projected {
                epsg: None,
                description,
            } => match utm_from_description(description) {
                Some((zone, north)) => GeoConvert::utm(zone, north),
                None => Err(unsupported(&format!("`{description}` (no EPSG code)"))),
            },
            Crs::Geographic => Err(unsupported("geographic without a local frame")),
        }
    }

    /// The conversion of a local east/north frame.
    pub fn local(frame: LocalFrame) -> GeoConvert {
        GeoConvert {
            kind: Kind::Local(frame),
            origin_xy_m: [0.0; 2],
        }
    }

    /// UTM `zone` (1–60) of the northern or southern hemisphere, on WGS84.
    pub fn utm(zone: u8, north: bool) -> Result<GeoConvert> {
        if !(1..=60).contains(&zone) {
            return Err(Error::invalid("UTM zone", format!("{zone}: must be 1–60")));
        }
        Ok(GeoConvert {
            kind: Kind::Utm(UtmZone { zone, north }),
            origin_xy_m: [0.0; 2],
        })
    }

    /// What it converts, for messages: `local frame at 47.25°, 9.34°`, `UTM 25S`.
    pub fn describe(&self) -> String {
        match &self.kind {
            Kind::Local(f) => format!("local frame at {}°, {}°", f.lat0_deg, f.lon0_deg),
            Kind::Utm(z) => format!("UTM {}{}", z.zone, if z.north { 'N' } else { 'S' }),
        }
    }

    /// Map metres `[x east, y north]` → `[latitude, longitude]` (degrees, WGS84).
    pub fn to_wgs84(&self, xy_m: [f64; 2]) -> [f64; 2] {
        let (lat, lon) = match &self.kind {
            Kind::Local(f) => f.to_geographic(xy_m[0], xy_m[1]),
            Kind::Utm(z) => z.inverse(xy_m[0], xy_m[1]),
        };
        [lat, lon]
    }

    /// `[latitude, longitude]` (degrees, WGS84) → map metres `[x east, y north]`;
    /// refuses a latitude outside ±90°, a longitude outside ±180°, a value that is not
    /// finite, and (UTM) a longitude more than [`UTM_MAX_OFFSET_DEG`] from the zone's
    /// central meridian.
    pub fn from_wgs84(&self, lat_lon_deg: [f64; 2]) -> Result<[f64; 2]> {
        let [lat, lon] = lat_lon_deg;
        if !(lat.abs() <= 90.0 && lon.abs() <= 180.0) {
            return Err(Error::invalid(
                "latitude/longitude",
                format!("({lat}, {lon})°: must be finite, within ±90° and ±180°"),
            ));
        }
        let (x, y) = match &self.kind {
            Kind::Local(f) => f.to_local(lat, lon),
            Kind::Utm(z) => {
                let off = (lon - z.central_meridian_deg() + 540.0).rem_euclid(360.0) - 180.0;
                if off.abs() > UTM_MAX_OFFSET_DEG || lat.abs() > 89.0 {
                    return Err(Error::invalid(
                        "latitude/longitude",
                        format!("({lat}, {lon})° is outside {}", self.describe()),
                    ));
                }
                z.forward(lat, z.central_meridian_deg() + off)
            }
        };
        Ok([x, y])
    }
}

/// The UTM zone and hemisphere a GeoTIFF citation names without an EPSG code —
/// `UTM Zone 25, Southern Hemisphere` or `UTM zone 32N` — on the WGS84 or GRS80
/// ellipsoid (named `WGS 84`, `WGS84`, `WGS_1984`, `GRS80`, `GRS 1980`, `GRS_1980`).
/// GRS80 and WGS84 differ by 0.1 mm in the semi-minor axis; the datums realised on
/// GRS80 (SIRGAS 2000, ETRS89, NAD83) differ from WGS84 by up to about 2 m, which is
/// taken as WGS84 here (far below a terrain fix's error).
pub fn utm_from_description(description: &str) -> Option<(u8, bool)> {
    let d = description.to_ascii_lowercase().replace('_', " ");
    let ellipsoids = ["wgs 84", "wgs84", "wgs 1984", "grs80", "grs 1980"];
    if !ellipsoids.iter().any(|e| d.contains(e)) {
        return None;
    }
    let rest = &d[d.find("utm zone")? + "utm zone".len()..];
    let rest = rest.trim_start();
    let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
    let zone: u8 = rest[..digits].parse().ok()?;
    let after = &rest[digits..];
    let north = match after.bytes().next() {
        Some(b'n') => true,
        Some(b's') => false,
        _ if after.contains("southern hemisphere") => false,
        _ if after.contains("northern hemisphere") => true,
        _ => return None,
    };
    (1..=60).contains(&zone).then_some((zone, north))
}

fn unsupported(crs: &str) -> Error {
    Error::invalid(
        "DEM CRS for latitude/longitude",
        format!(
            "{crs}: vtrn converts only geographic DEMs and UTM on WGS84 \
             (EPSG 32601–32660, 32701–32760) to WGS84"
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utm_zone_from_citations() {
        let olinda = "UTM Zone 25, Southern Hemisphere; GCS Name = GRS 1980(IUGG, 1980); \
                      Datum = unknown; Ellipsoid = GRS80; Primem = Greenwich";
        assert_eq!(utm_from_description(olinda), Some((25, false)));
        assert_eq!(
            utm_from_description("WGS 84 / UTM zone 32N"),
            Some((32, true))
        );
        assert_eq!(
            utm_from_description("WGS_1984_UTM_Zone_33S"),
            Some((33, false))
        );
        // No ellipsoid named, another ellipsoid, a zone out of range, no hemisphere.
        assert_eq!(utm_from_description("UTM zone 32N"), None);
        assert_eq!(
            utm_from_description("ED50 / UTM zone 32N; International 1924"),
            None
        );
        assert_eq!(utm_from_description("WGS 84 / UTM zone 61N"), None);
        assert_eq!(utm_from_description("WGS 84 / UTM zone 32"), None);
    }

    #[test]
    fn local_frame_converts_exactly_and_refuses_bad_input() {
        let g = GeoConvert::local(LocalFrame::new(47.25, 9.34));
        let xy = g.from_wgs84([47.26, 9.35]).unwrap();
        let [lat, lon] = g.to_wgs84(xy);
        assert!((lat - 47.26).abs() < 1e-12 && (lon - 9.35).abs() < 1e-12);
        assert!(g.from_wgs84([f64::NAN, 9.0]).is_err());
        assert!(g.from_wgs84([91.0, 9.0]).is_err());
        let u = GeoConvert::utm(32, true).unwrap();
        assert!(u.from_wgs84([47.0, 9.0]).is_ok());
        assert!(
            u.from_wgs84([47.0, 30.0]).is_err(),
            "21° off the central meridian"
        );
        assert!(GeoConvert::utm(0, true).is_err());
    }
}
