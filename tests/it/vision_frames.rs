//! `vtrn vo` on camera frames: the Brighton survey against GPS, synthetic pairs, bad
//! input; the robust homography on the homogr pairs against OpenCV's numbers.

use crate::common::{data_file, read_csv, s, scratch, stderr, vtrn};
use nalgebra::{Matrix3, Vector2, Vector3};
use std::path::{Path, PathBuf};

/// Runs `vtrn vo` on the frames in `dir` with camera `cam` into `vo` (plus `extra`
/// arguments).
fn vtrn_vo(dir: &Path, cam: &Path, vo: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["vo", "--frames", s(dir), "--camera", s(cam), "--out", s(vo)];
    args.extend_from_slice(extra);
    vtrn(&args)
}

/// Runs `vtrn vo` as [`vtrn_vo`] does, asserts success and returns the rows.
fn run_vo(
    dir: &Path,
    cam: &Path,
    vo: &Path,
    extra: &[&str],
) -> Vec<std::collections::HashMap<String, String>> {
    let o = vtrn_vo(dir, cam, vo, extra);
    assert!(o.status.success(), "{}", stderr(&o));
    read_csv(vo)
}

const BRIGHTON_CAMERA: &str = "[camera]\nwidth_px = 4000\nheight_px = 2250\nfx_px = 2340.4\nfy_px = 2340.4\ncx_px = 2000.0\ncy_px = 1125.0\n";

/// The GPS baseline (east, north, up; m) between successive Brighton frames, from
/// lat/lon on a local tangent plane (spherical Earth, R = 6371008.8 m: the
/// approximation error over 14 m is below 1e-6 relative) and rel_alt_m.
fn brighton_gps(rows: &[Vec<String>]) -> Vec<Vector3<f64>> {
    let f = |r: &Vec<String>, i: usize| r[i].parse::<f64>().unwrap();
    rows.windows(2)
        .map(|w| {
            let r = 6_371_008.8;
            let lat0 = f(&w[0], 2).to_radians();
            let dn = (f(&w[1], 2) - f(&w[0], 2)).to_radians() * r;
            let de = (f(&w[1], 3) - f(&w[0], 3)).to_radians() * r * lat0.cos();
            Vector3::new(de, dn, f(&w[1], 5) - f(&w[0], 5))
        })
        .collect()
}

/// The Brighton survey's folder, the rows of its images.csv (header skipped) and its
/// camera file written into the scratch folder `test`; `None` without the data.
fn brighton(test: &str) -> Option<(PathBuf, Vec<Vec<String>>, PathBuf)> {
    let csv = data_file("brighton/images.csv")?;
    let dir = csv.parent().unwrap().to_path_buf();
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    let cam = scratch(test).join("cam.toml");
    std::fs::write(&cam, BRIGHTON_CAMERA).unwrap();
    Some((dir, rows, cam))
}

/// The Brighton survey (6 frames, 4000 × 2250, worked on at 1000 × 562): |T| within
/// 10 % of the GPS baseline on every pair and the direction of motion within 10° of
/// the GPS bearing (through the gimbal yaw); the sensor log for `vtrn replay` parses.
#[test]
fn brighton_vo_agrees_with_gps() {
    let Some((dir, rows, cam)) = brighton("vo-brighton") else {
        return;
    };
    let out = cam.parent().unwrap().to_path_buf();
    // frame,t_s,lat,lon,gps_alt_m,rel_alt_m,gimbal_roll,gimbal_pitch,gimbal_yaw,...
    let mut poses = String::from("frame,t_s,agl_m,roll_deg,pitch_deg,yaw_deg,alt_m\n");
    for r in &rows {
        poses.push_str(&format!(
            "{},{},{},{},{},{},{}\n",
            r[0], r[1], r[5], r[6], r[7], r[8], r[4]
        ));
    }
    let poses_p = out.join("poses.csv");
    std::fs::write(&poses_p, poses).unwrap();
    let vo = out.join("vo.csv");
    let log = out.join("log.csv");
    let res = run_vo(&dir, &cam, &vo, &["--poses", s(&poses_p), "--log", s(&log)]);
    let gps = brighton_gps(&rows);
    assert_eq!(res.len(), 5);
    for (i, (r, g)) in res.iter().zip(&gps).enumerate() {
        assert_eq!(r["status"], "ok", "pair {i}");
        let num = |k: &str| r[k].parse::<f64>().unwrap();
        let t = Vector3::new(num("tx_m"), num("ty_m"), num("tz_m")).norm();
        let err = (t - g.norm()) / g.norm();
        eprintln!(
            "pair {i}: |T| {t:.2} m, GPS {:.2} m, error {:+.1} %, method {}, inliers {}",
            g.norm(),
            100.0 * err,
            r["method"],
            r["inliers"]
        );
        assert!(err.abs() <= 0.10, "pair {i}: |T| {t} vs GPS {}", g.norm());
        let bearing = num("east_m").atan2(num("north_m")).to_degrees();
        let gb = g.x.atan2(g.y).to_degrees();
        assert!(
            (bearing - gb).abs() <= 10.0,
            "pair {i}: bearing {bearing} vs {gb}"
        );
        // Moving towards the image's top edge: −y in camera-0 axes.
        assert!(num("ty_m") < -0.8 * t, "pair {i}");
    }
    let lr = vtrn::sensor_log::read(&log).unwrap();
    assert_eq!(lr.len(), 6);
    assert!((lr[1].dx - res[0]["east_m"].parse::<f64>().unwrap()).abs() < 1e-3);
    assert_eq!(lr[3].agl, Some(40.1));
}

