//! Universal Transverse Mercator on WGS84, forward and inverse, by Krüger's series in
//! the third flattening `n` (Krüger 1912; in the form of Karney, "Transverse Mercator
//! with an accuracy of a few nanometers", J. Geodesy 85 (2011) 475–485, eqs. 7–11 and
//! 35–36), truncated at `n³`: about 1 mm within 3000 km of the central meridian, far
//! below any fix vtrn makes.
//!
//! ```text
//! n = f / (2 − f),   A = a / (1 + n) · (1 + n²/4 + n⁴/64)
//! forward:  t  = sinh(atanh(sin φ) − c · atanh(c · sin φ)),  c = 2√n / (1 + n)
//!           ξ' = atan(t / cos Δλ),   η' = atanh(sin Δλ / √(1 + t²))
//!           E  = E₀ + k₀ A (η' + Σⱼ αⱼ cos 2jξ' sinh 2jη')
//!           N  = N₀ + k₀ A (ξ' + Σⱼ αⱼ sin 2jξ' cosh 2jη')
//! inverse:  ξ = (N − N₀)/(k₀A),  η = (E − E₀)/(k₀A)
//!           ξ' = ξ − Σⱼ βⱼ sin 2jξ cosh 2jη,   η' = η − Σⱼ βⱼ cos 2jξ sinh 2jη
//!           χ = asin(sin ξ' / cosh η'),  φ = χ + Σⱼ δⱼ sin 2jχ,  Δλ = atan(sinh η' / cos ξ')
//! α = (n/2 − 2n²/3 + 5n³/16,  13n²/48 − 3n³/5,  61n³/240)
//! β = (n/2 − 2n²/3 + 37n³/96, n²/48 + n³/15,    17n³/480)
//! δ = (2n − 2n²/3 − 2n³,      7n²/3 − 8n³/5,    56n³/15)
//! ```
//!
//! with `k₀ = 0.9996`, `E₀ = 500 km`, `N₀ = 0` (north) or `10 000 km` (south), and the
//! zone's central meridian `λ₀ = 6°·zone − 183°`.

use crate::geo::{WGS84_A, WGS84_F};

/// UTM scale on the central meridian.
pub const K0: f64 = 0.9996;
/// False easting (m).
pub const E0: f64 = 500_000.0;
/// False northing of the southern hemisphere (m).
pub const N0_SOUTH: f64 = 10_000_000.0;

/// One UTM zone (1–60) and hemisphere.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UtmZone {
    pub zone: u8,
    pub north: bool,
}

/// The series' constants of WGS84: `k₀A`, `c`, α, β, δ.
struct Series {
    k0a: f64,
    c: f64,
    alpha: [f64; 3],
    beta: [f64; 3],
    delta: [f64; 3],
}

fn series() -> Series {
    let n = WGS84_F / (2.0 - WGS84_F);
    let (n2, n3) = (n * n, n * n * n);
    Series {
        k0a: K0 * WGS84_A / (1.0 + n) * (1.0 + n2 / 4.0 + n2 * n2 / 64.0),
        c: 2.0 * n.sqrt() / (1.0 + n),
        alpha: [
            n / 2.0 - 2.0 * n2 / 3.0 + 5.0 * n3 / 16.0,
            13.0 * n2 / 48.0 - 3.0 * n3 / 5.0,
            61.0 * n3 / 240.0,
        ],
        beta: [
            n / 2.0 - 2.0 * n2 / 3.0 + 37.0 * n3 / 96.0,
            n2 / 48.0 + n3 / 15.0,
            17.0 * n3 / 480.0,
        ],
        delta: [
            2.0 * n - 2.0 * n2 / 3.0 - 2.0 * n3,
            7.0 * n2 / 3.0 - 8.0 * n3 / 5.0,
            56.0 * n3 / 15.0,
        ],
    }
}

impl UtmZone {
    /// The central meridian λ₀ (degrees).
    pub fn central_meridian_deg(&self) -> f64 {
        6.0 * self.zone as f64 - 183.0
    }

    fn false_northing(&self) -> f64 {
        if self.north {
            0.0
        } else {
            N0_SOUTH
        }
    }

    /// Latitude/longitude (degrees, WGS84) → (easting, northing) metres (module docs).
    pub fn forward(&self, lat_deg: f64, lon_deg: f64) -> (f64, f64) {
        let s = series();
        let phi = lat_deg.to_radians();
        let dl = (lon_deg - self.central_meridian_deg()).to_radians();
        let t = (phi.sin().atanh() - s.c * (s.c * phi.sin()).atanh()).sinh();
        let xi = t.atan2(dl.cos());
        let eta = (dl.sin() / (1.0 + t * t).sqrt()).atanh();
        let (mut e, mut n) = (eta, xi);
        for (j, a) in s.alpha.iter().enumerate() {
            let k = 2.0 * (j + 1) as f64;
            e += a * (k * xi).cos() * (k * eta).sinh();
            n += a * (k * xi).sin() * (k * eta).cosh();
        }
        (E0 + s.k0a * e, self.false_northing() + s.k0a * n)
    }

