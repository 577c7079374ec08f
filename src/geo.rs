//! Geographic ↔ local east/north metres.
//!
//! Geographic DEMs (DTED, HGT, geographic GeoTIFF) are navigated in a **local
//! east/north frame**: a local equirectangular projection on the WGS84 ellipsoid whose
//! scale is true at an origin (φ₀, λ₀):
//!
//! ```text
//! east  = (λ − λ₀) · N(φ₀) · cos φ₀        (m, x axis)
//! north = (φ − φ₀) · M(φ₀)                 (m, y axis)
//! M(φ) = a(1 − e²) / (1 − e² sin²φ)^{3/2}   meridian radius of curvature
//! N(φ) = a / (1 − e² sin²φ)^{1/2}           prime-vertical radius of curvature
//! ```
//!
//! with angles in radians. The map is affine in (λ, φ), so a DEM on a regular
//! latitude/longitude grid stays a regular grid in this frame (what the filter and the
//! GPU shaders need). Distances are exact along the axes at the origin; away from it the
//! east scale is off by `tan φ₀ · Δφ` (relative): about 8e-4 at 47° N, 5 km north of the
//! origin. That is the frame's definition, not an error: truth, simulation and filter
//! all use the same frame, and latitude/longitude outputs invert it exactly.

use serde::{Deserialize, Serialize};

/// WGS84 semi-major axis (m).
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;

/// A local east/north tangent frame (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LocalFrame {
    /// Origin latitude φ₀ (degrees).
    pub lat0_deg: f64,
    /// Origin longitude λ₀ (degrees).
    pub lon0_deg: f64,
    /// Metres per degree of latitude at the origin, `M(φ₀)·π/180`.
    pub m_per_deg_lat: f64,
    /// Metres per degree of longitude at the origin, `N(φ₀)·cos φ₀·π/180`.
    pub m_per_deg_lon: f64,
}

impl LocalFrame {
    /// The frame with origin (`lat0_deg`, `lon0_deg`). Latitude must be within ±89.9°.
    pub fn new(lat0_deg: f64, lon0_deg: f64) -> Self {
        let e2 = WGS84_F * (2.0 - WGS84_F);
        let phi = lat0_deg.to_radians();
        let s2 = phi.sin().powi(2);
        let w = (1.0 - e2 * s2).sqrt();
        let m = WGS84_A * (1.0 - e2) / (w * w * w);
        let n = WGS84_A / w;
        let k = std::f64::consts::PI / 180.0;
        LocalFrame {
            lat0_deg,
            lon0_deg,
            m_per_deg_lat: m * k,
            m_per_deg_lon: n * phi.cos() * k,
        }
    }

    /// Latitude/longitude (degrees) → (east, north) metres.
    pub fn to_local(&self, lat_deg: f64, lon_deg: f64) -> (f64, f64) {
        (
            (lon_deg - self.lon0_deg) * self.m_per_deg_lon,
            (lat_deg - self.lat0_deg) * self.m_per_deg_lat,
        )
    }

    /// (east, north) metres → latitude/longitude (degrees); the exact inverse of
    /// [`LocalFrame::to_local`].
    pub fn to_geographic(&self, east_m: f64, north_m: f64) -> (f64, f64) {
        (
            self.lat0_deg + north_m / self.m_per_deg_lat,
            self.lon0_deg + east_m / self.m_per_deg_lon,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_known_scale() {
        let f = LocalFrame::new(47.25, 9.34);
        let (e, n) = f.to_local(47.26, 9.35);
        let (lat, lon) = f.to_geographic(e, n);
        assert!((lat - 47.26).abs() < 1e-12 && (lon - 9.35).abs() < 1e-12);
        // One degree of latitude at 47° is 111.2 km; of longitude 75.8 km (WGS84 tables).
        assert!(
            (f.m_per_deg_lat - 111_198.0).abs() < 100.0,
            "{}",
            f.m_per_deg_lat
        );
        assert!(
            (f.m_per_deg_lon - 75_655.0).abs() < 300.0,
            "{}",
            f.m_per_deg_lon
        );
        // The equator: 110.574 km per degree of latitude, 111.320 km of longitude.
        let q = LocalFrame::new(0.0, 0.0);
        assert!((q.m_per_deg_lat - 110_574.3).abs() < 1.0);
        assert!((q.m_per_deg_lon - 111_319.5).abs() < 1.0);
    }
}