/// The Brighton survey through the navigator (flat ground): a flat DEM at the take-off
/// height (0 m, 1 m posts around the first GPS fix), the altitude and the altimeter
/// both `rel_alt_m` (barometric, above take-off: the beach is flat), the camera
/// attitude from the gimbal angles, the prior at the first fix. Every step is solved
/// with DEM depths (`terrain`), and again without an altitude by the homography plane
/// at the altimeter's range (`plane`); both agree with the GPS baseline as
/// `vtrn vo --rotation-from-attitude` does (|Δ| within 15 % on every pair: that path
/// measures +12.0 / +1.5 / +4.8 / +4.2 / +2.7 %, README; bearing within 10°), and
/// with each other within 3 % of the baseline (the reprojection solve on the depths
/// and the homography's decomposition weigh the same points differently: 2 % apart on
/// the first pair).
#[test]
fn brighton_through_the_navigator_agrees_with_gps() {
    use vtrn::nav::{NavOptions, Navigator, VoMethod};
    use vtrn::pmf::backend::cpu::CpuBackend;
    use vtrn::pmf::config::{FilterConfig, Prior};
    use vtrn::terrain::{Crs, Dem};
    use vtrn::vision::camera_file::CameraModel;
    use vtrn::vision::pair::CameraAttitude;
    let Some((dir, rows, cam_path)) = brighton("nav-brighton") else {
        return;
    };
    let camera = CameraModel::load(&cam_path).unwrap();
    let n = 401;
    let crs = Crs::Projected {
        epsg: None,
        description: "local tangent plane at the first fix".into(),
    };
    let dem = Dem::new(n, n, vec![0.0; n * n], crs, -200.0, 200.0, 1.0, 1.0).unwrap();
    let dem = std::sync::Arc::new(dem);
    let mut cfg = FilterConfig::default();
    cfg.grid.spacing = 0.5;
    let prior = Prior {
        mean: [0.0, 0.0],
        sigma: [3.0, 3.0],
    };
    let gps = brighton_gps(&rows);
    let num = |r: &Vec<String>, i: usize| r[i].parse::<f64>().unwrap();
    let fly = |with_altitude: bool| {
        let mut nav = Navigator::new(
            CpuBackend::new(),
            dem.clone(),
            cfg.clone(),
            prior,
            camera,
            NavOptions::default(),
        )
        .unwrap();
        let mut steps = Vec::new();
        for r in &rows {
            let t = num(r, 1);
            let att = CameraAttitude {
                roll_deg: num(r, 6),
                pitch_deg: num(r, 7),
                yaw_deg: num(r, 8),
            };
            nav.push_attitude(t, att.camera_to_map()).unwrap();
            nav.push_altimeter(t, num(r, 5)).unwrap();
            if with_altitude {
                nav.push_altitude(t, num(r, 5)).unwrap();
            }
            let img = vtrn::vision::image::load_luminance(&dir.join(&r[0])).unwrap();
            steps.push(nav.push_frame(t, img).unwrap());
        }
        steps
    };
    let (terrain, plane) = (fly(true), fly(false));
    for (k, g) in gps.iter().enumerate() {
        let (a, b) = (terrain[k + 1].vo.unwrap(), plane[k + 1].vo.unwrap());
        assert_eq!(
            (a.method, b.method),
            (VoMethod::Terrain, VoMethod::Plane),
            "pair {k}"
        );
        let len = |d: [f64; 2]| d[0].hypot(d[1]);
        let (la, lb, lg) = (len(a.delta_map), len(b.delta_map), g.x.hypot(g.y));
        eprintln!(
            "pair {k}: terrain {la:.2} m ({:+.1} %), plane {lb:.2} m ({:+.1} %), GPS {lg:.2} m",
            100.0 * (la - lg) / lg,
            100.0 * (lb - lg) / lg
        );
        for (name, d, l) in [("terrain", a.delta_map, la), ("plane", b.delta_map, lb)] {
            assert!(
                (l - lg).abs() <= 0.15 * lg,
                "pair {k} {name}: {l} m vs GPS {lg} m"
            );
            let bearing = d[0].atan2(d[1]).to_degrees();
            let gb = g.x.atan2(g.y).to_degrees();
            assert!(
                (bearing - gb).abs() <= 10.0,
                "pair {k} {name}: bearing {bearing} vs {gb}"
            );
        }
        assert!(
            (la - lb).abs() <= 0.03 * lg,
            "pair {k}: terrain {la} vs plane {lb}"
        );
    }
}

