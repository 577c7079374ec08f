//! What tripped a new user: outputs in missing directories and default output folders,
//! data paths, error messages that name the cause, replay's warnings about inputs that
//! do not belong together, a quiet successful run (and test run) on machines without
//! XDG_RUNTIME_DIR, the README's commands run as written, and plots that show what they
//! are about.

use crate::common::{self, s, stderr, vtrn_in};
use std::path::Path;
use std::process::{Command, Output};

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

/// A folder `bin/` under `dir` with `vtrn` in it (a link to the binary under test), for
/// shell lines that call `vtrn` by name as the README does.
fn vtrn_on_path(dir: &Path) -> std::ffi::OsString {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let link = bin.join("vtrn");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(common::vtrn_bin(), &link).unwrap();
    let mut path = bin.into_os_string();
    path.push(":");
    path.push(std::env::var_os("PATH").unwrap_or_default());
    path
}

/// The first ```` ```sh ```` block of the README after the line that starts with
/// `heading`.
fn readme_block(heading: &str) -> String {
    let text = std::fs::read_to_string(common::root().join("README.md")).unwrap();
    let at = text
        .lines()
        .position(|l| l.starts_with(heading))
        .unwrap_or_else(|| panic!("README has no line starting with {heading:?}"));
    let rest: Vec<&str> = text.lines().skip(at).collect();
    let start = rest.iter().position(|l| *l == "```sh").expect("a sh block") + 1;
    let len = rest[start..]
        .iter()
        .position(|l| *l == "```")
        .expect("its end");
    rest[start..start + len].join("\n")
}

/// Runs `script` with `sh -e` in `dir` as a user would from the repository's root:
/// `vtrn` on the PATH, `scenarios/` and `examples/` linked in, `VTRN_DATA_DIR` set.
fn run_readme_lines(dir: &Path, script: &str) -> Output {
    for d in ["scenarios", "examples"] {
        let _ = std::fs::remove_file(dir.join(d));
        std::os::unix::fs::symlink(common::root().join(d), dir.join(d)).unwrap();
    }
    Command::new("sh")
        .args(["-e", "-c", script])
        .current_dir(dir)
        .env("PATH", vtrn_on_path(dir))
        .env("VTRN_DATA_DIR", common::data_dir())
        .output()
        .expect("run sh")
}

