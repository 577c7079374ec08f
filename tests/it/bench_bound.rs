//! `vtrn bench`: the memory bound printed beside each stage (bandwidth probe, bytes per
//! stage, bound and ratio) for the grid benchmark and for a scenario's Monte Carlo step.

use crate::common::{stderr, vtrn};
use serde_json::Value;

fn json_of(args: &[&str]) -> Value {
    let o = vtrn(args);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).expect("one JSON object")
}

fn f(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for k in path {
        x = &x[*k];
    }
    x.as_f64().unwrap_or_else(|| panic!("{path:?} in {v}"))
}

/// Every stage's ratio is its time over its bound, and the bandwidths are positive.
fn check_stages(j: &Value, stages: &[&str]) {
    for k in ["copy_gbs", "scale_gbs", "read_gbs"] {
        assert!(f(j, &["bandwidth", k]) > 0.0, "{j}");
    }
    assert!(f(j, &["bandwidth", "array_bytes"]) >= 64.0 * 1048576.0);
    for s in stages {
        let (ms, b) = (f(j, &["bound", s, "ms"]), f(j, &["bound", s, "bound_ms"]));
        assert!(ms > 0.0 && b > 0.0, "{s}: {j}");
        let r = f(j, &["bound", s, "ratio"]);
        assert!((r - ms / b).abs() <= 1e-12 * r, "{s}: {r} vs {ms} / {b}");
    }
}

#[test]
fn grid_bench_prints_each_stage_beside_its_memory_bound() {
    let j = json_of(&[
        "bench",
        "--grid",
        "33",
        "--steps",
        "2",
        "--backend",
        "cpu",
        "--json",
    ]);
    check_stages(&j, &["update", "predict", "estimate", "step", "fused"]);
    // 48 bytes per cell per step (update 16, separable predict 24, estimate 8).
    let cells = 33.0 * 33.0;
    assert!((f(&j, &["bound", "step", "mbytes"]) - 48.0 * cells / 1e6).abs() < 1e-12);
    assert!((f(&j, &["bound", "update", "mbytes"]) - 16.0 * cells / 1e6).abs() < 1e-12);
    assert_eq!(f(&j, &["bound", "step", "ms"]), f(&j, &["ms_per_step"]));
    assert_eq!(
        f(&j, &["bound", "fused", "ms"]),
        f(&j, &["ms_per_fused_step"])
    );
    let text = vtrn(&["bench", "--grid", "33", "--steps", "1", "--backend", "cpu"]);
    let out = String::from_utf8_lossy(&text.stdout);
    assert!(
        out.contains("memory bandwidth") && out.contains("ratio"),
        "{out}"
    );
}

#[test]
fn scenario_bench_measures_the_monte_carlo_step() {
    let j = json_of(&[
        "bench",
        "--scenario",
        "paper-rough",
        "--seed",
        "1",
        "--json",
    ]);
    assert!(
        f(&j, &["steps"]) > 10.0 && f(&j, &["mean_cells"]) > 100.0,
        "{j}"
    );
    check_stages(&j, &["predict", "update", "estimate", "step"]);
    let parts: f64 = ["predict", "update", "estimate", "regrid"]
        .iter()
        .map(|s| f(&j, &["bound", s, "ms"]))
        .sum();
    assert!((parts - f(&j, &["bound", "step", "ms"])).abs() <= 1e-9 * parts);
    let e = stderr(&vtrn(&[
        "bench",
        "--scenario",
        "paper-rough",
        "--backend",
        "gpu",
    ]));
    assert!(e.contains("CPU backend only"), "{e}");
}
