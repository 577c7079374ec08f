//! Filter fixtures: a seeded straight flight over a DEM, a filter configuration around a
//! prior, a filter built from it, and the replay of a sensor log through a backend.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::sync::Arc;
use vtrn::pmf::{Backend, Estimate, Filter, FilterFile};
use vtrn::sensor_log::LogRow;
use vtrn::terrain::Dem;

#[allow(clippy::too_many_arguments)]
/// A straight flight over `dem`: truth from `start` with `vel` (m/s) at 1 Hz, odometry
/// and altimeter noise from `seed`.
pub fn fly(
    dem: &Dem,
    start: [f64; 2],
    vel: [f64; 2],
    steps: usize,
    odo_sigma: f64,
    alt_sigma: f64,
    bias: f64,
    seed: u64,
) -> Vec<LogRow> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let no = Normal::new(0.0, odo_sigma.max(1e-300)).unwrap();
    let na = Normal::new(0.0, alt_sigma).unwrap();
    let alt = 3000.0;
    let mut rows = Vec::new();
    for k in 0..steps {
        let tx = start[0] + vel[0] * k as f64;
        let ty = start[1] + vel[1] * k as f64;
        let h = dem.height_at(tx, ty);
        assert!(h.is_finite(), "flight leaves the test DEM");
        let (dx, dy) = if k == 0 {
            (0.0, 0.0)
        } else {
            (vel[0] + no.sample(&mut rng), vel[1] + no.sample(&mut rng))
        };
        rows.push(LogRow {
            line: k + 2,
            t: k as f64,
            dx,
            dy,
            alt,
            agl: Some(alt - h + bias + na.sample(&mut rng)),
            truth: Some([tx, ty]),
            q: None,
        });
    }
    rows
}

/// The default filter configuration with its prior at (`x`, `y`), prior σ `sigma` on
/// both axes and grid spacing `spacing` m.
pub fn config(x: f64, y: f64, sigma: f64, spacing: f64) -> FilterFile {
    let mut c = FilterFile::default();
    c.prior.x = Some(x);
    c.prior.y = Some(y);
    c.prior.sigma_x = sigma;
    c.prior.sigma_y = sigma;
    c.grid.spacing = spacing;
    c
}

/// A filter with `cfg`'s tuning and prior sigmas, its prior mean at `mean`.
pub fn new_filter<B: Backend>(
    backend: B,
    dem: Arc<Dem>,
    cfg: &FilterFile,
    mean: [f64; 2],
) -> Filter<B> {
    Filter::new(backend, dem, cfg.tuning(), cfg.prior.at(mean)).unwrap()
}

/// Replays `rows` through a filter on `backend` with `cfg`'s tuning and its prior on
/// `dem`, as `vtrn replay` does: one estimate per row.
pub fn replay<B: Backend>(
    backend: B,
    dem: &Arc<Dem>,
    cfg: &FilterFile,
    rows: &[LogRow],
) -> Vec<Estimate> {
    vtrn::pmf::replay::run(
        backend,
        dem.clone(),
        cfg.tuning(),
        cfg.prior_on(dem).unwrap(),
        rows,
    )
    .unwrap()
}