    /// (easting, northing) metres → latitude/longitude (degrees, WGS84) (module docs).
    pub fn inverse(&self, east_m: f64, north_m: f64) -> (f64, f64) {
        let s = series();
        let xi = (north_m - self.false_northing()) / s.k0a;
        let eta = (east_m - E0) / s.k0a;
        let (mut xp, mut ep) = (xi, eta);
        for (j, b) in s.beta.iter().enumerate() {
            let k = 2.0 * (j + 1) as f64;
            xp -= b * (k * xi).sin() * (k * eta).cosh();
            ep -= b * (k * xi).cos() * (k * eta).sinh();
        }
        let chi = (xp.sin() / ep.cosh()).clamp(-1.0, 1.0).asin();
        let mut phi = chi;
        for (j, d) in s.delta.iter().enumerate() {
            phi += d * (2.0 * (j + 1) as f64 * chi).sin();
        }
        let dl = ep.sinh().atan2(xp.cos());
        (
            phi.to_degrees(),
            self.central_meridian_deg() + dl.to_degrees(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Meridian arc length from the equator to `lat_deg` (m) by Simpson's rule over
    /// the meridian radius `M(φ) = a(1 − e²)/(1 − e² sin²φ)^{3/2}`: independent of the
    /// series.
    fn meridian_arc(lat_deg: f64) -> f64 {
        let e2 = WGS84_F * (2.0 - WGS84_F);
        let m = |p: f64| WGS84_A * (1.0 - e2) / (1.0 - e2 * p.sin().powi(2)).powf(1.5);
        let (n, b) = (2000, lat_deg.to_radians());
        let h = b / n as f64;
        let s: f64 = (0..=n)
            .map(|i| {
                let w = if i == 0 || i == n {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                w * m(i as f64 * h)
            })
            .sum();
        s * h / 3.0
    }

    #[test]
    fn central_meridian_northing_is_the_scaled_meridian_arc() {
        let z = UtmZone {
            zone: 32,
            north: true,
        };
        for lat in [0.0, 10.0, 47.25, 70.0] {
            let (e, n) = z.forward(lat, 9.0);
            assert!((e - E0).abs() < 1e-6, "{e}");
            assert!((n - K0 * meridian_arc(lat)).abs() < 1e-3, "{lat}: {n}");
        }
        let s = UtmZone {
            zone: 25,
            north: false,
        };
        let (_, n) = s.forward(-8.0, -33.0);
        assert!((n - (N0_SOUTH - K0 * meridian_arc(8.0))).abs() < 1e-3);
    }

    #[test]
    fn round_trip_and_conformal() {
        let z = UtmZone {
            zone: 25,
            north: false,
        };
        for lat in [-60.0, -30.0, -8.0, -0.5] {
            for dl in [-5.0, -3.0, 0.0, 1.5, 3.0] {
                let lon = z.central_meridian_deg() + dl;
                let (e, n) = z.forward(lat, lon);
                let (la, lo) = z.inverse(e, n);
                // 1e-8° is about 1 mm.
                let err = (la - lat).abs().max((lo - lon).abs());
                assert!(err < 1e-8, "{lat} {lon}: {err}°");
                // Conformal: the scale along the meridian equals that along the parallel.
                let d = 1e-5;
                let (en, nn) = z.forward(lat + d, lon);
                let (ee, ne) = z.forward(lat, lon + d);
                let e2 = WGS84_F * (2.0 - WGS84_F);
                let w = (1.0 - e2 * lat.to_radians().sin().powi(2)).sqrt();
                let m = WGS84_A * (1.0 - e2) / (w * w * w) * d.to_radians();
                let p = WGS84_A / w * lat.to_radians().cos() * d.to_radians();
                let k_mer = (en - e).hypot(nn - n) / m;
                let k_par = (ee - e).hypot(ne - n) / p;
                assert!((k_mer - k_par).abs() < 1e-6, "{lat} {lon}: {k_mer} {k_par}");
                // Point scale k₀(1 + q²/2 + …), q = Δλ cos φ: the η² and q⁴ terms are
                // below 5e-5 within 5° of the central meridian.
                let q = dl.to_radians() * lat.to_radians().cos();
                let k = K0 * (1.0 + q * q / 2.0);
                assert!((k_mer - k).abs() < 5e-5, "{lat} {lon}: {k_mer} vs {k}");
            }
        }
    }
}
