//! `vtrn nav`: frames + telemetry + DEM from disk through the navigator, against the
//! same navigator fed the simulator's frames from memory, and its bad-input policy.

use crate::common::{read_csv, s, scratch, stderr, vtrn};
use std::path::{Path, PathBuf};
use vtrn::nav::offline::navigate;
use vtrn::nav::{NavOptions, Navigator, Telemetry};
use vtrn::pmf::backend::cpu::CpuBackend;
use vtrn::pmf::FilterFile;
use vtrn::sim::flight::run_seed;
use vtrn::sim::run_camera::RunCamera;
use vtrn::sim::scenario::Scenario;
use vtrn::vision::camera_file::CameraModel;

/// A 6 s rendered flight over the rough preset with a noisy AHRS (0.01° per frame),
/// simulated with `--seed 3 --frames`: (the folder, the scenario file).
fn simulated(test: &str) -> (PathBuf, PathBuf) {
    let out = scratch(test);
    let scn = out.join("short.toml");
    std::fs::write(
        &scn,
        "name = \"short\"\n[terrain]\npreset = \"rough\"\nseed = 7\n[trajectory]\nduration_s = 6.0\n\
         [camera]\nmodel = \"render\"\nscale = \"depth\"\n[attitude]\nsource = \"ahrs\"\nahrs_sigma_deg = 0.01\n",
    )
    .unwrap();
    let o = vtrn(&[
        "simulate",
        s(&scn),
        "--seed",
        "3",
        "--out",
        s(&out.join("log.csv")),
        "--frames",
        s(&out.join("frames")),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let printed = String::from_utf8_lossy(&o.stdout);
    assert!(
        printed.contains("vtrn nav --dem"),
        "simulate prints the nav command: {printed}"
    );
    (out, scn)
}

/// `vtrn nav` over the folder `dir` (as `simulated` wrote it) with `extra` arguments,
/// writing `out`.
fn nav(dir: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let (dem, cam, cfg, tel, frames) = (
        dir.join("log.dem.tif"),
        dir.join("log.camera.toml"),
        dir.join("log.filter.toml"),
        dir.join("log.telemetry.csv"),
        dir.join("frames"),
    );
    let mut args = vec![
        "nav",
        "--dem",
        s(&dem),
        "--camera",
        s(&cam),
        "--config",
        s(&cfg),
        "--frames",
        s(&frames),
        "--telemetry",
        s(&tel),
        "--ahrs-sigma-deg",
        "0.01",
        "--backend",
        "cpu",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    vtrn(&args)
}

/// From disk and from memory the navigator gives the same estimates: the frames, the
/// camera file, the filter file and the telemetry that `vtrn simulate --frames` wrote,
/// read back by `vtrn nav`, against the simulator's rendered frames handed to the same
/// navigator in memory (the PNGs hold the rendered 8-bit values exactly, so the two
/// agree to the CSV's 4 decimals); every step is a terrain-depth VO step and ok, and
/// the truth column is there; `--map` draws the track over the terrain.
#[test]
fn nav_from_disk_equals_the_navigator_in_memory() {
    let (dir, scn_path) = simulated("nav-disk-memory");
    let (out, map) = (dir.join("nav.csv"), dir.join("plots/nav-map.svg"));
    let o = nav(&dir, &out, &["--map", s(&map)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let svg = std::fs::read_to_string(&map).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.contains("vtrn nav"),
        "the track map"
    );
    let disk = read_csv(&out);
    assert_eq!(disk.len(), 7, "one row per frame");

    let scn = Scenario::load(&scn_path).unwrap();
    let terrain = scn.terrain().unwrap();
    let camera = RunCamera::new(&scn, &terrain, run_seed(3, 0)).unwrap();
    let cfg = FilterFile::load(&dir.join("log.filter.toml")).unwrap();
    let dem = std::sync::Arc::new(vtrn::terrain::io::open(dir.join("log.dem.tif")).unwrap());
    let prior = cfg.prior_on(&dem).unwrap();
    let model = CameraModel::load(&dir.join("log.camera.toml")).unwrap();
    let telemetry = Telemetry::read(&dir.join("log.telemetry.csv")).unwrap();
    let opts = NavOptions {
        ahrs_sigma_deg: 0.01,
        ..NavOptions::default()
    };
    let mut navigator =
        Navigator::new(CpuBackend::new(), dem, cfg.tuning(), prior, model, opts).unwrap();
    let camera = &camera;
    let frames = (0..disk.len()).map(|k| (k as f64, move || Ok(camera.frame(k))));
    let memory = navigate(
        &mut navigator,
        &telemetry,
        &model.mount,
        0.5,
        frames,
        |_| {},
    )
    .unwrap();

    for (k, (row, step)) in disk.iter().zip(&memory).enumerate() {
        let m = step.estimate.moments.mean;
        for (col, v) in [("x", m[0]), ("y", m[1])] {
            let d: f64 = row[col].parse().unwrap();
            assert!(
                (d - v).abs() <= 6e-5,
                "frame {k} {col}: disk {d} memory {v}"
            );
        }
        assert_eq!(row["status"], "ok", "frame {k}");
        if k > 0 {
            assert_eq!(row["vo_method"], "terrain", "frame {k}");
            let dx: f64 = row["vo_dx"].parse().unwrap();
            let vo = step.vo.as_ref().expect("a VO step");
            assert!((dx - vo.delta_map[0]).abs() <= 6e-5, "frame {k} vo_dx");
        }
        let err: f64 = row["err_m"].parse().unwrap();
        assert!(err.is_finite(), "frame {k}: err_m {err}");
    }
}

/// The simulator's rendered flight (`vtrn run`, `vtrn montecarlo` with
/// `model = "render"`) is the navigator fed from memory: its steps equal those of a
/// navigator with the same options fed the files `vtrn simulate --frames` wrote (the
/// PNG frames, frames.csv, the telemetry, the filter and camera files), to the
/// rounding of the telemetry's degrees; its sensor log holds the navigator's shifts.
#[test]
fn the_simulators_rendered_flight_is_the_navigator_on_its_files() {
    use vtrn::nav::frame_times;
    use vtrn::sim::nav_flight;
    use vtrn::sim::plan::FlightPlan;
    let (dir, scn_path) = simulated("nav-sim-is-nav");
    let scn = Scenario::load(&scn_path).unwrap();
    let terrain = scn.terrain().unwrap();
    let plan = FlightPlan::new(&scn, &terrain).unwrap();
    let sim = nav_flight::fly(&plan, run_seed(3, 0), CpuBackend::new()).unwrap();
    assert_eq!(sim.flight.vo_failures, 0);

    let cfg = FilterFile::load(&dir.join("log.filter.toml")).unwrap();
    let dem = std::sync::Arc::new(vtrn::terrain::io::open(dir.join("log.dem.tif")).unwrap());
    let prior = cfg.prior_on(&dem).unwrap();
    let model = CameraModel::load(&dir.join("log.camera.toml")).unwrap();
    let telemetry = Telemetry::read(&dir.join("log.telemetry.csv")).unwrap();
    let opts = plan.render.as_ref().unwrap().nav;
    let mut navigator =
        Navigator::new(CpuBackend::new(), dem, cfg.tuning(), prior, model, opts).unwrap();
    let frames_dir = dir.join("frames");
    let frames = frame_times(&frames_dir, Some(&frames_dir.join("frames.csv")), None).unwrap();
    let images = frames
        .iter()
        .map(|(p, t)| (*t, move || vtrn::vision::image::load_luminance(p)));
    let window = opts.sample_window_s;
    let disk = navigate(
        &mut navigator,
        &telemetry,
        &model.mount,
        window,
        images,
        |_| {},
    )
    .unwrap();
    assert_eq!(disk.len(), sim.steps.len());
    for (k, (d, m)) in disk.iter().zip(&sim.steps).enumerate() {
        let (a, b) = (d.estimate.moments.mean, m.estimate.moments.mean);
        let gap = (a[0] - b[0]).hypot(a[1] - b[1]);
        assert!(gap < 1e-6, "frame {k}: disk {a:?} memory {b:?}");
        assert_eq!(d.status, m.status, "frame {k}");
        assert_eq!(d.vo.map(|v| v.method), m.vo.map(|v| v.method), "frame {k}");
        if let Some(vo) = &m.vo {
            let row = &sim.flight.log[k];
            assert_eq!([row.dx, row.dy], vo.delta_map, "frame {k}: the log's shift");
            assert_eq!(row.q, Some(vo.q_map), "frame {k}: the log's process noise");
        }
    }
    // The in-memory estimates are the ones the flight's Monte Carlo scores.
    let last = sim.estimates.last().unwrap().moments.mean;
    assert_eq!(last, sim.steps.last().unwrap().estimate.moments.mean);
}

/// Bad input is a one-line error naming the file (and the line where there is one),
/// and nothing is written: a frames.csv that omits a frame, telemetry whose time goes
/// backwards, a frame that does not decode, a camera file of another size. Telemetry
/// that ends before the frames is no error: the frames after it say why they have no
/// attitude or altimeter, and the estimates stay finite.
#[test]
fn nav_bad_input_is_a_one_line_error_and_nothing_is_written() {
    let (dir, _) = simulated("nav-bad-input");
    let case = |name: &str, edit: &dyn Fn(&Path)| -> (PathBuf, std::process::Output) {
        let d = dir.join(name);
        copy_dir(&dir, &d);
        edit(&d);
        let out = d.join("nav.csv");
        let o = nav(&d, &out, &[]);
        (out, o)
    };
    let refuse = |name: &str, edit: &dyn Fn(&Path), names: &[&str]| {
        let (out, o) = case(name, edit);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{name}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{name}: one line: {err}");
        for n in names {
            assert!(err.contains(n), "{name}: `{n}` in {err}");
        }
        assert!(!out.exists(), "{name}: nothing written");
    };
    refuse(
        "unlisted-frame",
        &|d| {
            edit_lines(&d.join("frames/frames.csv"), |l| {
                !l.starts_with("frame_0004.png")
            })
        },
        &["frames.csv", "frame_0004.png"],
    );
    refuse(
        "time-backwards",
        &|d| {
            let p = d.join("log.telemetry.csv");
            let text = std::fs::read_to_string(&p).unwrap();
            let mut lines: Vec<String> = text.lines().map(String::from).collect();
            lines.swap(3, 4);
            std::fs::write(&p, lines.join("\n") + "\n").unwrap();
        },
        &["log.telemetry.csv", "line 5"],
    );
    refuse(
        "undecodable-frame",
        &|d| {
            std::fs::write(
                d.join("frames/frame_0002.png"),
                b"\x89PNG\r\n\x1a\nnot a png",
            )
            .unwrap()
        },
        &["frame_0002.png"],
    );
    refuse(
        "camera-size",
        &|d| {
            let p = d.join("log.camera.toml");
            let text = std::fs::read_to_string(&p).unwrap();
            std::fs::write(&p, text.replace("width_px = 640", "width_px = 600")).unwrap();
        },
        &["frame_0000.png", "log.camera.toml", "640"],
    );

    // Telemetry that ends after the third frame: per-frame statuses, finite estimates.
    let (out, o) = case("short-telemetry", &|d| {
        let p = d.join("log.telemetry.csv");
        let text = std::fs::read_to_string(&p).unwrap();
        let kept: Vec<&str> = text.lines().take(4).collect();
        std::fs::write(&p, kept.join("\n") + "\n").unwrap();
    });
    assert!(o.status.success(), "{}", stderr(&o));
    let rows = read_csv(&out);
    assert_eq!(rows.len(), 7);
    assert!(
        rows[..3].iter().all(|r| r["status"] == "ok"),
        "{:?}",
        rows[2]["status"]
    );
    for r in &rows[4..] {
        assert!(
            ["no_attitude", "no_altimeter", "no_altitude"].contains(&r["status"].as_str()),
            "after the telemetry ends: {}",
            r["status"]
        );
        for col in ["x", "y", "var_x", "var_y"] {
            let v: f64 = r[col].parse().unwrap();
            assert!(v.is_finite(), "{col} = {v}");
        }
    }
}

/// Copies the files of `from` (and its `frames` folder) into a new folder `to`.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to.join("frames")).unwrap();
    for sub in ["", "frames"] {
        for e in std::fs::read_dir(from.join(sub)).unwrap().flatten() {
            if e.file_type().unwrap().is_file() {
                std::fs::copy(e.path(), to.join(sub).join(e.file_name())).unwrap();
            }
        }
    }
}

/// Keeps the lines of `path` for which `keep` holds.
fn edit_lines(path: &Path, keep: impl Fn(&str) -> bool) {
    let text = std::fs::read_to_string(path).unwrap();
    let kept: Vec<&str> = text.lines().filter(|l| keep(l)).collect();
    std::fs::write(path, kept.join("\n") + "\n").unwrap();
}