#[test]
fn readme_short_session_runs_as_written() {
    let Some(_) = common::data_file("N47E009.hgt") else {
        return;
    };
    let dir = common::scratch("newcomer_readme_session");
    let script = readme_block("A short session");
    assert!(script.contains("vtrn montecarlo"), "{script}");
    let o = run_readme_lines(&dir, &script);
    assert!(o.status.success(), "{script}\n{}", stderr(&o));
    for f in [
        "out/rough.tif",
        "out/rough.png",
        "out/mc-rough/summary.json",
        "out/santis/log.csv",
        "out/santis/log.est.csv",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    // Everything it wrote is under out/ (bin, scenarios and examples are the test's).
    let mut top: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    top.sort();
    assert_eq!(top, ["bin", "examples", "out", "scenarios"]);
}

/// `examples/brighton/poses.csv` as derived from the data folder's `images.csv`
/// (examples/brighton/README.md): frame, t_s, rel_alt_m, the gimbal angles, gps_alt_m.
fn brighton_poses(images_csv: &str) -> String {
    let mut out = String::from("frame,t_s,agl_m,roll_deg,pitch_deg,yaw_deg,alt_m\n");
    for l in images_csv.lines().skip(1) {
        let r: Vec<&str> = l.split(',').collect();
        let row = [r[0], r[1], r[5], r[6], r[7], r[8], r[4]];
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

#[test]
fn readme_brighton_commands_run_as_written() {
    let Some(images) = common::data_file("brighton/images.csv") else {
        return;
    };
    let shipped = std::fs::read_to_string(common::root().join("examples/brighton/poses.csv"))
        .expect("examples/brighton/poses.csv ships with the repository");
    assert_eq!(
        shipped,
        brighton_poses(&std::fs::read_to_string(images).unwrap())
    );
    let dir = common::scratch("newcomer_readme_brighton");
    let script = readme_block("**Real frames: Brighton.**");
    let o = run_readme_lines(&dir, &script);
    assert!(o.status.success(), "{script}\n{}", stderr(&o));
    let vo = common::read_csv(&dir.join("out/brighton/vo.csv"));
    assert_eq!(vo.len(), 5);
    assert!(vo.iter().all(|r| r["status"] == "ok"), "{vo:?}");
    // One picture per pair: the 1000 × 562 working frame above a 96 px legend strip.
    let mut pngs: Vec<_> = std::fs::read_dir(dir.join("out/brighton/debug"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    pngs.sort();
    assert_eq!(pngs.len(), 5);
    let img = image::open(&pngs[0]).unwrap().to_rgb8();
    assert_eq!((img.width(), img.height()), (1000, 562 + 96));
    // The strip is dark with light text, unlike the frame.
    let strip_mean = (562..658)
        .flat_map(|y| (0..1000).map(move |x| (x, y)))
        .map(|(x, y)| img.get_pixel(x, y)[0] as f64)
        .sum::<f64>()
        / (96.0 * 1000.0);
    assert!(strip_mean < 60.0, "legend strip mean {strip_mean}");
}

#[test]
fn every_writing_command_has_a_default_out_and_help_says_what_is_required() {
    let dir = common::scratch("newcomer_defaults");
    let help = |args: &[&str]| {
        let o = vtrn_in(&dir, args);
        assert!(o.status.success());
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let h = help(&["montecarlo", "--help"]);
    let usage = h.lines().find(|l| l.starts_with("Usage:")).unwrap();
    assert_eq!(usage, "Usage: vtrn montecarlo [OPTIONS] <SCENARIO>", "{h}");
    assert!(
        h.contains("[default: out/montecarlo]") && h.contains("--runs <N>"),
        "{h}"
    );
    let h = help(&["terrain", "generate", "--help"]);
    for d in [
        "[default: 5000]",
        "[default: 90]",
        "[default: 1]",
        "[default: out/terrain/terrain.tif]",
    ] {
        assert!(h.contains(d), "{d}: {h}");
    }
    for (cmd, default) in [
        (&["simulate", "--help"][..], "out/simulate/log.csv"),
        (&["replay", "--help"], "out/replay/est.csv"),
        (&["vo", "--help"], "out/vo/vo.csv"),
        (&["nav", "--help"], "out/nav/est.csv"),
        (&["homography", "--help"], "out/homography/result.json"),
        (&["terrain", "render", "--help"], "out/terrain/map.png"),
        (&["run", "--help"], "out/run"),
    ] {
        assert!(
            help(cmd).contains(&format!("[default: {default}]")),
            "{cmd:?}"
        );
    }
    // The top-level help names the defaults, VTRN_DATA_DIR and data: paths.
    let h = help(&["--help"]);
    assert!(
        h.contains("VTRN_DATA_DIR") && h.contains("data:NAME") && h.contains("out/montecarlo"),
        "{h}"
    );
    // --backend's default per command, without the other command's.
    let b = help(&["bench", "--help"]);
    assert!(
        b.contains("[default: cpu]") && !b.contains("[default: auto]"),
        "{b}"
    );
    let r = help(&["run", "--help"]);
    assert!(
        r.contains("[default: auto]") && !r.contains("`vtrn bench`"),
        "{r}"
    );
    // With the defaults: montecarlo and simulate write under out/.
    let args: Vec<&str> = "montecarlo paper-rough --runs 2 --backend cpu"
        .split(' ')
        .collect();
    let o = vtrn_in(&dir, &args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.join("out/montecarlo/summary.json").is_file());
    let o = vtrn_in(&dir, &["simulate", "paper-rough"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.join("out/simulate/log.csv").is_file());
    let o = vtrn_in(
        &dir,
        &[
            "terrain", "generate", "--preset", "rough", "--cell-m", "500",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.join("out/terrain/terrain.tif").is_file());
}

#[test]
fn bad_run_counts_say_what_is_expected() {
    let dir = common::scratch("newcomer_runs");
    for bad in ["-1", "0", "x"] {
        let o = vtrn_in(&dir, &["montecarlo", "paper-rough", "--runs", bad]);
        assert_eq!(o.status.code(), Some(2), "{bad}");
        let e = stderr(&o);
        assert!(
            e.contains("expected a whole number, at least 1"),
            "{bad}: {e}"
        );
        assert!(!e.contains("'-- -1'"), "{e}");
    }
    assert!(!dir.join("out").exists());
}

#[test]
fn an_interrupted_montecarlo_leaves_no_folder() {
    let dir = common::scratch("newcomer_interrupted");
    let mut child = Command::new(common::vtrn_bin())
        .args([
            "montecarlo",
            "paper-rough",
            "--runs",
            "100000",
            "--backend",
            "cpu",
            "--out",
            "mc",
        ])
        .current_dir(&dir)
        .stderr(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    assert!(
        child.try_wait().unwrap().is_none(),
        "100000 runs ended within 1.5 s"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!dir.join("mc").exists());
}

#[test]
fn bench_json_keys_are_in_its_help() {
    let o = common::vtrn(&["bench", "--grid", "9", "--steps", "1", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let help = String::from_utf8_lossy(&common::vtrn(&["bench", "--help"]).stdout).into_owned();
    let mut keys: Vec<String> = j.as_object().unwrap().keys().cloned().collect();
    for nested in ["stages", "memory"] {
        if let Some(m) = j[nested].as_object() {
            keys.extend(m.keys().cloned());
        }
    }
    for k in keys {
        assert!(
            help.contains(&format!("\"{k}\"")),
            "key {k} not in bench --help"
        );
    }
}

#[test]
fn replay_warns_when_its_inputs_do_not_belong_together() {
    let dir = common::scratch("newcomer_replay_warn");
    let o = vtrn_in(&dir, &["simulate", "paper-rough", "--out", "log.csv"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let replay = |cfg: &str, log: &str| {
        let o = vtrn_in(
            &dir,
            &[
                "replay",
                "--backend",
                "cpu",
                "--dem",
                "log.dem.tif",
                "--log",
                log,
                "--config",
                cfg,
                "--out",
                "est.csv",
            ],
        );
        assert!(o.status.success(), "{}", stderr(&o));
        (String::from_utf8_lossy(&o.stdout).into_owned(), stderr(&o))
    };
    // Its own config: the summary counts the updates, no warning.
    let (out, err) = replay("log.filter.toml", "log.csv");
    assert!(
        out.contains("updates: 121 altimeter readings, 0 skipped"),
        "{out}"
    );
    assert!(!err.contains("warning:"), "{err}");
    // The prior moved 1.5 km east: the readings fit where the flight was.
    let cfg = std::fs::read_to_string(dir.join("log.filter.toml")).unwrap();
    let moved: String = cfg
        .lines()
        .map(|l| match l.strip_prefix("x = ") {
            Some(x) => format!("x = {}\n", x.parse::<f64>().unwrap() + 1500.0),
            None => format!("{l}\n"),
        })
        .collect();
    std::fs::write(dir.join("moved.toml"), moved).unwrap();
    let (out, err) = replay("moved.toml", "log.csv");
    let w = err
        .lines()
        .find(|l| l.starts_with("warning: the log's first 20 altimeter readings"))
        .unwrap_or_else(|| panic!("no fit warning: {err}"));
    // The best fit is where the flight started (the log's truth: 2520, 720 m).
    let at = w
        .split(" km away, at (")
        .nth(1)
        .expect("a place")
        .split(") m")
        .next()
        .unwrap();
    let (x, y) = at.split_once(", ").unwrap();
    let (x, y): (f64, f64) = (x.parse().unwrap(), y.parse().unwrap());
    assert!((x - 2520.0).hypot(y - 720.0) < 60.0, "{w}");
    assert!(out.contains("updates: 121 altimeter readings"), "{out}");
    // Times that do not step evenly.
    let log = std::fs::read_to_string(dir.join("log.csv")).unwrap();
    let uneven: String = log
        .lines()
        .enumerate()
        .map(|(k, l)| {
            if k <= 60 {
                return format!("{l}\n");
            }
            let (_, rest) = l.split_once(',').unwrap();
            format!("{},{rest}\n", 59 + 3 * (k - 60))
        })
        .collect();
    std::fs::write(dir.join("uneven.csv"), uneven).unwrap();
    let (_, err) = replay("log.filter.toml", "uneven.csv");
    assert!(
        err.contains("warning: the log's time step varies from 1.000 s to 3.000 s"),
        "{err}"
    );
}

/// An SRTM3 tile of zeros (1201 × 1201 big-endian i16) named for 47 N 9 E.
fn zero_hgt(dir: &Path) -> std::path::PathBuf {
    let p = dir.join("N47E009.hgt");
    std::fs::write(&p, vec![0u8; 1201 * 1201 * 2]).unwrap();
    p
}

#[test]
fn sampling_outside_the_dem_is_an_error_that_names_the_order() {
    let dir = common::scratch("newcomer_sample");
    let hgt = zero_hgt(&dir);
    let o = common::vtrn(&["terrain", "sample", s(&hgt), "47.25,9.34"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "0.000");
    // Longitude first: outside, with the order and the swapped point.
    let o = common::vtrn(&["terrain", "sample", s(&hgt), "47.25,9.34", "9.34,47.25"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(o.stdout.is_empty(), "nothing printed");
    let e = stderr(&o);
    assert!(
        e.contains("`9.34,47.25` lies outside")
            && e.contains("points are LAT,LON: did you mean 47.25,9.34?")
            && e.lines().count() == 1,
        "{e}"
    );
    // Projected: X,Y named.
    let o = vtrn_in(
        &dir,
        &[
            "terrain", "generate", "--preset", "rough", "--cell-m", "500", "--out", "t.asc",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&vtrn_in(&dir, &["terrain", "sample", "t.asc", "1e7,0"]));
    assert!(e.contains("lies outside") && e.contains("X,Y"), "{e}");
}

#[test]
fn a_scenario_name_points_at_the_scenario_files() {
    let dir = common::scratch("newcomer_scenario_hint");
    std::os::unix::fs::symlink(common::root().join("scenarios"), dir.join("scenarios")).unwrap();
    let o = vtrn_in(&dir, &["run", "santis-rough"]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("did you mean scenarios/santis-rough.toml?") && e.lines().count() == 1,
        "{e}"
    );
    let e = stderr(&vtrn_in(&dir, &["run", "santis"]));
    assert!(
        e.contains("scenarios/ has ") && e.contains("santis-rough.toml"),
        "{e}"
    );
}

#[test]
fn an_empty_data_dir_counts_as_unset() {
    let dir = common::scratch("newcomer_empty_data_dir");
    std::fs::create_dir_all(dir.join("scn")).unwrap();
    std::fs::write(
        dir.join("scn/x.toml"),
        "name = \"x\"\n[terrain]\nfile = \"data:N47E009.hgt\"\ncenter_lat = 47.25\ncenter_lon = 9.34\n",
    )
    .unwrap();
    let o = Command::new(common::vtrn_bin())
        .args(["run", "scn/x.toml", "--backend", "cpu"])
        .env("VTRN_DATA_DIR", "")
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("../shared/data/N47E009.hgt") && !e.contains("(from VTRN_DATA_DIR)"),
        "{e}"
    );
}

#[test]
fn one_line_errors_stay_one_line_after_backend_selection() {
    // `auto` may find only a software adapter and warn; the warning waits for success,
    // so the error after it is the only line.
    let dir = common::scratch("newcomer_one_line");
    std::fs::write(
        dir.join("x.toml"),
        "name = \"x\"\n[terrain]\nfile = \"missing.hgt\"\n",
    )
    .unwrap();
    let o = vtrn_in(&dir, &["run", "x.toml"]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.lines().count() == 1 && e.starts_with("error: "), "{e}");
}

#[test]
fn rendered_scenarios_say_so_and_have_their_own_descriptions() {
    let desc = |f: &str| {
        let t = std::fs::read_to_string(common::root().join("scenarios").join(f)).unwrap();
        t.lines()
            .find(|l| l.starts_with("description"))
            .unwrap()
            .to_string()
    };
    for (render, points) in [
        ("paper-rough-render.toml", "paper-rough.toml"),
        ("santis-rough-render.toml", "santis-rough.toml"),
    ] {
        assert_ne!(desc(render), desc(points));
        assert!(desc(render).contains("rendered"), "{}", desc(render));
    }
    // A 3-frame rendered flight announces its rendering on stderr before the table.
    let dir = common::scratch("newcomer_render_notice");
    let t =
        std::fs::read_to_string(common::root().join("scenarios/paper-rough-render.toml")).unwrap();
    std::fs::write(
        dir.join("r.toml"),
        t.replace("duration_s = 120.0", "duration_s = 2.0"),
    )
    .unwrap();
    let o = vtrn_in(&dir, &["run", "r.toml", "--backend", "cpu"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("rendering 3 camera frames of 640 × 480 px"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn the_test_process_gets_a_private_runtime_dir() {
    // In this process: the library sets it before its first wgpu instance.
    let _ = vtrn::pmf::backend::gpu::adapters();
    let d = std::env::var_os("XDG_RUNTIME_DIR").expect("set");
    assert!(Path::new(&d).is_dir());
    // A GPU test run without it (the way `cargo test` runs on a headless machine)
    // prints no Mesa complaint.
    let o = Command::new(std::env::current_exe().unwrap())
        .args([
            "gpu::gpu_underflow_fallback_and_collapse",
            "--exact",
            "--nocapture",
        ])
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let all = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
    assert!(all.contains("1 passed"), "{all}");
    assert!(!all.contains("XDG_RUNTIME_DIR is invalid"), "{all}");
}

/// The `<text …>` elements of an SVG from plotters: (the opening tag, the text).
fn svg_texts(svg: &str) -> Vec<(String, String)> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let (tag, rest) = t.split_once('>')?;
            let (text, _) = rest.split_once("</text>")?;
            Some((tag.to_string(), text.trim().to_string()))
        })
        .collect()
}

#[test]
fn plots_show_what_they_are_about() {
    let dir = common::scratch("newcomer_plots");
    let o = vtrn_in(&dir, &["run", "--backend", "cpu", "--out", "run"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("horizontal_error.svg"));
    let texts = |p: &str| svg_texts(&std::fs::read_to_string(dir.join(p)).unwrap());
    let has = |t: &[(String, String)], s: &str| t.iter().any(|(_, x)| x == s);
    // The radial error on a log axis (1-2-5 ticks), under its own name.
    let h = texts("run/horizontal_error.svg");
    assert!(
        h.iter().any(|(_, x)| x.starts_with("horizontal error")),
        "{h:?}"
    );
    assert!(!h.iter().any(|(_, x)| x.contains("range error")));
    for t in ["1", "2", "5", "10", "100"] {
        assert!(has(&h, t), "tick {t}: {h:?}");
    }
    // The map's axes are labelled at their edges (the rough map: ±2.52 km).
    let m = texts("run/map.svg");
    assert!(has(&m, "-2.52") && has(&m, "2.52"), "{m:?}");
    let o = vtrn_in(
        &dir,
        &[
            "montecarlo",
            "paper-rough",
            "--runs",
            "3",
            "--backend",
            "cpu",
            "--out",
            "mc",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(has(&texts("mc/rms_vs_time.svg"), "100"));
    // The scatter's legend lies below the 640 px plot.
    let sc = texts("mc/terminal_scatter.svg");
    let (tag, _) = sc
        .iter()
        .find(|(_, x)| x.starts_with("CEP "))
        .expect("CEP legend");
    let y: f64 = tag
        .split("y=\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(y > 640.0, "{tag}");
}
