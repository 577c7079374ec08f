//! Are the diverged runs of a scenario's Monte Carlo fooled by the data or by the
//! filter? For each run that ends more than `--min-error` m off, the terrain
//! log-likelihood of every reading along the true track is compared with the one along
//! the filter's own track (the same odometry, so only the terrain term differs):
//! `Δ = Σ ℓ(true) − Σ ℓ(estimate)`, `ℓ = −(y − h)²/2σ²`. Δ ≤ 0 means the wrong track
//! explains the readings at least as well as the truth: no estimator with these sensors
//! and this map could prefer the truth; Δ ≫ 0 means the filter lost a mode the data
//! favour.
//!
//! `cargo run --release --example lock_study -- SCENARIO [--runs N] [--seed S] [--min-error M]`

use std::path::Path;
use vtrn::pmf::backend::BackendKind;
use vtrn::sim::montecarlo::{run_one, RunOutput};
use vtrn::sim::scenario::Scenario;

fn main() -> vtrn::error::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let get = |k: &str, d: f64| {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let path = args
        .first()
        .map(String::as_str)
        .unwrap_or("scenarios/swabia-gentle.toml");
    let (runs, seed, min_err) = (
        get("--runs", 1000.0) as u64,
        get("--seed", 1.0) as u64,
        get("--min-error", 60.0),
    );
    let scn = Scenario::load(Path::new(path))?;
    let terrain = scn.terrain()?;
    let sigma = scn.filter.noise.measurement_sigma();
    let bias = scn.filter.noise.altimeter_bias;
    println!("run,terminal_error_m,delta_loglik,readings,mean_sq_innov_true,mean_sq_innov_est");
    for i in 0..runs {
        let RunOutput {
            flight,
            estimates: est,
            ..
        } = run_one(&scn, &terrain, seed, i, BackendKind::Cpu, None)?;
        let last = est.last().expect("steps");
        let t = flight.truth.last().expect("truth");
        let err = (last.moments.mean[0] - t[0]).hypot(last.moments.mean[1] - t[1]);
        if err < min_err {
            continue;
        }
        let (mut lt, mut le, mut n) = (0.0, 0.0, 0usize);
        for ((row, tr), e) in flight.log.iter().zip(&flight.truth).zip(&est) {
            let Some(y) = row.terrain_height(bias) else {
                continue;
            };
            let ht = terrain.dem.height_at(tr[0], tr[1]);
            let he = terrain.dem.height_at(e.moments.mean[0], e.moments.mean[1]);
            if !(ht.is_finite() && he.is_finite()) {
                continue;
            }
            lt += ((y - ht) / sigma).powi(2);
            le += ((y - he) / sigma).powi(2);
            n += 1;
        }
        println!(
            "{i},{err:.1},{:.2},{n},{:.3},{:.3}",
            -0.5 * lt + 0.5 * le,
            lt / n as f64,
            le / n as f64
        );
    }
    Ok(())
}
