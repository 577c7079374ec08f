//! [`GeoConvert`]: the navigator's map frame (metres, x east, y north) ↔ WGS84
//! latitude/longitude, for `GPS_INPUT` and for resets given in latitude/longitude.
//!
//! - A geographic DEM is navigated in its local east/north frame
//!   ([`crate::geo::LocalFrame`], the one [`Dem::frame`] holds): converted exactly by
//!   that frame's own affine map.
//! - A projected DEM in UTM on WGS84 (EPSG 32601–32660 north, 32701–32760 south) is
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
            } => Err(unsupported(&format!("`{description}` (no EPSG code)"))),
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

fn unsupported(crs: &str) -> Error {
    Error::invalid(
        "DEM CRS for latitude/longitude",
        format!(
            "{crs}: vtrn converts only geographic DEMs and UTM on WGS84 \
             (EPSG 32601–32660, 32701–32760) to WGS84"
        ),
    )
}