/// Writes a 640 × 480 frame of the texture shifted by `(dx, dy)` px (8-bit grey PNG,
/// or 16-bit grey TIFF when the name ends in .tif).
fn write_frame(path: &Path, dx: f64, dy: f64) {
    let (w, h) = (640u32, 480u32);
    let v = vtrn::vision::image::test_frame(w as usize, h as usize, dx, dy).data;
    if path.extension().is_some_and(|e| e == "tif") {
        let b: Vec<u16> = v.iter().map(|&x| (x * 65535.0) as u16).collect();
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w, h, b)
            .unwrap()
            .save(path)
            .unwrap();
    } else {
        let b: Vec<u8> = v.iter().map(|&x| (x * 255.0) as u8).collect();
        image::GrayImage::from_raw(w, h, b)
            .unwrap()
            .save(path)
            .unwrap();
    }
}

const CAMERA_640: &str = "[camera]\nwidth_px = 640\nheight_px = 480\nfx_px = 500.0\nfy_px = 500.0\ncx_px = 320.0\ncy_px = 240.0\n";

fn synthetic(name: &str, frames: &[(&str, f64, f64)]) -> (PathBuf, PathBuf, PathBuf) {
    let out = scratch(name);
    let dir = out.join("frames");
    std::fs::create_dir_all(&dir).unwrap();
    for (f, dx, dy) in frames {
        write_frame(&dir.join(f), *dx, *dy);
    }
    let cam = out.join("cam.toml");
    std::fs::write(&cam, CAMERA_640).unwrap();
    (out, dir, cam)
}

/// Small motion (640 × 480, worked on at full resolution): the pair is tracked
/// (`lk`), and a camera translation along +x, seen as the texture moving by −4 px,
/// gives T/d = 4/500 along +x (units of the height without POSES). The second frame is
/// a 16-bit TIFF, the first an 8-bit PNG; the `--debug` PNG is written.
#[test]
fn synthetic_pair_is_tracked_and_scaled() {
    let (out, dir, cam) = synthetic("vo-synthetic", &[("a.png", 0.0, 0.0), ("b.tif", 4.0, 0.0)]);
    let vo = out.join("vo.csv");
    let dbg = out.join("debug");
    let r = &run_vo(&dir, &cam, &vo, &["--debug", s(&dbg)])[0];
    assert_eq!(r["status"], "ok");
    assert_eq!(r["method"], "lk");
    let num = |k: &str| r[k].parse::<f64>().unwrap();
    // Texture at x + 4 in frame 1: the camera moved +4 px · d/f along x.
    assert!((num("tx_h") - 4.0 / 500.0).abs() < 1e-3, "{r:?}");
    assert!(
        num("ty_h").abs() < 1e-3 && num("tz_h").abs() < 1e-3,
        "{r:?}"
    );
    assert!(r["t0_s"].is_empty());
    assert_eq!(std::fs::read_dir(&dbg).unwrap().count(), 1);
}

