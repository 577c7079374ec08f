//! Sensor noise and 8-bit quantisation of rendered pixels, one reproducible stream per
//! frame row.

use super::hash::mix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The sensor of one row of one frame: `N(0, σ²)` noise (σ in 8-bit counts) from the
/// row's own ChaCha8 stream, seeded from `(noise seed, frame, row)` so that rows render
/// in parallel with the same result for any thread count, then 8-bit quantisation.
pub(super) struct RowSensor {
    rng: ChaCha8Rng,
    sigma: f64,
}

impl RowSensor {
    /// The sensor of row `row` of frame `frame` with noise seed `noise_seed` and noise
    /// `sigma` (8-bit counts).
    pub(super) fn new(noise_seed: u64, frame: u64, row: usize, sigma: f64) -> RowSensor {
        let rng = ChaCha8Rng::seed_from_u64(mix(
            noise_seed ^ mix(frame.wrapping_add(1)).wrapping_add(row as u64)
        ));
        RowSensor { rng, sigma }
    }

    /// The frame value of the next pixel of the row, whose brightness is `mean`:
    /// `q / 255` with `q = clamp(round(255 mean + σ z), 0, 255)`, `z` the next standard
    /// normal draw (none is drawn when σ = 0).
    #[inline]
    pub(super) fn read(&mut self, mean: f64) -> f32 {
        let sigma = self.sigma;
        let z: f64 = if sigma > 0.0 {
            StandardNormal.sample(&mut self.rng)
        } else {
            0.0
        };
        let q = (255.0 * mean + sigma * z).round().clamp(0.0, 255.0);
        q as f32 / 255.0
    }
}
