//! The paper's experiment: scenarios, flights, Monte Carlo, the CLI around them.

use crate::common::{self, s, vtrn};
use std::path::Path;
use std::process::Command;
use vtrn::pmf::backend::BackendKind;
use vtrn::sim::flight::simulate;
use vtrn::sim::montecarlo::{run_many, Plan};
use vtrn::sim::scenario::{BaselineStart, Scenario};

fn short(name: &str, seconds: f64) -> Scenario {
    let mut s = Scenario::load(Path::new(name)).unwrap();
    s.trajectory.duration_s = seconds;
    s
}

#[test]
fn monte_carlo_is_reproducible_whatever_the_thread_count() {
    let s = short("paper-rough", 30.0);
    let a = run_many(&s, 6, 11, &Plan::cpu(1), &|_| {}).unwrap();
    let b = run_many(&s, 6, 11, &Plan::cpu(2), &|_| {}).unwrap();
    let ja = serde_json::to_string(&a.0).unwrap();
    let jb = serde_json::to_string(&b.0).unwrap();
    assert_eq!(ja, jb);
    assert_eq!(a.1, b.1, "per-step curves differ");
    // And a different seed gives different flights.
    let c = run_many(&s, 6, 12, &Plan::cpu(2), &|_| {}).unwrap();
    assert_ne!(ja, serde_json::to_string(&c.0).unwrap());
}

#[test]
fn trn_beats_vision_only_and_ins_over_rough_terrain_and_is_consistent() {
    // 50 runs of the paper's rough scenario (120 s flights), the baselines from the true
    // start (drift only, the harder comparison).
    let mut s = Scenario::load(Path::new("paper-rough")).unwrap();
    s.baselines.start = BaselineStart::Truth;
    let (sum, curves, _) = run_many(&s, 50, 3, &Plan::cpu(0), &|_| {}).unwrap();
    let (trn, vo, ins) = (
        &sum.methods["trn"],
        &sum.methods["vision_only"],
        &sum.methods["ins"],
    );
    eprintln!(
        "paper-rough 50 runs: TRN RMS {:.1} CEP {:.1} R95 {:.1}; VO RMS {:.1} CEP {:.1}; INS RMS {:.1} CEP {:.1}; NEES {:.2}; PCRB {:.1}",
        trn.rms_m, trn.cep_m, trn.r95_m, vo.rms_m, vo.cep_m, ins.rms_m, ins.cep_m, sum.trn_mean_nees_converged, sum.pcrb_rms_m
    );
    assert!(trn.rms_m < ins.rms_m && trn.cep_m < ins.cep_m);
    // Vision-only from the true start drifts about a metre in 120 s over this map (each
    // feature's depth from the DEM, the attitude from the gyros), so the TRN, which
    // starts from a fix 100 m off, beats it from the same fix (the README's
    // comparison); from the truth its RMS over the flight holds the convergence from
    // the fix, and at the end it must be within a metre of the drift-only VO.
    assert!(trn.cep_m < vo.cep_m + 1.0, "TRN {trn:?} vs VO {vo:?}");
    let mut f = s.clone();
    f.baselines.start = BaselineStart::Fix;
    let (fsum, _, _) = run_many(&f, 50, 3, &Plan::cpu(0), &|_| {}).unwrap();
    let (ftrn, fvo) = (&fsum.methods["trn"], &fsum.methods["vision_only"]);
    assert!(
        ftrn.rms_m < fvo.rms_m && ftrn.cep_m < fvo.cep_m,
        "{ftrn:?} vs {fvo:?}"
    );
    // The paper's rough-terrain result is RMS 25 m, CEP 7 m.
    assert!(trn.rms_m <= 25.0 && trn.cep_m <= 7.0, "{trn:?}");
    assert!(trn.divergence_rate <= 0.04);
    // Mean of 50 χ²(2) draws: 2 ± 0.28 for a consistent filter.
    assert!(
        (0.6..3.0).contains(&sum.trn_mean_nees_converged),
        "NEES {}",
        sum.trn_mean_nees_converged
    );
    // Without the odometry floor and the grid's spacing²/12 the bound is lower, and
    // the TRN, whose VO also errs by the relief's parallax, stays above it.
    assert!(sum.pcrb_sensor_rms_m < sum.pcrb_rms_m);
    assert!(
        trn.rms_m > sum.pcrb_sensor_rms_m,
        "{trn:?} vs {}",
        sum.pcrb_sensor_rms_m
    );
    // INS drifts: its RMS at the end is several times its RMS at 20 s.
    assert!(curves.last().unwrap().ins_rms_m > 5.0 * curves[20].ins_rms_m);
    assert_eq!(sum.runs, 50);
    assert_eq!(curves.len(), sum.steps_per_run);
}