/// A tracked pair tracks at most `--max-tracks` corners (default 300) of the 3000
/// detected, spread over the image; more tracks give the same T.
#[test]
fn tracking_keeps_to_its_budget() {
    let (out, dir, cam) = synthetic("vo-budget", &[("a.png", 0.0, 0.0), ("b.png", 4.0, 1.0)]);
    let few = &run_vo(&dir, &cam, &out.join("few.csv"), &[])[0];
    let many = &run_vo(&dir, &cam, &out.join("many.csv"), &["--max-tracks", "2000"])[0];
    let num = |r: &std::collections::HashMap<String, String>, k: &str| r[k].parse::<f64>().unwrap();
    for r in [few, many] {
        assert_eq!(r["status"], "ok");
        assert_eq!(r["method"], "lk");
        assert!(num(r, "features") > 2000.0, "{r:?}");
    }
    assert!((200.0..=300.0).contains(&num(few, "inliers")), "{few:?}");
    assert!(num(many, "inliers") > 1000.0, "{many:?}");
    for k in ["tx_h", "ty_h"] {
        assert!(
            (num(few, k) - num(many, k)).abs() < 2e-4,
            "{k}: {few:?} vs {many:?}"
        );
    }
}

/// Black and saturated frames are per-pair statuses; the run still writes VO.csv.
#[test]
fn black_and_saturated_frames_are_pair_statuses() {
    let (out, dir, cam) = synthetic("vo-black", &[("a.png", 0.0, 0.0), ("d.png", 1.0, 0.0)]);
    image::GrayImage::from_pixel(640, 480, image::Luma([0]))
        .save(dir.join("b.png"))
        .unwrap();
    image::GrayImage::from_pixel(640, 480, image::Luma([255]))
        .save(dir.join("c.png"))
        .unwrap();
    let vo = out.join("vo.csv");
    let rows = run_vo(&dir, &cam, &vo, &[]);
    let st: Vec<&str> = rows.iter().map(|r| r["status"].as_str()).collect();
    assert_eq!(st, ["featureless", "featureless", "featureless"]);
    assert!(rows.iter().all(|r| r["tx_h"].is_empty()));
}

/// Bad input: a one-line error naming the file, and no VO.csv.
#[test]
fn bad_input_is_a_one_line_error_and_nothing_is_written() {
    let (out, dir, cam) = synthetic("vo-bad", &[("a.png", 0.0, 0.0), ("b.png", 2.0, 0.0)]);
    let vo = out.join("vo.csv");
    let run = |dir: &Path, cam: &Path, extra: &[&str]| {
        let o = vtrn_vo(dir, cam, &vo, extra);
        assert!(!o.status.success());
        assert!(!vo.exists(), "VO.csv written on error");
        let e = stderr(&o);
        assert_eq!(e.trim().lines().count(), 1, "{e}");
        e
    };
    // A frame whose size differs from the camera file.
    let big = out.join("cam_big.toml");
    std::fs::write(&big, CAMERA_640.replace("640", "800")).unwrap();
    let e = run(&dir, &big, &[]);
    assert!(e.contains("a.png") && e.contains("640 × 480"), "{e}");
    // A frame missing from POSES.csv.
    let poses = out.join("poses.csv");
    std::fs::write(&poses, "frame,t_s,agl_m\na.png,0,50\n").unwrap();
    let e = run(&dir, &cam, &["--poses", s(&poses)]);
    assert!(e.contains("b.png") && e.contains("poses.csv"), "{e}");
    // --log without attitude and altitude.
    std::fs::write(&poses, "frame,t_s,agl_m\na.png,0,50\nb.png,1,50\n").unwrap();
    let e = run(
        &dir,
        &cam,
        &["--poses", s(&poses), "--log", s(&out.join("log.csv"))],
    );
    assert!(e.contains("--log"), "{e}");
    // A camera file with an unknown key.
    let odd = out.join("cam_odd.toml");
    std::fs::write(&odd, format!("{CAMERA_640}zoom = 1\n")).unwrap();
    let e = run(&dir, &odd, &[]);
    assert!(e.contains("cam_odd.toml") && e.contains("zoom"), "{e}");
    // Not an image at all (its header does not decode).
    std::fs::write(dir.join("b.png"), b"hello").unwrap();
    let e = run(&dir, &cam, &[]);
    assert!(e.contains("b.png"), "{e}");
    // Fewer than two frames.
    std::fs::remove_file(dir.join("b.png")).unwrap();
    let e = run(&dir, &cam, &[]);
    assert!(e.contains("at least two"), "{e}");
}

