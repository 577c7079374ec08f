//! Absurd values in configs, logs and homography inputs are refused naming the key and
//! its range; decompositions return rotations.

use crate::common;
use nalgebra::{Matrix3, Rotation3, Vector3};
use vtrn::cli::homography;
use vtrn::pmf::config::FilterFile;
use vtrn::vision::decompose::decompose;

/// A filter file with `grid` and `prior` lines.
fn filter_file(name: &str, grid: &str, prior: &str) -> std::path::PathBuf {
    let dir = common::scratch(name);
    let p = dir.join("filter.toml");
    std::fs::write(
        &p,
        format!("[grid]\n{grid}\n[prior]\nx = 0\ny = 0\n{prior}\n"),
    )
    .unwrap();
    p
}

#[test]
fn max_cells_beyond_what_a_backend_holds_is_refused() {
    let p = filter_file("hostile_max_cells", "max_cells = 268435456", "");
    let e = FilterFile::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("grid.max_cells") && e.contains("16777216"),
        "{e}"
    );
    let p = filter_file("hostile_max_cells_ok", "max_cells = 16777216", "");
    assert!(FilterFile::load(&p).is_ok());
}

#[test]
fn tiny_prior_sigma_is_refused() {
    let p = filter_file("hostile_sigma", "", "sigma_x = 1e-300");
    let e = FilterFile::load(&p).unwrap_err().to_string();
    assert!(e.contains("sigma_x") && e.contains("0.001"), "{e}");
}

