//! What tripped a new user: outputs in missing directories, data paths, error messages
//! that name the cause, and a quiet successful run on machines without XDG_RUNTIME_DIR.

use crate::common::{self, s, stderr, vtrn_in};
use std::process::Command;

#[test]
fn outputs_go_into_new_directories_and_the_replay_command_works() {
    let dir = common::scratch("newcomer_outputs");
    // simulate into a directory that does not exist yet: created, all three files named.
    let o = vtrn_in(
        &dir,
        &["simulate", "paper-rough", "--out", "new/sub/log.csv"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    for f in [
        "new/sub/log.csv",
        "new/sub/log.filter.toml",
        "new/sub/log.dem.tif",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
        assert!(out.contains(f), "{f} not in: {out}");
    }
    // The printed replay command writes beside the log, not into the working directory.
    let cmd = out
        .lines()
        .find_map(|l| l.strip_prefix("replay it: vtrn "))
        .expect("a replay line");
    assert!(cmd.contains("--out new/sub/log.est.csv"), "{cmd}");
    let args: Vec<&str> = cmd.split_whitespace().chain(["--backend", "cpu"]).collect();
    let o = vtrn_in(&dir, &args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.join("new/sub/log.est.csv").is_file());
    // terrain generate into a missing directory.
    let o = vtrn_in(
        &dir,
        &[
            "terrain", "generate", "--preset", "rough", "--size-m", "1000", "--out", "t/x.asc",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("990 m × 990 m"));
    // --out naming a file: said so, nothing computed.
    std::fs::write(dir.join("file.txt"), b"x").unwrap();
    let o = vtrn_in(&dir, &["run", "--backend", "cpu", "--out", "file.txt"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("file.txt exists and is not a directory"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn errors_name_the_cause() {
    let dir = common::scratch("newcomer_errors");
    // A misspelt built-in scenario lists the built-in names.
    let o = vtrn_in(&dir, &["run", "paper-rought"]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("paper-rough, paper-smooth") && e.lines().count() == 1,
        "{e}"
    );
    // Both preset and file; an unknown key.
    let both = dir.join("both.toml");
    std::fs::write(&both, "[terrain]\npreset = \"rough\"\nfile = \"x.hgt\"\n").unwrap();
    let e = stderr(&vtrn_in(&dir, &["run", s(&both)]));
    assert!(e.contains("not both"), "{e}");
    let unknown = dir.join("unknown.toml");
    std::fs::write(&unknown, "[terrain]\npreset = \"rough\"\nbogus = 1\n").unwrap();
    let e = stderr(&vtrn_in(&dir, &["run", s(&unknown)]));
    assert!(
        e.contains("unknown key `bogus`") && e.contains("line 3"),
        "{e}"
    );
    // bench --steps 0.
    let e = stderr(&vtrn_in(&dir, &["bench", "--grid", "9", "--steps", "0"]));
    assert!(e.contains("--steps"), "{e}");
}

#[test]
fn data_paths_resolve_from_any_working_directory() {
    let Some(_) = common::data_file("N47E009.hgt") else {
        return;
    };
    let scn = common::root().join("scenarios/santis-rough.toml");
    let cwd = std::env::temp_dir();
    // VTRN_DATA_DIR wrong: the error says where it looked and names the variable.
    let o = Command::new(common::vtrn_bin())
        .args(["run", s(&scn), "--backend", "cpu", "--out"])
        .arg(common::scratch("newcomer_data_bad"))
        .env("VTRN_DATA_DIR", "/nonexistent-vtrn-data")
        .current_dir(&cwd)
        .output()
        .unwrap();
    let e = stderr(&o);
    assert!(
        e.contains("/nonexistent-vtrn-data/N47E009.hgt") && e.contains("VTRN_DATA_DIR"),
        "{e}"
    );
    // Unset: found beside the repository the scenario lives in, from another directory
    // (this checkout sits beside shared/, as the default expects).
    if common::data_dir() != common::root().join("../shared/data") {
        eprintln!(
            "SKIP (second half): the data are not beside the checkout, so only VTRN_DATA_DIR can find them"
        );
        return;
    }
    let o = Command::new(common::vtrn_bin())
        .args(["run", s(&scn), "--backend", "cpu", "--out"])
        .arg(common::scratch("newcomer_data_ok"))
        .env_remove("VTRN_DATA_DIR")
        .current_dir(&cwd)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn replay_refuses_a_prior_off_the_map_and_a_frame_on_a_projected_dem() {
    let dir = common::scratch("newcomer_replay");
    let o = vtrn_in(&dir, &["simulate", "paper-rough", "--out", "log.csv"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let cfg = std::fs::read_to_string(dir.join("log.filter.toml")).unwrap();
    let base = [
        "replay",
        "--dem",
        "log.dem.tif",
        "--log",
        "log.csv",
        "--out",
        "est.csv",
    ];
    let run = |name: &str, text: String| {
        std::fs::write(dir.join(name), text).unwrap();
        let o = vtrn_in(
            &dir,
            &[&base[..], &["--backend", "cpu", "--config", name]].concat(),
        );
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        assert!(!dir.join("est.csv").exists());
        stderr(&o)
    };
    let far = cfg
        .lines()
        .map(|l| {
            if l.starts_with("x = ") {
                "x = 1e7".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let e = run("far.toml", far);
    assert!(
        e.contains("far.toml key `prior`") && e.contains("outside the DEM"),
        "{e}"
    );
    let e = run(
        "frame.toml",
        format!("{cfg}\n[frame]\norigin_lat = 47.0\norigin_lon = 9.0\n"),
    );
    assert!(e.contains("key `frame`") && e.contains("projected"), "{e}");
}

#[test]
fn no_mesa_runtime_dir_complaint_on_a_successful_run() {
    // Any command that looks for GPU adapters, run without XDG_RUNTIME_DIR.
    let o = Command::new(common::vtrn_bin())
        .arg("devices")
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .unwrap();
    assert!(!stderr(&o).contains("XDG_RUNTIME_DIR"), "{}", stderr(&o));
}

#[test]
fn short_flight_prints_n_a_not_nan() {
    // A flight of 8 s has no steps after the 10 s transient the RMS leaves out.
    let dir = common::scratch("newcomer_short");
    std::fs::write(
        dir.join("short.toml"),
        "name = \"short\"\n[terrain]\npreset = \"rough\"\n[trajectory]\nduration_s = 8.0\n",
    )
    .unwrap();
    let o = vtrn_in(
        &dir,
        &["run", "short.toml", "--backend", "cpu", "--out", "o"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let trn = out
        .lines()
        .find(|l| l.starts_with("TRN "))
        .expect("TRN row");
    assert!(
        trn.trim_end().ends_with("n/a") && !out.contains("NaN"),
        "{out}"
    );
}