/// A frame whose header is valid but whose data is truncated: its two pairs are
/// `unreadable` rows (with one warning line naming the file), the run goes on over the
/// other pairs, and the sensor log gives those pairs no information (q = 1e4 m²).
#[test]
fn truncated_frame_is_an_unreadable_pair_status() {
    let (out, dir, cam) = synthetic(
        "vo-truncated",
        &[
            ("a.png", 0.0, 0.0),
            ("b.png", 2.0, 0.0),
            ("c.png", 4.0, 0.0),
            ("d.png", 6.0, 0.0),
        ],
    );
    let bytes = std::fs::read(dir.join("b.png")).unwrap();
    std::fs::write(dir.join("b.png"), &bytes[..bytes.len() / 2]).unwrap();
    let poses = out.join("poses.csv");
    let mut p = String::from("frame,t_s,agl_m,roll_deg,pitch_deg,yaw_deg,alt_m\n");
    for (k, f) in ["a.png", "b.png", "c.png", "d.png"].iter().enumerate() {
        p.push_str(&format!("{f},{k},100,0,-90,0,600\n"));
    }
    std::fs::write(&poses, p).unwrap();
    let (vo, log) = (out.join("vo.csv"), out.join("log.csv"));
    let o = vtrn_vo(&dir, &cam, &vo, &["--poses", s(&poses), "--log", s(&log)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    let warn: Vec<&str> = e.lines().filter(|l| l.starts_with("warning:")).collect();
    assert_eq!(warn.len(), 1, "{e}");
    assert!(warn[0].contains("b.png"), "{e}");
    let rows = read_csv(&vo);
    let st: Vec<&str> = rows.iter().map(|r| r["status"].as_str()).collect();
    assert_eq!(st, ["unreadable", "unreadable", "ok"]);
    assert!(rows[0]["tx_m"].is_empty() && rows[1]["east_m"].is_empty());
    assert!(
        rows[2]["east_m"].parse::<f64>().unwrap().abs() > 0.1,
        "{:?}",
        rows[2]
    );
    let lr = read_csv(&log);
    assert_eq!(lr.len(), 4);
    for k in [1, 2] {
        assert_eq!(lr[k]["q_xx"].parse::<f64>().unwrap(), 1e4, "{:?}", lr[k]);
        assert_eq!(lr[k]["dx"].parse::<f64>().unwrap(), 0.0);
    }
    assert!(lr[3]["q_xx"].parse::<f64>().unwrap() < 1e4);
}

/// A homogr scene: correspondences in image A and B, validation points (x0, y0, x1, y1).
type Scene = (Vec<Vector2<f64>>, Vec<Vector2<f64>>, Vec<[f64; 4]>);

/// Reads a homogr scene.
fn homogr(scene: &str) -> Option<Scene> {
    let pts = data_file(&format!("homogr/{scene}_pts.txt"))?;
    let vpts = data_file(&format!("homogr/{scene}_vpts.csv"))?;
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for l in std::fs::read_to_string(pts).unwrap().lines() {
        let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
        if v.len() >= 6 {
            a.push(Vector2::new(v[0], v[1]));
            b.push(Vector2::new(v[3], v[4]));
        }
    }
    let val = std::fs::read_to_string(vpts)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with('x'))
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.trim().parse().unwrap()).collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect();
    Some((a, b, val))
}

/// Mean transfer error (px) of the validation points under a pixel homography.
fn transfer_error(g: &Matrix3<f64>, val: &[[f64; 4]]) -> f64 {
    val.iter()
        .map(|v| {
            let q = g * Vector3::new(v[0], v[1], 1.0);
            ((q.x / q.z - v[2]).powi(2) + (q.y / q.z - v[3]).powi(2)).sqrt()
        })
        .sum::<f64>()
        / val.len() as f64
}