#[test]
fn huge_odometry_is_refused() {
    let log = b"t,dx,dy,alt,agl\n0,0,0,2000,1500\n1,1e300,0,2000,1500\n";
    let e = vtrn::sensor_log::parse(log, std::path::Path::new("log.csv"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("`dx`") && e.contains("1e5"), "{e}");
}

/// One homography item, with `extra` JSON members appended.
fn item(scale_px: f64, extra: &str) -> String {
    let pts = |o: f64| {
        (0..6)
            .map(|k| {
                let (u, v) = (100.0 + 37.0 * k as f64, 80.0 + 23.0 * (k * k % 7) as f64);
                format!("[{}, {}]", (u + o) * scale_px, v * scale_px)
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    format!(
        r#"{{"K": [[800, 0, 320], [0, 800, 240], [0, 0, 1]], "d": 1000, "p0": [{}], "p1": [{}]{extra}}}"#,
        pts(0.0),
        pts(5.0)
    )
}

#[test]
fn homography_unknown_keys_and_absurd_pixels_are_refused() {
    let path = std::path::Path::new("pairs.json");
    let (json, n) = homography::compute(path, &item(1.0, ""), 0).unwrap();
    assert_eq!(n, 1);
    assert!(json.contains("\"R\""));
    let e = homography::compute(path, &item(1.0, r#", "ransac_treshold_px": 2"#), 0)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("ransac_treshold_px")
            && e.contains("known keys")
            && e.contains("ransac_threshold_px"),
        "{e}"
    );
    // A key with a line break (found by the fuzz harness): still one line.
    let e = homography::compute(path, &item(1.0, r#", "nor\nmal": 1"#), 0)
        .unwrap_err()
        .to_string();
    assert!(!e.contains('\n') && e.contains("nor\\nmal"), "{e}");
    let e = homography::compute(path, &item(1e15, ""), 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("p0") && e.contains("1000000"), "{e}");
    let e = homography::compute(
        path,
        &item(1.0, "").replace("\"d\": 1000", "\"d\": 1e300"),
        0,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("`d`") || e.contains("d:") || e.contains("100000"),
        "{e}"
    );
}

#[test]
fn decompositions_are_rotations_or_refused() {
    let r = Rotation3::from_euler_angles(0.1, -0.2, 0.3).into_inner();
    let n = Vector3::new(0.1, -0.05, 1.0).normalize();
    let t = Vector3::new(0.05, 0.02, -0.01);
    // A slightly noisy homography: every candidate rotation is orthonormal with det 1.
    let mut h = r + t * n.transpose();
    h[(0, 1)] += 1e-9;
    for s in decompose(&h).unwrap() {
        let ortho = (s.r.transpose() * s.r - Matrix3::identity()).abs().max();
        assert!(ortho < 1e-12, "{ortho}");
        assert!((s.r.determinant() - 1.0).abs() < 1e-12);
    }
    // Hopelessly ill-conditioned: refused.
    let bad = Matrix3::from_diagonal(&Vector3::new(1e9, 1.0, 1e-9));
    let e = decompose(&bad).unwrap_err().to_string();
    assert!(e.contains("ill-conditioned"), "{e}");
}

// ---------------------------------------------------------------------------------
// Issue 29, the second campaign: each numbered item of the issue is a case below.
// Special files are made in the test's scratch folder only: never the machine's /dev.
// ---------------------------------------------------------------------------------

use crate::common::{s, scratch, stderr, vtrn};
use std::os::unix::fs::FileTypeExt;
use std::path::Path;
use vtrn::fsio;

/// Makes a FIFO at `p` (in a scratch folder).
fn mkfifo(p: &Path) {
    let c = std::ffi::CString::new(s(p)).unwrap();
    // SAFETY: a valid NUL-terminated path; mkfifo has no other effect.
    assert_eq!(
        unsafe { libc::mkfifo(c.as_ptr(), 0o600) },
        0,
        "mkfifo {}",
        p.display()
    );
}

/// The kind of file at `p`, links not followed.
fn file_type(p: &Path) -> std::fs::FileType {
    std::fs::symlink_metadata(p).unwrap().file_type()
}

/// Item 1: a symlink is written through to its target (atomically: the target is
/// replaced, the link stays), a dangling link creates its target, a FIFO is written
/// into (a reader thread gets the bytes) and stays a FIFO, a directory is refused,
/// and `-` is stdout.
#[test]
fn outputs_write_through_links_and_fifos() {
    let dir = scratch("hostile_special_outputs");
    let target = dir.join("target.csv");
    std::fs::write(&target, "old").unwrap();
    let link = dir.join("link.csv");
    std::os::unix::fs::symlink("target.csv", &link).unwrap();
    fsio::write_atomic(&link, b"new").unwrap();
    assert!(file_type(&link).is_symlink());
    assert_eq!(std::fs::read(&target).unwrap(), b"new");
    // No temporary file left behind.
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2);
    let dangling = dir.join("dangling.csv");
    std::os::unix::fs::symlink("made.csv", &dangling).unwrap();
    fsio::write_atomic(&dangling, b"x").unwrap();
    assert!(file_type(&dangling).is_symlink());
    assert_eq!(std::fs::read(dir.join("made.csv")).unwrap(), b"x");

    let fifo = dir.join("pipe.csv");
    mkfifo(&fifo);
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read(&fifo).unwrap())
    };
    fsio::write_atomic(&fifo, b"through the pipe").unwrap();
    assert_eq!(reader.join().unwrap(), b"through the pipe");
    assert!(file_type(&fifo).is_fifo(), "the FIFO was replaced");

    let e = fsio::write_atomic(&dir, b"x").unwrap_err().to_string();
    assert!(e.contains("is a directory"), "{e}");
    let e = fsio::check_output_file(&dir).unwrap_err().to_string();
    assert!(e.contains("is a directory"), "{e}");

    // Through the CLI: `vtrn terrain generate --out` a symlink writes its target (a
    // DEM that reads back) and keeps the link.
    let dem = dir.join("dem.tif");
    std::os::unix::fs::symlink("real.tif", &dem).unwrap();
    let o = vtrn(&[
        "terrain",
        "generate",
        "--preset",
        "smooth",
        "--size-m",
        "1000",
        "--cell-m",
        "100",
        "--out",
        s(&dem),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(file_type(&dem).is_symlink());
    assert!(vtrn::terrain::io::open(dir.join("real.tif")).is_ok());

    // `-`: the homography JSON on stdout, the summary on stderr.
    let input = dir.join("pairs.json");
    std::fs::write(&input, item(1.0, "")).unwrap();
    let o = vtrn(&["homography", "--input", s(&input), "--out", "-"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v.get("R").is_some() || v.get("solutions").is_some(), "{v}");
    assert!(stderr(&o).contains("1 item"));
}

/// Item 1: a character device made here with mknod (major 1, minor 3: the null
/// device's numbers, so a write goes nowhere) is written through, never replaced by a
/// regular file. Where mknod is not permitted the case says so and stops.
#[test]
fn outputs_never_replace_a_character_device() {
    let dir = scratch("hostile_char_device");
    let node = dir.join("null.csv");
    let c = std::ffi::CString::new(s(&node)).unwrap();
    // SAFETY: a valid NUL-terminated path in the scratch folder.
    let rc = unsafe { libc::mknod(c.as_ptr(), libc::S_IFCHR | 0o600, libc::makedev(1, 3)) };
    if rc != 0 {
        eprintln!(
            "SKIP outputs_never_replace_a_character_device: mknod refused ({}); needs root",
            std::io::Error::last_os_error()
        );
        return;
    }
    // On a `nodev` mount the open is refused (an error naming the file); elsewhere the
    // bytes go to the null device. Either way the node stays a character device.
    match fsio::write_atomic(&node, b"a,b\n1,2\n") {
        Ok(()) => {}
        Err(e) => assert!(e.to_string().contains("null.csv"), "{e}"),
    }
    assert!(file_type(&node).is_char_device(), "the device was replaced");
    // Through the CLI too: `vtrn homography --out` the node.
    let input = dir.join("pairs.json");
    std::fs::write(&input, item(1.0, "")).unwrap();
    let _ = vtrn(&["homography", "--input", s(&input), "--out", s(&node)]);
    assert!(
        file_type(&node).is_char_device(),
        "the CLI replaced the device"
    );
}

/// A PNG of `w × h` 8-bit grey pixels, all 0: tiny, since it deflates to almost
/// nothing (20000² gives a few hundred KB).
fn zero_png(w: u32, h: u32) -> Vec<u8> {
    use image::ImageEncoder;
    let pixels = vec![0u8; w as usize * h as usize];
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new_with_quality(
        &mut out,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::NoFilter,
    )
    .write_image(&pixels, w, h, image::ExtendedColorType::L8)
    .unwrap();
    out
}

/// A small JPEG whose frame header (SOF0) claims `w × h` px.
fn lying_jpeg(w: u16, h: u16) -> Vec<u8> {
    let img = image::GrayImage::from_fn(16, 16, |x, y| image::Luma([(x * 16 + y) as u8]));
    let mut out = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut out),
        image::ImageFormat::Jpeg,
    )
    .unwrap();
    let sof = out.windows(2).position(|m| m == [0xFF, 0xC0]).unwrap();
    out[sof + 5..sof + 7].copy_from_slice(&h.to_be_bytes());
    out[sof + 7..sof + 9].copy_from_slice(&w.to_be_bytes());
    out
}

/// Item 2: image bombs. A PNG that inflates to 20000 × 20000 and a JPEG whose header
/// claims 20000 × 20000 (with a camera file of that size) are refused from their
/// headers in one line naming the file and the pixel limit; nothing aborts.
#[test]
fn image_bombs_are_refused_from_the_header() {
    let dir = scratch("hostile_image_bombs");
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    let png = zero_png(20000, 20000);
    assert!(png.len() < 2 << 20, "{} bytes", png.len());
    std::fs::write(frames.join("a.png"), &png).unwrap();
    std::fs::write(frames.join("b.jpg"), lying_jpeg(20000, 20000)).unwrap();
    let limit = vtrn::vision::image::MAX_FRAME_PIXELS.to_string();
    for name in ["a.png", "b.jpg"] {
        let p = frames.join(name);
        let e = vtrn::vision::image::load_luminance(&p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(name) && e.contains(&limit) && !e.contains('\n'),
            "{e}"
        );
        let e = vtrn::vision::image::image_size(&p).unwrap_err().to_string();
        assert!(e.contains(&limit), "{e}");
    }
    let cam = dir.join("cam.toml");
    std::fs::write(
        &cam,
        "[camera]\nwidth_px = 20000\nheight_px = 20000\nfx_px = 20000\nfy_px = 20000\ncx_px = 10000\ncy_px = 10000\n",
    )
    .unwrap();
    let out = dir.join("vo.csv");
    let o = vtrn(&[
        "vo",
        "--frames",
        s(&frames),
        "--camera",
        s(&cam),
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("a.png") && e.contains(&limit) && e.lines().count() == 1,
        "{e}"
    );
    assert!(!out.exists());
}

/// A frames folder of 640 × 480 texture frames (the second shifted by 4 px: a
/// camera motion along +x), its camera file, and POSES.csv with the given camera
/// attitudes (roll, pitch, yaw of frame 0 and frame 1).
fn attitude_pair(name: &str, att: [[f64; 3]; 2]) -> (std::path::PathBuf, Vec<String>) {
    let dir = scratch(name);
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for (f, dx) in [("a.png", 0.0), ("b.png", 4.0)] {
        let v = vtrn::vision::image::test_frame(640, 480, dx, 0.0).data;
        let b: Vec<u8> = v.iter().map(|&x| (x * 255.0) as u8).collect();
        image::GrayImage::from_raw(640, 480, b)
            .unwrap()
            .save(frames.join(f))
            .unwrap();
    }
    std::fs::write(
        dir.join("cam.toml"),
        "[camera]\nwidth_px = 640\nheight_px = 480\nfx_px = 500.0\nfy_px = 500.0\ncx_px = 320.0\ncy_px = 240.0\n",
    )
    .unwrap();
    let mut poses = String::from("frame,t_s,agl_m,roll_deg,pitch_deg,yaw_deg,alt_m\n");
    for (k, f) in ["a.png", "b.png"].iter().enumerate() {
        let [r, p, y] = att[k];
        poses.push_str(&format!("{f},{k},100,{r},{p},{y},600\n"));
    }
    std::fs::write(dir.join("poses.csv"), poses).unwrap();
    let out = dir.join("vo.csv");
    let log = dir.join("log.csv");
    let o = vtrn(&[
        "vo",
        "--frames",
        s(&frames),
        "--camera",
        s(&dir.join("cam.toml")),
        "--poses",
        s(&dir.join("poses.csv")),
        "--rotation-from-attitude",
        "--out",
        s(&out),
        "--log",
        s(&log),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows = crate::common::read_csv(&out);
    let log_rows = crate::common::read_csv(&log);
    let status = rows[0]["status"].clone();
    (dir, vec![status, log_rows[1]["q_xx"].clone()])
}

/// Item 5: `--rotation-from-attitude` with attitudes the frames contradict (a yaw of
/// 90° or 180°, +10°, a camera pointing at the sky) gives `attitude_contradicted`
/// and no information in the sensor log; the true attitudes give `ok`.
#[test]
fn attitudes_the_frames_contradict_are_not_good_steps() {
    let nadir = [0.0, -90.0, 0.0];
    let (_, r) = attitude_pair("hostile_att_ok", [nadir, nadir]);
    assert_eq!(r[0], "ok", "{r:?}");
    for (name, second) in [
        ("hostile_att_yaw90", [0.0, -90.0, 90.0]),
        ("hostile_att_yaw180", [0.0, -90.0, 180.0]),
        ("hostile_att_yaw10", [0.0, -90.0, 10.0]),
    ] {
        let (_, r) = attitude_pair(name, [nadir, second]);
        assert_eq!(r[0], "attitude_contradicted", "{name}: {r:?}");
        assert_eq!(r[1].parse::<f64>().unwrap(), 1e4, "{name}: {r:?}");
    }
    let sky = [0.0, 90.0, 0.0];
    let (_, r) = attitude_pair("hostile_att_sky", [sky, sky]);
    assert_eq!(r[0], "attitude_contradicted", "{r:?}");
}

/// Item 3: a POSES `agl_m` of 1e155 (which made NaN and infinite covariances) is
/// refused naming the line, the column and the range; a writer refuses to emit a
/// non-finite number, and the sensor-log writer leaves nothing behind.
#[test]
fn absurd_poses_and_non_finite_outputs_are_refused() {
    let (dir, _) = attitude_pair("hostile_agl", [[0.0, -90.0, 0.0]; 2]);
    let poses = dir.join("poses.csv");
    let text = std::fs::read_to_string(&poses)
        .unwrap()
        .replace(",100,", ",1e155,");
    std::fs::write(&poses, text).unwrap();
    let out = dir.join("vo2.csv");
    let o = vtrn(&[
        "vo",
        "--frames",
        s(&dir.join("frames")),
        "--camera",
        s(&dir.join("cam.toml")),
        "--poses",
        s(&poses),
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("line 2, column `agl_m`") && e.contains("100000"),
        "{e}"
    );
    assert!(!out.exists());

    let csv = dir.join("x.csv");
    let e = fsio::write_csv(&csv, "a,b\n1,2\n3,NaN\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("line 3, column `b`") && e.contains("NaN"), "{e}");
    let row = vtrn::sensor_log::LogRow {
        line: 2,
        t: 0.0,
        dx: 0.0,
        dy: 0.0,
        alt: 100.0,
        agl: Some(50.0),
        truth: None,
        q: Some([[f64::INFINITY, 0.0], [0.0, 1.0]]),
    };
    let e = vtrn::sensor_log::write(&csv, &[row])
        .unwrap_err()
        .to_string();
    assert!(e.contains("q_xx") && e.contains("inf"), "{e}");
    assert!(!csv.exists());
}

/// Runs `vtrn` with an address-space cap of `bytes` (the campaign's `ulimit -v`).
fn vtrn_capped(args: &[&str], bytes: u64) -> std::process::Output {
    use std::os::unix::process::CommandExt;
    let mut c = std::process::Command::new(crate::common::vtrn_bin());
    c.args(args);
    // SAFETY: setrlimit is async-signal-safe; it only lowers this child's limit.
    unsafe {
        c.pre_exec(move || {
            let lim = libc::rlimit {
                rlim_cur: bytes as libc::rlim_t,
                rlim_max: bytes as libc::rlim_t,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    c.output().unwrap()
}

/// Item 4: options and scenarios that aborted or panicked are errors before any
/// allocation: a waypoint at 1e308 m, `bench --steps 2^61`, `bench --grid 16385`
/// under a 4 GB cap (the memory it needs is stated), and a GPU batch without a GPU.
/// (A batch thread that cannot start is `vtrn::bench`'s unit test.)
#[test]
fn absurd_options_are_errors_not_aborts() {
    let p = Path::new("s.toml");
    let e = vtrn::sim::scenario::Scenario::parse(
        "[terrain]\npreset = \"smooth\"\n[trajectory]\nwaypoints_m = [[0, 0], [1e308, 0]]\n",
        p,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("waypoints_m") && e.contains("1000000"), "{e}");
    let e = vtrn::sim::scenario::Scenario::parse(
        "[terrain]\npreset = \"smooth\"\n[trajectory]\nwaypoints_m = [[0, 0], [0, 900000], [0, -900000], [0, 900000]]\n",
        p,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("36000 s"), "{e}");
    let o = vtrn(&["bench", "--grid", "101", "--steps", "2305843009213693952"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("--steps"), "{}", stderr(&o));
    let o = vtrn_capped(&["bench", "--grid", "16385", "--steps", "1"], 4 << 30);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("GiB of memory") && e.contains("16385"), "{e}");
}

/// Item 6: a failed command leaves nothing. `simulate --frames FILE` and
/// `simulate --out DIR` fail before the flight is simulated, with no log, map or
/// filter file written.
#[test]
fn failed_simulate_leaves_nothing() {
    let dir = scratch("hostile_simulate_outputs");
    let file = dir.join("frames");
    std::fs::write(&file, "not a directory").unwrap();
    let log = dir.join("log.csv");
    let o = vtrn(&[
        "simulate",
        "paper-rough",
        "--out",
        s(&log),
        "--frames",
        s(&file),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("not a directory"), "{}", stderr(&o));
    let out_dir = dir.join("out");
    std::fs::create_dir(&out_dir).unwrap();
    let o = vtrn(&["simulate", "paper-rough", "--out", s(&out_dir)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("is a directory"), "{}", stderr(&o));
    let mut left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left, ["frames", "out"]);
    let o = vtrn(&["simulate", "paper-rough", "--out", "-"]);
    assert_eq!(o.status.code(), Some(1));
}

/// Item 7: an output that is one of the command's inputs (or another output) is
/// refused before any work, by canonical path and through a hard link: replay's
/// `--out` over its `--log`, homography's `--out` over its `--input`, vo's `--out`
/// over a frame and over its own `--log`.
#[test]
fn outputs_that_are_inputs_are_refused() {
    let dir = scratch("hostile_output_is_input");
    let log = dir.join("log.csv");
    std::fs::write(&log, "t,dx,dy,alt,agl\n0,0,0,2000,1500\n").unwrap();
    let cfg = dir.join("f.toml");
    std::fs::write(&cfg, "[prior]\nx = 0\ny = 0\n").unwrap();
    let dem = dir.join("dem.asc");
    let o = vtrn(&[
        "replay",
        "--dem",
        s(&dem),
        "--log",
        s(&log),
        "--config",
        s(&cfg),
        "--out",
        &format!("{}/./log.csv", s(&dir)),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("same file as --log"), "{}", stderr(&o));
    assert!(std::fs::read_to_string(&log).unwrap().starts_with("t,dx"));
    let input = dir.join("pairs.json");
    std::fs::write(&input, item(1.0, "")).unwrap();
    let hard = dir.join("hard.json");
    std::fs::hard_link(&input, &hard).unwrap();
    let o = vtrn(&["homography", "--input", s(&input), "--out", s(&hard)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("same file as --input"),
        "{}",
        stderr(&o)
    );
    let (vo_dir, _) = attitude_pair("hostile_vo_over_frame", [[0.0, -90.0, 0.0]; 2]);
    let frame = vo_dir.join("frames/a.png");
    let before = std::fs::read(&frame).unwrap();
    let args = |out: &Path, log: &Path| {
        vtrn(&[
            "vo",
            "--frames",
            s(&vo_dir.join("frames")),
            "--camera",
            s(&vo_dir.join("cam.toml")),
            "--poses",
            s(&vo_dir.join("poses.csv")),
            "--out",
            s(out),
            "--log",
            s(log),
        ])
    };
    let o = args(&frame, &vo_dir.join("l.csv"));
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("same file as --frames"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read(&frame).unwrap(), before);
    let same = vo_dir.join("same.csv");
    let o = args(&same, &same);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("another output"), "{}", stderr(&o));
}

/// Item 9: hangs. A FIFO as an input (the scenario's terrain file, a sensor log) is
/// refused at once instead of waiting for a writer; a log whose covariances imply a
/// huge grid is warned about; `--max-corners` and `montecarlo --runs` are bounded.
#[test]
fn hanging_inputs_are_refused_and_slow_logs_warned() {
    let dir = scratch("hostile_hangs");
    let fifo = dir.join("terrain.asc");
    mkfifo(&fifo);
    let e = fsio::read_bytes(&fifo).unwrap_err().to_string();
    assert!(e.contains("is a FIFO"), "{e}");
    let e = vtrn::sensor_log::read(&fifo).unwrap_err().to_string();
    assert!(e.contains("is a FIFO"), "{e}");
    let scn = dir.join("s.toml");
    std::fs::write(&scn, "[terrain]\nfile = \"terrain.asc\"\n").unwrap();
    let t0 = std::time::Instant::now();
    let e = vtrn::sim::scenario::Scenario::load(&scn)
        .and_then(|s| s.terrain().map(|_| ()))
        .unwrap_err()
        .to_string();
    assert!(e.contains("FIFO") && t0.elapsed().as_secs() < 10, "{e}");

    let log = vtrn::sensor_log::parse(
        b"t,dx,dy,alt,agl,q_xx,q_xy,q_yy\n0,0,0,2000,1500,0,0,0\n1,30,0,2000,1500,1e6,0,1e6\n",
        Path::new("log.csv"),
    )
    .unwrap();
    let sigma = vtrn::sensor_log::largest_step_sigma_m(&log);
    assert!((sigma - 1000.0).abs() < 1e-9);
    let cfg = vtrn::pmf::config::FilterFile::default().tuning();
    let w = cfg.step_noise_warnings([100.0, 100.0], sigma);
    assert!(
        w.len() == 1 && w[0].contains("the log's step covariance"),
        "{w:?}"
    );
    assert!(cfg.step_noise_warnings([100.0, 100.0], 1.0).is_empty());

    let o = vtrn(&[
        "vo",
        "--frames",
        ".",
        "--camera",
        "c",
        "--out",
        "o",
        "--max-corners",
        "100000",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    for runs in ["1000001", "18446744073709551615"] {
        let o = vtrn(&[
            "montecarlo",
            "paper-rough",
            "--runs",
            runs,
            "--out",
            s(&dir.join("mc")),
        ]);
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        assert!(stderr(&o).contains("1000000"), "{}", stderr(&o));
        assert!(!dir.join("mc").exists());
    }
}

/// Item 10: accepted where it should refuse: 3-element pairs in a scenario,
/// `waypoints_m` beside `heading_deg`/`duration_s`, a duplicate key in the homography
/// JSON, a focal length of 1e-300 px; and no "NaN" in `terrain info` of an all-void
/// DEM.
#[test]
fn ambiguous_inputs_are_refused() {
    let p = Path::new("s.toml");
    let t = "[terrain]\npreset = \"smooth\"\n";
    for (text, key) in [
        (
            "[terrain]\npreset = \"smooth\"\nsize_m = [5000.0, 5000.0, 1.0]\n".to_string(),
            "terrain.size_m",
        ),
        (
            format!("{t}[trajectory]\nwaypoints_m = [[0, 0, 1], [0, 1000, 1]]\n"),
            "trajectory.waypoints_m",
        ),
        (
            format!("{t}[trajectory]\nheading_deg = 90\nwaypoints_m = [[0, 0], [0, 1000]]\n"),
            "trajectory.heading_deg",
        ),
        (
            format!("{t}[trajectory]\nduration_s = 60\nwaypoints_m = [[0, 0], [0, 1000]]\n"),
            "trajectory.duration_s",
        ),
    ] {
        let e = vtrn::sim::scenario::Scenario::parse(&text, p)
            .unwrap_err()
            .to_string();
        assert!(e.contains(key), "{text}: {e}");
    }
    vtrn::sim::scenario::Scenario::parse(
        &format!("{t}[trajectory]\nwaypoints_m = [[0, 0], [0, 1000]]\n"),
        p,
    )
    .unwrap();
    let json = item(1.0, r#", "d": 900"#);
    let e = homography::compute(Path::new("pairs.json"), &json, 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("\"d\" appears twice"), "{e}");

    let dir = scratch("hostile_cosmetic");
    let cam = dir.join("cam.toml");
    std::fs::write(
        &cam,
        "[camera]\nwidth_px = 640\nheight_px = 480\nfx_px = 1e-300\nfy_px = 500\ncx_px = 320\ncy_px = 240\n",
    )
    .unwrap();
    let e = vtrn::vision::camera_file::CameraModel::load(&cam)
        .unwrap_err()
        .to_string();
    assert!(e.contains("camera.fx_px"), "{e}");
    let asc = dir.join("void.asc");
    std::fs::write(
        &asc,
        "ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 30\nNODATA_value -9999\n-9999 -9999\n-9999 -9999\n",
    )
    .unwrap();
    let o = vtrn(&["terrain", "info", s(&asc)]);
    if o.status.success() {
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(!out.contains("NaN") && out.contains("n/a"), "{out}");
    } else {
        // An all-void grid refused by the reader is fine too, as long as it says why.
        assert!(stderr(&o).contains("void.asc"), "{}", stderr(&o));
    }
}
