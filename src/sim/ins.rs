//! Horizontal INS error-state model for the pure-INS baseline.
//!
//! Per horizontal axis (east and north are independent in level flight), the error
//! state `[δp, δv, φ]` (position m, velocity m/s, tilt rad about the perpendicular
//! horizontal axis) obeys the linearised Pinson model with the Schuler loop:
//!
//! ```text
//! δṗ = δv
//! δv̇ = −g·φ + b_a + w_a        w_a: accelerometer white noise (velocity random walk)
//! φ̇  =  δv/R + b_g + w_g       w_g: gyro white noise (angle random walk)
//! ```
//!
//! with g = 9.80665 m/s², R = 6 371 km, and per-run constant biases
//! `b_a ~ N(0, σ_ba²)`, `b_g ~ N(0, σ_bg²)` drawn independently per axis. The INS is
//! initialised with the true position, velocity and attitude (zero initial error), as
//! in the paper's comparison, and integrated at `rate_hz` (100 Hz) with a semi-implicit
//! Euler step; the white noises enter as increments `σ·√dt·N(0,1)`. Over a few minutes
//! the accelerometer bias dominates: ½·b_a·t² is 49 m after 100 s at 1 mg.
//!
//! Units of the configuration follow IMU data sheets: velocity random walk in
//! m/s/√h, bias in milli-g, angle random walk in °/√h, gyro bias in °/h.

use crate::error::Result;
use crate::toml_input::Range;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Standard gravity (m/s²).
pub const G: f64 = 9.806_65;
/// Mean Earth radius for the Schuler loop (m).
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// The IMU's error specification (the paper's Table 1 by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuSpec {
    /// Accelerometer random noise, velocity random walk (m/s/√h), [0, 100].
    pub accel_noise_mps_rthr: f64,
    /// Accelerometer bias 1σ (mg), [0, 100].
    pub accel_bias_mg: f64,
    /// Gyro random noise, angle random walk (°/√h), [0, 100].
    pub gyro_noise_deg_rthr: f64,
    /// Gyro bias 1σ (°/h), [0, 1000].
    pub gyro_bias_deg_hr: f64,
    /// Integration rate (Hz), [1, 10000].
    pub rate_hz: f64,
}

impl Default for ImuSpec {
    fn default() -> Self {
        ImuSpec {
            accel_noise_mps_rthr: 0.22,
            accel_bias_mg: 1.0,
            gyro_noise_deg_rthr: 0.125,
            gyro_bias_deg_hr: 0.1,
            rate_hz: 100.0,
        }
    }
}

impl ImuSpec {
    /// Accelerometer white noise (m/s/√h): none up to 100.
    pub const ACCEL_NOISE: Range = Range::closed(0.0, 100.0, "m/s/√h");
    /// Accelerometer bias (mg): none up to 100.
    pub const ACCEL_BIAS: Range = Range::closed(0.0, 100.0, "mg");
    /// Gyro angle random walk (°/√h): none up to 100.
    pub const GYRO_NOISE: Range = Range::closed(0.0, 100.0, "°/√h");
    /// Gyro bias (°/h): none up to 1000.
    pub const GYRO_BIAS: Range = Range::closed(0.0, 1000.0, "°/h");
    /// IMU rate: 1 Hz to 10 kHz.
    pub const RATE: Range = Range::closed(1.0, 10_000.0, "Hz");

    /// Checks ranges, naming `path` and the key (`ins.…`) in errors.
    pub fn validate(&self, path: &Path) -> Result<()> {
        ImuSpec::ACCEL_NOISE.check(path, "ins.accel_noise_mps_rthr", self.accel_noise_mps_rthr)?;
        ImuSpec::ACCEL_BIAS.check(path, "ins.accel_bias_mg", self.accel_bias_mg)?;
        ImuSpec::GYRO_NOISE.check(path, "ins.gyro_noise_deg_rthr", self.gyro_noise_deg_rthr)?;
        ImuSpec::GYRO_BIAS.check(path, "ins.gyro_bias_deg_hr", self.gyro_bias_deg_hr)?;
        ImuSpec::RATE.check(path, "ins.rate_hz", self.rate_hz)
    }
}

/// INS horizontal position error `[east, north]` (m) at each of `times` (s, starting
/// at 0, non-decreasing), one error realisation drawn from `rng`.
pub fn position_errors<R: Rng + ?Sized>(
    spec: &ImuSpec,
    times: &[f64],
    rng: &mut R,
) -> Vec<[f64; 2]> {
    let dt = 1.0 / spec.rate_hz;
    let vrw = spec.accel_noise_mps_rthr / 60.0; // m/s/√s
    let arw = spec.gyro_noise_deg_rthr.to_radians() / 60.0; // rad/√s
    let mut n = || -> f64 { StandardNormal.sample(rng) };
    let ba = [
        n() * spec.accel_bias_mg * 1e-3 * G,
        n() * spec.accel_bias_mg * 1e-3 * G,
    ];
    let bg = [
        n() * spec.gyro_bias_deg_hr.to_radians() / 3600.0,
        n() * spec.gyro_bias_deg_hr.to_radians() / 3600.0,
    ];
    let mut p = [0.0f64; 2];
    let mut v = [0.0f64; 2];
    let mut phi = [0.0f64; 2];
    let mut t = 0.0;
    let mut out = Vec::with_capacity(times.len());
    let sq = dt.sqrt();
    for &target in times {
        while t + 0.5 * dt < target {
            for a in 0..2 {
                v[a] += (-G * phi[a] + ba[a]) * dt + vrw * sq * n();
                phi[a] += (v[a] / EARTH_RADIUS_M + bg[a]) * dt + arw * sq * n();
                p[a] += v[a] * dt;
            }
            t += dt;
        }
        out.push(p);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn bias_only_drift_is_half_b_t_squared() {
        // No noise, no gyro bias: δp(t) ≈ ½ b_a t² (the Schuler loop is negligible over
        // 100 s: relative correction −g t²/(12 R) ≈ 1.3e-3).
        let spec = ImuSpec {
            accel_noise_mps_rthr: 0.0,
            gyro_noise_deg_rthr: 0.0,
            gyro_bias_deg_hr: 0.0,
            ..ImuSpec::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let e = position_errors(&spec, &[0.0, 50.0, 100.0], &mut rng);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let b: f64 = StandardNormal.sample(&mut rng);
        let want = 0.5 * b * 1e-3 * G * 100.0 * 100.0;
        assert_eq!(e[0], [0.0, 0.0]);
        assert!(
            (e[2][0] - want).abs() < 0.01 * want.abs() + 0.05,
            "{} vs {want}",
            e[2][0]
        );
    }

    #[test]
    fn drift_statistics_grow() {
        let spec = ImuSpec::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let (mut s50, mut s150) = (0.0, 0.0);
        for _ in 0..200 {
            let e = position_errors(&spec, &[50.0, 150.0], &mut rng);
            s50 += e[0][0].powi(2) + e[0][1].powi(2);
            s150 += e[1][0].powi(2) + e[1][1].powi(2);
        }
        let (r50, r150) = ((s50 / 200.0).sqrt(), (s150 / 200.0).sqrt());
        // Radial RMS of ½ b t² with b ~ N(0, (1 mg)²) per axis: √2·½·0.0098·t².
        let want150 = 2f64.sqrt() * 0.5 * 1e-3 * G * 150.0 * 150.0;
        assert!(r150 > 5.0 * r50);
        assert!((r150 / want150 - 1.0).abs() < 0.2, "{r150} vs {want150}");
    }
}