#[test]
fn the_chained_vo_is_consistent_with_the_floor_of_its_correlated_error() {
    // The paper's chained VO errs by a slowly varying bias (README, "The paper's VO").
    // The scenario's 17 m floor is the peak white-equivalent σ of that bias, and holds
    // the filter consistent; a 6 m floor (the per-step σ and a little) leaves it
    // over-confident (NEES 17 over 1000 runs).
    let s = Scenario::load(Path::new("scenarios/paper-rough-chained.toml")).unwrap();
    assert_eq!(s.filter.noise.odometry_sigma, 17.0);
    let (sum, _, _) = run_many(&s, 40, 5, &Plan::cpu(0), &|_| {}).unwrap();
    let mut low = s.clone();
    low.filter.noise.odometry_sigma = 6.0;
    let (lsum, _, _) = run_many(&low, 40, 5, &Plan::cpu(0), &|_| {}).unwrap();
    let (nees, lnees) = (sum.trn_mean_nees_converged, lsum.trn_mean_nees_converged);
    eprintln!(
        "paper-rough-chained 40 runs: 17 m floor NEES {nees:.2} RMS {:.1}; 6 m floor NEES {lnees:.2} RMS {:.1}",
        sum.methods["trn"].rms_m, lsum.methods["trn"].rms_m
    );
    // Mean of 40 χ²(2) draws: 2 ± 0.32 for a consistent filter; the runs share the
    // terrain's bias, so allow more.
    assert!((1.0..3.5).contains(&nees), "NEES {nees}");
    assert!(lnees > 6.0, "NEES with the 6 m floor {lnees}");
    assert!(sum.methods["trn"].rms_m < lsum.methods["trn"].rms_m);
    assert_eq!(sum.methods["trn"].divergence_rate, 0.0);
}

#[test]
fn baselines_start_at_the_initial_fix_or_at_the_truth() {
    let mut s = short("paper-smooth", 20.0);
    let terrain = s.terrain().unwrap();
    let fix = simulate(&s, &terrain, 5).unwrap();
    s.baselines.start = BaselineStart::Truth;
    let truth = simulate(&s, &terrain, 5).unwrap();
    // The same sensors and the same drawn fix either way.
    assert_eq!(fix.prior_mean, truth.prior_mean);
    assert_eq!(fix.log, truth.log);
    let off = [
        fix.prior_mean[0] - fix.truth[0][0],
        fix.prior_mean[1] - fix.truth[0][1],
    ];
    assert!(off[0].hypot(off[1]) > 1.0, "the fix has an error: {off:?}");
    // From the fix, both baselines carry its error; from the truth, only their drift.
    assert_eq!(fix.vo[0], fix.prior_mean);
    assert_eq!(truth.vo[0], truth.truth[0]);
    for k in 0..fix.truth.len() {
        for (a, b) in [(fix.vo[k], truth.vo[k]), (fix.ins[k], truth.ins[k])] {
            assert!((a[0] - b[0] - off[0]).abs() < 1e-9 && (a[1] - b[1] - off[1]).abs() < 1e-9);
        }
    }
    assert!(
        (truth.ins[0][0] - truth.truth[0][0]).hypot(truth.ins[0][1] - truth.truth[0][1]) < 1e-6
    );
}

#[test]
fn trn_beats_baselines_from_the_same_fix_over_smooth_terrain() {
    // Over the smooth preset the terrain barely informs the filter (its PCRB is ~100 m),
    // yet from the same initial fix the TRN still removes part of the fix's error, which
    // dead reckoning cannot.
    let s = Scenario::load(Path::new("paper-smooth")).unwrap();
    assert_eq!(s.baselines.start, BaselineStart::Fix);
    let (sum, _, _) = run_many(&s, 50, 3, &Plan::cpu(0), &|_| {}).unwrap();
    let (trn, vo, ins) = (
        &sum.methods["trn"],
        &sum.methods["vision_only"],
        &sum.methods["ins"],
    );
    eprintln!(
        "paper-smooth 50 runs: TRN RMS {:.1} CEP {:.1}; VO RMS {:.1} CEP {:.1}; INS RMS {:.1} CEP {:.1}; PCRB {:.1}",
        trn.rms_m, trn.cep_m, vo.rms_m, vo.cep_m, ins.rms_m, ins.cep_m, sum.pcrb_rms_m
    );
    assert!(trn.rms_m < 0.85 * vo.rms_m && trn.rms_m < 0.85 * ins.rms_m);
    assert!(trn.cep_m < vo.cep_m && trn.cep_m < ins.cep_m);
    // The filter works at its bound: within 25 % of the PCRB.
    assert!(
        (trn.rms_m / sum.pcrb_rms_m - 1.0).abs() < 0.25,
        "{trn:?} vs PCRB {}",
        sum.pcrb_rms_m
    );
}

