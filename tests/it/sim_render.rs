//! Rendered camera frames in the simulation: the flight through the image front end,
//! its reproducibility, the front end's accuracy against the exact true flow, and the
//! frames → `vtrn vo` → `vtrn replay` path of a real flight.

use crate::common::{read_csv as csv, s, scratch, vtrn, vtrn_replay};
use std::path::Path;
use vtrn::report::metrics::finite_quantile;
use vtrn::sim::montecarlo::{run_many, Plan};
use vtrn::sim::scenario::{FrameModel, Scenario};
use vtrn::sim::vo_accuracy::{measure, Model};

fn rendered(name: &str, seconds: f64) -> Scenario {
    let mut s = Scenario::load(Path::new(name)).unwrap();
    s.trajectory.duration_s = seconds;
    s.camera.model = FrameModel::Render;
    s
}

/// A `model = "render"` Monte Carlo: every pair is solved through the front end, the
/// TRN converges, and the numbers are the same for 1 and 2 threads (the frames'
/// rows render in parallel inside each run) and differ for another seed.
#[test]
fn rendered_monte_carlo_is_reproducible_whatever_the_thread_count() {
    let mut s = rendered("paper-rough", 6.0);
    // A smaller frame keeps the test short (the same code path).
    s.camera.width_px = 320;
    s.camera.height_px = 240;
    let a = run_many(&s, 2, 4, &Plan::cpu(1), &|_| {}).unwrap();
    let b = run_many(&s, 2, 4, &Plan::cpu(2), &|_| {}).unwrap();
    let ja = serde_json::to_string(&a.0).unwrap();
    assert_eq!(ja, serde_json::to_string(&b.0).unwrap());
    assert_eq!(a.1, b.1, "per-step curves differ");
    for r in &a.2 {
        assert_eq!(r.vo_failures, 0, "{r:?}");
    }
    // Vision only drifts from its 100 m fix by the VO's error: within 10 m of the fix's
    // offset after 6 pairs of 30 m means the rendered VO measured every step.
    for (r, f) in a.2.iter().zip(0..) {
        let e0 = r.vision_only[0];
        let e1 = *r.vision_only.last().unwrap();
        let drift = ((e1[0] - e0[0]).powi(2) + (e1[1] - e0[1]).powi(2)).sqrt();
        assert!(drift < 10.0, "run {f}: vision-only drift {drift} m");
    }
    let c = run_many(&s, 2, 5, &Plan::cpu(2), &|_| {}).unwrap();
    assert_ne!(ja, serde_json::to_string(&c.0).unwrap());
}

/// On rendered frames over the rough map the front end's correspondences land within
/// a fraction of a pixel of the exact true flow, far inside the point model's 0.5 px
/// noise (whose displacement error has a median of 0.5·√2·1.177 = 0.83 px), and the
/// displacement T is within a few metres per pair (the plane model's error over the
/// relief dominates both).
#[test]
fn rendered_front_end_against_the_true_flow() {
    let s = rendered("paper-rough", 4.0);
    let t = s.terrain().unwrap();
    let r = measure(&s, &t, 1, &[1, 3], Model::Render).unwrap();
    let p = measure(&s, &t, 1, &[1, 3], Model::Points).unwrap();
    assert_eq!(r.len(), 2);
    for pair in &r {
        assert!(
            pair.errors_px.len() > 300,
            "{}: {}",
            pair.frame,
            pair.errors_px.len()
        );
        let med = finite_quantile(&pair.errors_px, 0.5);
        let p95 = finite_quantile(&pair.errors_px, 0.95);
        eprintln!(
            "rendered pair {}: {} ({} corr.), error median {med:.3} px, 95 % {p95:.3} px, T error {:?} m",
            pair.frame,
            pair.method,
            pair.errors_px.len(),
            pair.t_error_m
        );
        assert!(med < 0.15 && p95 < 0.5, "{med} {p95}");
        assert!(pair.t_error_m.unwrap() < 3.0, "{:?}", pair.t_error_m);
    }
    let all: Vec<f64> = p.iter().flat_map(|q| q.errors_px.iter().copied()).collect();
    let med = finite_quantile(&all, 0.5);
    assert!((0.7..0.95).contains(&med), "point model median {med}");
    assert!(p.iter().all(|q| q.t_error_m.unwrap() < 5.0), "{p:?}");
}