/// The robust homography (MSAC, 2 px, seeded) on the five real pairs of the homogr set:
/// the mean transfer error of the validation points is at most the bound on each
/// ([`BOUNDS`]; OpenCV 5.1 findHomography at 2 px: RANSAC 2.84/3.18/3.56/0.76/0.93 px,
/// USAC_MAGSAC 1.38/2.21/1.63/0.72/1.38 px).
#[test]
fn homogr_transfer_errors_within_bounds() {
    use vtrn::vision::homography::{estimate, EstimateOptions, RansacOptions};
    use vtrn::vision::Intrinsics;
    // (scene, bound px)
    let scenes = [
        ("BruggeTower", BOUNDS[0]),
        ("Brussels", BOUNDS[1]),
        ("LePoint3", BOUNDS[2]),
        ("boat", BOUNDS[3]),
        ("graf", BOUNDS[4]),
    ];
    let k = Intrinsics::new(1.0, 1.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2).unwrap();
    let opts = EstimateOptions {
        ransac: Some(RansacOptions {
            threshold_px: 2.0,
            ..Default::default()
        }),
        ..Default::default()
    };
    for (scene, bound) in scenes {
        let Some((a, b, val)) = homogr(scene) else {
            return;
        };
        let e = estimate(&a, &b, &k, &opts).unwrap();
        let err = transfer_error(&e.pixel_homography(&k), &val);
        eprintln!(
            "{scene}: {} of {} inliers, transfer error {err:.2} px",
            e.n_inliers,
            a.len()
        );
        assert!(err <= bound, "{scene}: {err} px > {bound} px");
    }
}

/// Bounds (px) of [`homogr_transfer_errors_within_bounds`]: vtrn's measured errors
/// with local optimisation (1.28, 2.46, 2.01, 0.76, 0.91 px; 2.78 px on LePoint3
/// without it): at or below OpenCV's RANSAC on all five, below its MAGSAC on
/// BruggeTower and graf; plus 10 %.
const BOUNDS: [f64; 5] = [1.41, 2.71, 2.21, 0.84, 1.0];

/// Lens distortion is undone before the homography: frames rendered through a camera
/// with barrel distortion (k1 = −0.15, p1 = 0.002), the texture moved by 4 px in ideal
/// (undistorted) pixels. With the distortion in the camera file T/d = (0.008, 0, 0) is
/// recovered to 1e-4 (measured 6e-6); without it the error is above 1e-3 (measured
/// 3.4e-3, 43 % of |T/d|).
#[test]
fn distortion_is_undone_before_the_homography() {
    use vtrn::vision::camera_file::CameraModel;
    let out = scratch("vo-distortion");
    let dir = out.join("frames");
    std::fs::create_dir_all(&dir).unwrap();
    let distorted = format!("{CAMERA_640}k1 = -0.15\np1 = 0.002\n");
    let model = CameraModel::parse(&distorted, Path::new("cam.toml")).unwrap();
    for (name, shift) in [("a.png", 0.0), ("b.png", 4.0)] {
        let mut px = Vec::with_capacity(640 * 480);
        for y in 0..480 {
            for x in 0..640 {
                let q = model
                    .undistort(&Vector2::new(x as f64 + 0.5, y as f64 + 0.5))
                    .unwrap();
                let v = vtrn::vision::image::test_texture(q.x + shift, q.y);
                px.push((v * 255.0).round() as u8);
            }
        }
        image::GrayImage::from_raw(640, 480, px)
            .unwrap()
            .save(dir.join(name))
            .unwrap();
    }
    let tx_error = |camera: &str, file: &str| {
        let cam = out.join(file);
        std::fs::write(&cam, camera).unwrap();
        let vo = out.join(format!("{file}.csv"));
        let r = &run_vo(&dir, &cam, &vo, &[])[0];
        assert_eq!(r["status"], "ok", "{r:?}");
        let num = |k: &str| r[k].parse::<f64>().unwrap();
        let err = Vector3::new(num("tx_h") - 4.0 / 500.0, num("ty_h"), num("tz_h")).norm();
        eprintln!("{file}: |T/d error| {err:.2e}");
        err
    };
    let with = tx_error(&distorted, "with.toml");
    let without = tx_error(CAMERA_640, "without.toml");
    assert!(with < 1e-4, "{with}");
    assert!(without > 1e-3, "{without} vs {with}");
}
