//! Per-pair accuracy of the VO on rendered frames beside the point model
//! (`vtrn::sim::vo_accuracy`): correspondence error against the exact true flow (px,
//! median and 95th percentile over all correspondences) and the horizontal error of the
//! displacement T per pair (m, median and 95th percentile over the pairs) and the mean
//! of its signed along-track component (the scale error).
//!
//! `cargo run --release --example vo_accuracy [SCENARIO …] [--pairs N]`
//! (default: `paper-rough scenarios/santis-rough.toml`, 30 pairs spread along the
//! flight of seed 1).

use std::path::Path;
use vtrn::report::metrics::finite_quantile;
use vtrn::sim::scenario::Scenario;
use vtrn::sim::vo_accuracy::{measure, Model};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut pairs = 30usize;
    if let Some(i) = args.iter().position(|a| a == "--pairs") {
        pairs = args.get(i + 1).ok_or("--pairs N")?.parse()?;
        args.drain(i..i + 2);
    }
    if args.is_empty() {
        args = vec!["paper-rough".into(), "scenarios/santis-rough.toml".into()];
    }
    println!("| scenario | model | pairs ok | correspondences / pair | error px (median / 95 %) | T error m (median / 95 %) | along-track error m (mean) |");
    println!("|---|---|---:|---:|---:|---:|---:|");
    for name in &args {
        let scn = Scenario::load(Path::new(name))?;
        let terrain = scn.terrain()?;
        let n = vtrn::sim::flight::camera_poses(&scn, &terrain)?.len();
        let step = ((n - 1) / pairs).max(1);
        let frames: Vec<usize> = (1..n).step_by(step).take(pairs).collect();
        for (label, model) in [
            ("rendered", Model::Render),
            ("points 0.5 px", Model::Points),
        ] {
            let r = measure(&scn, &terrain, 1, &frames, model)?;
            let px: Vec<f64> = r.iter().flat_map(|p| p.errors_px.iter().copied()).collect();
            let t: Vec<f64> = r.iter().filter_map(|p| p.t_error_m).collect();
            let al: Vec<f64> = r.iter().filter_map(|p| p.along_error_m).collect();
            let al_mean = al.iter().sum::<f64>() / al.len().max(1) as f64;
            let methods: std::collections::BTreeSet<&str> =
                r.iter().map(|p| p.method.as_str()).collect();
            println!(
                "| {} | {label} ({}) | {}/{} | {:.0} | {:.3} / {:.3} | {:.2} / {:.2} | {:+.2} |",
                scn.name,
                methods.into_iter().collect::<Vec<_>>().join(", "),
                t.len(),
                r.len(),
                px.len() as f64 / r.len().max(1) as f64,
                finite_quantile(&px, 0.5),
                finite_quantile(&px, 0.95),
                finite_quantile(&t, 0.5),
                finite_quantile(&t, 0.95),
                al_mean,
            );
        }
    }
    Ok(())
}