/// Runs `vtrn simulate SCN --seed 2 --out OUT/log.csv --frames OUT/frames` in a fresh
/// scratch folder OUT named `test`, SCN = OUT/short.toml: the rough preset (seed 7) and
/// `tables` (TOML); returns OUT and what the run printed, having checked it succeeded.
fn simulate_frames(test: &str, tables: &str) -> (std::path::PathBuf, std::process::Output) {
    let out = scratch(test);
    let scn = out.join("short.toml");
    let text = format!("name = \"short\"\n[terrain]\npreset = \"rough\"\nseed = 7\n{tables}");
    std::fs::write(&scn, text).unwrap();
    let (log, frames) = (out.join("log.csv"), out.join("frames"));
    let o = vtrn(&[
        "simulate",
        s(&scn),
        "--seed",
        "2",
        "--out",
        s(&log),
        "--frames",
        s(&frames),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (out, o)
}

/// `vtrn simulate --frames` → `vtrn vo` → `vtrn replay`, as on a real flight: the
/// frames, POSES and camera file are what `vtrn vo` needs, every pair is solved with
/// the 30 m step, and the filter fed by the frames' VO ends within 25 m of the truth
/// (from a 100 m prior). A frame directory holding foreign images is refused before
/// anything is written.
#[test]
fn simulated_frames_run_through_vo_and_replay() {
    let (out, o) = simulate_frames(
        "sim-frames",
        "[trajectory]\nduration_s = 12.0\n[attitude]\nsource = \"ahrs\"\nahrs_sigma_deg = 0.01\n",
    );
    let (scn, log, frames) = (
        out.join("short.toml"),
        out.join("log.csv"),
        out.join("frames"),
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("vtrn vo --frames"), "{stdout}");
    let rows = csv(&log);
    let n = rows.len();
    assert_eq!(n, 13);
    assert_eq!(vtrn::fsio::image_files(&frames).unwrap().len(), n);
    let img = image::open(frames.join("frame_0000.png")).unwrap();
    assert_eq!((img.width(), img.height()), (640, 480));
    // The frames are the ones a `model = "render"` flight of this seed sees.
    {
        let sc = Scenario::load(&scn).unwrap();
        let t = sc.terrain().unwrap();
        let tex = vtrn::sim::flight::texture(&sc, &t).unwrap();
        let r = vtrn::sim::flight::renderer(&sc, &t, &tex).unwrap();
        let pose = vtrn::sim::flight::camera_poses(&sc, &t).unwrap()[3];
        let noise = vtrn::sim::flight::frame_noise_seed(vtrn::sim::flight::run_seed(2, 0));
        let want = r.render(&pose, noise, 3);
        let got = vtrn::vision::image::load_luminance(&frames.join("frame_0003.png")).unwrap();
        assert_eq!(got, want, "the PNG differs from the flight's frame");
    }
    let poses = csv(&out.join("log.poses.csv"));
    assert_eq!(poses.len(), n);
    assert_eq!(poses[3]["frame"], "frame_0003.png");
    assert_eq!(
        poses[3]["agl_m"], rows[3]["agl"],
        "POSES carries the altimeter reading"
    );
    let (vo, vo_log, est) = (
        out.join("vo.csv"),
        out.join("vo-log.csv"),
        out.join("est.csv"),
    );
    let o = vtrn(&[
        "vo",
        "--frames",
        s(&frames),
        "--camera",
        s(&out.join("log.camera.toml")),
        "--poses",
        s(&out.join("log.poses.csv")),
        "--rotation-from-attitude",
        "--out",
        s(&vo),
        "--log",
        s(&vo_log),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let pairs = csv(&vo);
    assert_eq!(pairs.len(), n - 1);
    for p in &pairs {
        assert_eq!(p["status"], "ok", "{p:?}");
        let (e, nn) = (
            p["east_m"].parse::<f64>().unwrap(),
            p["north_m"].parse::<f64>().unwrap(),
        );
        // 30 m/s north at 1 Hz; the plane model over the relief errs by a few %.
        assert!((nn - 30.0).abs() < 2.0 && e.abs() < 2.0, "{p:?}");
    }
    let o = vtrn_replay(
        "cpu",
        &out.join("log.dem.tif"),
        &vo_log,
        &out.join("log.filter.toml"),
        &est,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e = csv(&est);
    let last = e.last().unwrap();
    let (x, y) = (
        last["x"].parse::<f64>().unwrap(),
        last["y"].parse::<f64>().unwrap(),
    );
    let (tx, ty) = (
        rows[n - 1]["true_x"].parse::<f64>().unwrap(),
        rows[n - 1]["true_y"].parse::<f64>().unwrap(),
    );
    let err = (x - tx).hypot(y - ty);
    eprintln!("frames → vo → replay: final error {err:.1} m");
    assert!(err < 25.0, "final error {err} m");

    // A foreign image in the frame directory: refused, nothing new written.
    let other = out.join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("holiday.jpg"), b"x").unwrap();
    let log2 = out.join("log2.csv");
    let o = vtrn(&[
        "simulate",
        s(&scn),
        "--out",
        s(&log2),
        "--frames",
        s(&other),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("holiday.jpg") && err.trim().lines().count() == 1,
        "{err}"
    );
    assert!(!log2.exists());
}

/// `vtrn simulate --frames` also writes what the navigator reads: `DIR/frames.csv`
/// and `LOG.telemetry.csv`, read back with the navigator's own readers, one row per
/// frame at the log's times, the altimeter, altitude and truth the log's, and the
/// attitude the AHRS readings the simulator's VO used (the same camera-to-map rotation
/// through the default mount).
#[test]
fn simulated_frames_come_with_frame_times_and_telemetry() {
    use vtrn::nav::{frame_times, Telemetry};
    use vtrn::vision::mount::CameraMount;
    let (out, o) = simulate_frames(
        "sim-telemetry",
        "[trajectory]\nduration_s = 3.0\nheading_deg = 30.0\n[camera]\nwidth_px = 160\nheight_px = 120\n[attitude]\nsource = \"ahrs\"\nahrs_sigma_deg = 0.2\n",
    );
    let (scn, log, frames) = (
        out.join("short.toml"),
        out.join("log.csv"),
        out.join("frames"),
    );
    let tele_path = out.join("log.telemetry.csv");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains(s(&tele_path)) && stdout.contains("frames.csv"),
        "{stdout}"
    );
    let rows = vtrn::sensor_log::read(&log).unwrap();
    let n = rows.len();
    assert_eq!(n, 4);
    // frames.csv: every frame, at the log's times.
    let times = frame_times(&frames, Some(&frames.join("frames.csv")), None).unwrap();
    assert_eq!(times.len(), n);
    for (k, ((p, t), row)) in times.iter().zip(&rows).enumerate() {
        assert_eq!(p, &frames.join(format!("frame_{k:04}.png")));
        assert_eq!(*t, row.t);
    }
    // The telemetry: the log's numbers, bit for bit.
    let tele = Telemetry::read(&tele_path).unwrap();
    assert_eq!(tele.rows.len(), n);
    for (r, row) in tele.rows.iter().zip(&rows) {
        assert_eq!(
            (r.t_s, r.agl_m, r.alt_m, r.truth),
            (row.t, row.agl, Some(row.alt), row.truth)
        );
    }
    // The attitude: the AHRS's camera-to-map readings of this flight, through the
    // default mount (to the rounding of the degrees written); noisy, near level.
    let sc = Scenario::load(&scn).unwrap();
    let t = sc.terrain().unwrap();
    let flight = vtrn::sim::flight::simulate(&sc, &t, vtrn::sim::flight::run_seed(2, 0)).unwrap();
    let agl = |log: &[vtrn::sensor_log::LogRow]| log.iter().map(|r| r.agl).collect::<Vec<_>>();
    assert_eq!(agl(&flight.log), agl(&rows), "not the CLI's flight");
    let mut tilts = Vec::new();
    for (r, ahrs) in tele.rows.iter().zip(&flight.ahrs) {
        let att = r.attitude.expect("every row has an attitude");
        let r_map_cam = CameraMount::default().camera_to_map(&att);
        assert!((r_map_cam - ahrs).abs().max() < 1e-12, "{att:?}");
        let (roll, pitch, yaw) = att.body_to_ned().euler_angles();
        assert!(
            (yaw.to_degrees() - 30.0).abs() < 1.0,
            "yaw {}",
            yaw.to_degrees()
        );
        tilts.push(roll.to_degrees().hypot(pitch.to_degrees()));
    }
    assert!(tilts.iter().all(|&a| a > 1e-4 && a < 1.0), "{tilts:?}");
}

/// The render keys are range-checked with errors naming them (an unknown model: the
/// line and the two models).
#[test]
fn render_keys_are_range_checked() {
    for (toml, key) in [
        ("model = \"photo\"", "expected `points` or `render`"),
        ("supersample = 5", "camera.supersample"),
        ("noise_dn = -1", "camera.noise_dn"),
        ("sun_elevation_deg = 2", "camera.sun_elevation_deg"),
        ("max_corners = 3", "camera.max_corners"),
    ] {
        let text = format!("[terrain]\npreset = \"rough\"\n[camera]\n{toml}\n");
        let e = Scenario::parse(&text, Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains(key) && e.contains("x.toml"), "{toml}: {e}");
    }
    let s = Scenario::parse(
        "[terrain]\npreset = \"rough\"\n[camera]\nmodel = \"render\"\nsupersample = 3\n",
        Path::new("x.toml"),
    )
    .unwrap();
    assert_eq!(s.camera.model, FrameModel::Render);
    assert_eq!(s.camera.render_options().supersample, 3);
}
