//! The `vtrn terrain` commands on the real DEMs and on a corrupted file.

use crate::common::{self, s, vtrn};
use std::process::Command;

/// Runs `vtrn terrain info <p> --json`, asserts success and returns the JSON.
fn info_json(p: &std::path::Path) -> serde_json::Value {
    let out = vtrn(&["terrain", "info", s(p), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

#[test]
fn info_json_on_hgt() {
    let Some(p) = common::data_file("N47E009.hgt") else {
        return;
    };
    let v = info_json(&p);
    assert_eq!(v["rows"], 1201);
    assert_eq!(v["cols"], 1201);
    assert_eq!(v["crs"], "Geographic");
    assert_eq!(v["format"], "SRTM HGT");
    assert_eq!(v["vertical_datum"], "EGM96");
    assert_eq!(v["first_post"][0], 9.0);
    assert_eq!(v["first_post"][1], 48.0);
    assert_eq!(v["stats"]["max_m"], 2937.0);
    assert_eq!(v["stats"]["void_fraction"], 0.0);
}

#[test]
fn info_json_on_dted() {
    let Some(p) = common::data_file("n00_e006_3arc_v2.dt1") else {
        return;
    };
    let v = info_json(&p);
    assert_eq!(v["format"], "DTED1");
    assert_eq!(v["crs"], "Geographic");
    assert_eq!(
        (v["rows"].as_u64(), v["cols"].as_u64()),
        (Some(1201), Some(1201))
    );
    let vf = v["stats"]["void_fraction"].as_f64().unwrap();
    assert!((vf - 4072.0 / (1201.0 * 1201.0)).abs() < 1e-12, "{vf}");
}

#[test]
fn sample_on_hgt() {
    let Some(p) = common::data_file("N47E009.hgt") else {
        return;
    };
    let out = vtrn(&["terrain", "sample", s(&p), "47.25,9.34"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 1, "{text}");
    let h: f64 = lines[0].parse().expect("a number");
    assert!(
        h.is_finite() && (1000.0..2600.0).contains(&h),
        "Säntis area: {h}"
    );
    // A point off the map is an error (it printed `nan` before), nothing on stdout.
    let out = vtrn(&["terrain", "sample", s(&p), "47.25,9.34", "0,0"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(out.stdout.is_empty());
    assert!(String::from_utf8_lossy(&out.stderr).contains("`0,0` lies outside"));
}

#[test]
fn corrupted_file_fails_with_one_line() {
    let dir = common::scratch("cli_corrupted");
    let p = dir.join("N47E009.hgt");
    std::fs::write(&p, vec![0u8; 12345]).unwrap();
    for args in [
        vec!["terrain", "info", s(&p)],
        vec!["terrain", "info", s(&p), "--json"],
        vec!["terrain", "sample", s(&p), "47.25,9.34"],
    ] {
        let out = vtrn(&args);
        assert!(!out.status.success(), "{args:?}");
        assert!(out.stdout.is_empty(), "{args:?}: nothing on stdout");
        let err = String::from_utf8(out.stderr).unwrap();
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(lines.len(), 1, "{err}");
        assert!(lines[0].starts_with("error:"), "{err}");
        assert!(lines[0].contains(s(&p)), "{err}");
        assert!(lines[0].contains("wrong size"), "{err}");
    }
    // A corrupted DTED too (bad UHL sentinel).
    let Some(src) = common::data_file("n00_e006_3arc_v2.dt1") else {
        return;
    };
    let mut b = std::fs::read(src).unwrap();
    b[0] = b'Z';
    let q = dir.join("bad.dt1");
    std::fs::write(&q, b).unwrap();
    let out = vtrn(&["terrain", "info", s(&q)]);
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with("error:") && err.contains(s(&q)) && err.contains("UHL"),
        "{err}"
    );
}

#[test]
fn generate_with_parameter_overrides() {
    let dir = common::scratch("cli_generate_overrides");
    let (a, b) = (dir.join("preset.asc"), dir.join("rougher.asc"));
    let base = [
        "terrain", "generate", "--preset", "smooth", "--size-m", "2000",
    ];
    let o = vtrn(&[&base[..], &["--out", s(&a)]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = vtrn(
        &[
            &base[..],
            &[
                "--hurst",
                "0.9",
                "--std-m",
                "40",
                "--base-m",
                "-20",
                "--out",
                s(&b),
            ],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("height std 40.0 m"));
    let (pa, pb) = (
        vtrn::terrain::io::open(&a).unwrap().stats(),
        vtrn::terrain::io::open(&b).unwrap().stats(),
    );
    assert!((pa.std_m - 22.0).abs() < 0.01 && (pb.std_m - 40.0).abs() < 0.01);
    assert!((pb.mean_m + 20.0).abs() < 0.01, "{}", pb.mean_m);
    assert!(
        pb.mean_slope_deg > 1.5 * pa.mean_slope_deg,
        "{} vs {}",
        pb.mean_slope_deg,
        pa.mean_slope_deg
    );
    // A value out of range: one error line naming the parameter, no file.
    let c = dir.join("bad.asc");
    let o = vtrn(&[&base[..], &["--hurst", "3", "--out", s(&c)]].concat());
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("Hurst") && err.contains("(0, 2]"), "{err}");
    assert!(!c.exists());
}

#[test]
fn closed_pipe_and_exit_codes() {
    // `vtrn terrain sample … | head -1`: the reader goes away after one line of ~180 kB
    // of output (more than a pipe holds): vtrn ends quietly, without a panic message.
    let dir = common::scratch("cli_closed_pipe");
    let dem = dir.join("dem.asc");
    let o = vtrn(&[
        "terrain",
        "generate",
        "--preset",
        "smooth",
        "--size-m",
        "2000",
        "--out",
        s(&dem),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let pts: Vec<String> = (0..20_000)
        .map(|i| format!("{},{}", i % 1000, 500))
        .collect();
    let mut child = Command::new(common::vtrn_bin())
        .args(["terrain", "sample", s(&dem)])
        .args(&pts)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run the vtrn binary");
    let mut first = String::new();
    {
        use std::io::BufRead;
        let mut r = std::io::BufReader::new(child.stdout.take().expect("piped"));
        r.read_line(&mut first).unwrap();
    } // the read end closes here
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(first.trim().parse::<f64>().is_ok(), "{first:?}");
    assert!(err.is_empty(), "stderr after a closed pipe: {err}");
    assert_ne!(out.status.code(), Some(101), "panicked");
    // A usage error exits 2, a runtime error 1.
    assert_eq!(vtrn(&["terrain", "sample"]).status.code(), Some(2));
    let missing = dir.join("missing.asc");
    assert_eq!(
        vtrn(&["terrain", "sample", s(&missing), "1,2"])
            .status
            .code(),
        Some(1)
    );
}

/// Western longitudes print as W, and the printed bounds sample.
#[test]
fn info_prints_hemispheres_and_its_bounds_sample() {
    let Some(p) = common::data_file("N38W029.hgt") else {
        return;
    };
    let out = vtrn(&["terrain", "info", s(&p)]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.starts_with("bounds (posts)"))
        .expect("a bounds line");
    assert!(
        line.contains("38.000000 N..39.000000 N") && line.contains("29.000000 W..28.000000 W"),
        "{line}"
    );
    assert!(!text.contains("-28") && !text.contains("-29"), "{text}");
    // The four corners as printed: each a height, not nan.
    let out = vtrn(&[
        "terrain",
        "sample",
        s(&p),
        "38,-29",
        "38,-28",
        "39,-29",
        "39,-28",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(text.lines().count(), 4);
    assert!(!text.contains("nan"), "{text}");
}