#[test]
fn simulate_then_replay_reproduces_the_in_process_filter() {
    let dir = common::scratch("simulate_replay");
    let log = dir.join("flight.csv");
    let o = vtrn(&[
        "simulate",
        "paper-rough",
        "--seed",
        "5",
        "--out",
        log.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg = dir.join("flight.filter.toml");
    let dem = dir.join("flight.dem.tif");
    assert!(cfg.is_file() && dem.is_file());
    let est = dir.join("est.csv");
    let o = common::vtrn_replay("cpu", &dem, &log, &cfg, &est);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The same flight in process.
    let s = Scenario::load(Path::new("paper-rough")).unwrap();
    let t = s.terrain().unwrap();
    let e = vtrn::sim::montecarlo::run_one(&s, &t, 5, 0, BackendKind::Cpu, None)
        .unwrap()
        .estimates;
    let text = std::fs::read_to_string(&est).unwrap();
    let last: Vec<f64> = text
        .lines()
        .last()
        .unwrap()
        .split(',')
        .take(3)
        .map(|v| v.parse().unwrap())
        .collect();
    let m = e.last().unwrap().moments.mean;
    assert!(
        (last[1] - m[0]).abs() < 1e-3 && (last[2] - m[1]).abs() < 1e-3,
        "{last:?} vs {m:?}"
    );
}

#[test]
fn run_default_writes_table_csv_and_plots() {
    let dir = common::scratch("run_default");
    let o = vtrn(&["run", "--backend", "cpu", "--out", dir.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for name in ["pure INS", "vision only", "TRN"] {
        assert!(out.contains(name), "{out}");
    }
    assert!(
        out.contains("initial fix") && out.contains("start from the fix too"),
        "{out}"
    );
    for f in vtrn::report::flight::OUTPUT_FILES {
        let p = dir.join(f);
        let text = std::fs::read_to_string(&p).unwrap();
        if f.ends_with(".svg") {
            assert!(
                text.starts_with("<svg") && text.trim_end().ends_with("</svg>"),
                "{f}"
            );
            assert!(
                text.contains("<polyline") || text.contains("<path") || text.contains("<line"),
                "{f}"
            );
        } else {
            assert!(text.lines().count() > 100, "{f}");
        }
    }
}

#[test]
fn montecarlo_cli_writes_summary() {
    let dir = common::scratch("mc_cli");
    let scn = dir.join("short.toml");
    let text = vtrn::sim::scenario::BUILTIN[0]
        .1
        .replace("duration_s = 120.0", "duration_s = 20.0");
    std::fs::write(&scn, text).unwrap();
    let o = vtrn(&[
        "montecarlo",
        scn.to_str().unwrap(),
        "--runs",
        "4",
        "--jobs",
        "2",
        "--backend",
        "cpu",
        "--out",
        dir.join("mc").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("mc/summary.json")).unwrap())
            .unwrap();
    assert_eq!(j["runs"], 4);
    for m in ["trn", "vision_only", "ins"] {
        for k in ["rms_m", "cep_m", "r95_m", "divergence_rate"] {
            assert!(j["methods"][m][k].is_number(), "{m}.{k}");
        }
        assert_eq!(
            j["methods"][m]["terminal_mean_m"].as_array().unwrap().len(),
            2
        );
    }
    assert!(j["pcrb_rms_m"].as_f64().unwrap() > 0.0);
    for k in [
        "pcrb_terminal_m",
        "pcrb_sensor_rms_m",
        "pcrb_sensor_terminal_m",
    ] {
        assert!(j[k].as_f64().unwrap() > 0.0, "{k}");
    }
    assert!(j["trn_mean_nees"].is_number());
    let rms = std::fs::read_to_string(dir.join("mc/rms.csv")).unwrap();
    assert!(
        rms.starts_with("t,trn_rms_m,vision_only_rms_m,ins_rms_m,pcrb_rms_m,pcrb_sensor_rms_m\n")
    );
    // The last row's bound is the summary's terminal bound (4 runs, 4 decimals).
    let last: Vec<f64> = rms
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!((last[4] - j["pcrb_terminal_m"].as_f64().unwrap()).abs() < 1e-3);
    assert!((last[5] - j["pcrb_sensor_terminal_m"].as_f64().unwrap()).abs() < 1e-3);
    assert!(
        dir.join("mc/rms_vs_time.svg").is_file() && dir.join("mc/terminal_scatter.svg").is_file()
    );
    // A bad scenario names its key and writes nothing.
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        "[terrain]\npreset = \"rough\"\n[camera]\nrate_hz = -1\n",
    )
    .unwrap();
    let o = vtrn(&[
        "montecarlo",
        bad.to_str().unwrap(),
        "--out",
        dir.join("bad").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("camera.rate_hz"));
    assert!(!dir.join("bad").exists());
}

#[test]
fn real_terrain_scenarios_load() {
    let Some(_) = common::data_file("N47E009.hgt") else {
        return;
    };
    let data = common::data_dir();
    for name in ["santis-rough", "rhine-smooth", "swabia-gentle"] {
        let p = common::root()
            .join("scenarios")
            .join(format!("{name}.toml"));
        let text = std::fs::read_to_string(&p)
            .unwrap()
            .replace("data:", &format!("{}/", data.display()));
        let s = Scenario::parse(&text, &p).unwrap();
        let t = s.terrain().unwrap();
        let st = t.dem.stats();
        eprintln!(
            "{name}: std {:.1} m, slope {:.2}°",
            st.std_m, st.mean_slope_deg
        );
        if name == "santis-rough" {
            assert!(st.std_m > 200.0 && st.mean_slope_deg > 15.0);
        } else if name == "swabia-gentle" {
            assert!((30.0..80.0).contains(&st.std_m) && (2.0..8.0).contains(&st.mean_slope_deg));
        } else {
            assert!(st.std_m < 30.0 && st.mean_slope_deg < 2.0);
        }
        let f = vtrn::sim::flight::simulate(&s, &t, 1).unwrap();
        assert_eq!(f.truth.len(), 121);
    }
}

#[test]
fn run_over_real_terrain_writes_geojson_tracks() {
    let Some(_) = common::data_file("N47E009.hgt") else {
        return;
    };
    let dir = common::scratch("run_geojson");
    let p = common::root().join("scenarios/santis-rough.toml");
    let o = Command::new(common::vtrn_bin())
        .args(["run", s(&p), "--backend", "cpu", "--out", s(&dir)])
        .env("VTRN_DATA_DIR", common::data_dir())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("tracks.geojson")).unwrap())
            .unwrap();
    assert_eq!(j["type"], "FeatureCollection");
    let names: Vec<&str> = j["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["properties"]["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["true", "pure INS", "vision only", "TRN"]);
    // The true track is flown north across the Säntis window centred on 47.25 N 9.34 E.
    let c = j["features"][0]["geometry"]["coordinates"]
        .as_array()
        .unwrap();
    assert_eq!(c.len(), 121);
    let (lon0, lat0) = (c[0][0].as_f64().unwrap(), c[0][1].as_f64().unwrap());
    let lat1 = c[120][1].as_f64().unwrap();
    assert!((lon0 - 9.34).abs() < 0.01, "{lon0}");
    assert!(
        (lat0 - (47.25 - 1800.0 / 111_200.0)).abs() < 0.002,
        "{lat0}"
    );
    assert!(lat1 > lat0 + 0.03, "{lat1}");
    // Synthetic terrain has no geographic frame: no GeoJSON.
    let dir2 = common::scratch("run_no_geojson");
    let o = vtrn(&["run", "--backend", "cpu", "--out", s(&dir2)]);
    assert!(o.status.success());
    assert!(!dir2.join("tracks.geojson").exists());
}

#[test]
fn scenario_range_errors_name_the_file_and_key_and_print_huge_values_briefly() {
    let p = std::path::Path::new("odd.toml");
    let e = Scenario::parse("[terrain]\npreset = \"rough\"\n[ins]\nrate_hz = 1e308\n", p)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("odd.toml") && e.contains("ins.rate_hz") && e.contains("1e308"),
        "{e}"
    );
    assert!(e.len() < 200, "{e}");
    // The lower bounds refuse tiny positive values: a 1e-300 rate, cell or altimeter σ.
    for (table, key) in [
        ("camera", "rate_hz"),
        ("terrain", "cell_m"),
        ("altimeter", "sigma_m"),
    ] {
        let text = if table == "terrain" {
            "[terrain]\npreset = \"rough\"\ncell_m = 1e-300\n".to_string()
        } else {
            format!("[terrain]\npreset = \"rough\"\n[{table}]\n{key} = 1e-300\n")
        };
        let e = Scenario::parse(&text, p).unwrap_err().to_string();
        assert!(e.contains(&format!("{table}.{key}")), "{e}");
    }
    // DEM depths need both frames' attitudes: with the chained homography attitude the
    // scenario is refused, naming the key and the fix.
    let text = "[terrain]\npreset = \"rough\"\n[camera]\nscale = \"depth\"\n[attitude]\nsource = \"homography\"\n";
    let e = Scenario::parse(text, p).unwrap_err().to_string();
    assert!(e.contains("camera.scale") && e.contains("ahrs"), "{e}");
    let ok = text.replace("\"homography\"", "\"ahrs\"");
    assert!(Scenario::parse(&ok, p).is_ok());
}
