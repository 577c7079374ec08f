//! `vtrn nav --follow`: the online runner against the offline navigator on the same
//! rendered flight (bit for bit), its recording replayed offline (bit for bit), frames
//! played in real time with write-then-rename, and SIGINT on the binary.

use crate::common::online::{flight, offline, Setup};
use crate::common::{read_csv, s, stderr, vtrn};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use vtrn::nav::navigator::NavStep;
use vtrn::nav::Telemetry;
use vtrn::online::csv_source::CsvSource;
use vtrn::online::record::Recorder;

/// The estimates of `a` and `b` are the same `f64`s (means and covariances).
fn assert_same_bits(a: &[NavStep], b: &[NavStep], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: frames");
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        let (m, n) = (&x.estimate.moments, &y.estimate.moments);
        let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&m.mean),
            bits(&n.mean),
            "{what}: frame {k} mean {:?} vs {:?}",
            m.mean,
            n.mean
        );
        let (cm, cn): (Vec<f64>, Vec<f64>) = (m.cov.concat(), n.cov.concat());
        assert_eq!(bits(&cm), bits(&cn), "{what}: frame {k} covariance");
        assert_eq!(x.t_s.to_bits(), y.t_s.to_bits(), "{what}: frame {k} time");
        assert_eq!(x.status, y.status, "{what}: frame {k} status");
    }
}

fn telemetry(dir: &Path) -> Telemetry {
    Telemetry::read(&dir.join("log.telemetry.csv")).unwrap()
}

/// The whole flight in its directory, telemetry all at once: online gives the offline
/// navigator's estimates bit for bit, the NDJSON log holds them exactly, and `vtrn nav`'s
/// reading of the recording (frames, frames.csv, TELEMETRY.csv) gives them again.
#[test]
fn online_equals_offline_and_the_recording_replays_it_bit_for_bit() {
    let dir = flight("online-equal");
    let stop = AtomicBool::new(false);
    let mut source = CsvSource::new(telemetry(&dir), 0.0).unwrap();
    let mut setup = Setup::new(dir.join("frames"), &stop);
    setup.record = Some(Recorder::create(&dir.join("rec"), Instant::now()).unwrap());
    let lead = setup.opts.lead_s;
    let ran = setup.run(&dir, &mut source);
    assert_eq!(ran.summary.frames_processed, 7, "{}", ran.status);
    assert_eq!(ran.summary.frames_dropped, 0);
    assert!(ran.summary.record_failed.is_none());
    let online: Vec<NavStep> = ran.steps.iter().map(|(_, s)| *s).collect();
    let off = offline(
        &dir,
        &dir.join("frames"),
        &dir.join("log.telemetry.csv"),
        lead,
    );
    assert_same_bits(&online, &off, "online vs offline");
    assert!(online[1..]
        .iter()
        .all(|s| s.vo.is_some_and(|v| v.method.name() == "terrain")));
    for (line, step) in ran.lines.iter().zip(&online) {
        // The number as written, read with a correctly rounded parser (serde_json's own
        // default parser may differ in the last bit; Python's float() does not).
        let x: f64 = line
            .split("\"x_m\":")
            .nth(1)
            .unwrap()
            .split([',', '}'])
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(
            x.to_bits(),
            step.estimate.moments.mean[0].to_bits(),
            "log x_m in {line}"
        );
    }
    assert!(ran
        .rows
        .iter()
        .all(|r| r["latency_ms"].as_f64().unwrap() >= 0.0));
    let rec = dir.join("rec");
    let replayed = offline(&dir, &rec.join("frames"), &rec.join("TELEMETRY.csv"), lead);
    assert_same_bits(&online, &replayed, "online vs its recording");
    let arrivals = read_csv(&rec.join("arrivals.csv"));
    let navigated = arrivals
        .iter()
        .filter(|r| r["outcome"] == "navigated")
        .count();
    let given = arrivals.iter().filter(|r| r["outcome"] == "given").count();
    assert_eq!(
        (navigated, given),
        (7, 21),
        "every frame and reading with its arrival"
    );
}

/// Frames written in real time (sped up 5×) by a camera thread that writes each to a
/// temporary name and renames it, frames.csv appended as it goes, the telemetry played
/// at the same speed: the same estimates as offline, bit for bit.
#[test]
fn frames_played_in_real_time_give_the_offline_estimates() {
    let dir = flight("online-live");
    let live = dir.join("live");
    std::fs::create_dir_all(&live).unwrap();
    let list = read_csv(&dir.join("frames/frames.csv"));
    let speed = 5.0;
    let stop = AtomicBool::new(false);
    let mut source = CsvSource::new(telemetry(&dir), speed).unwrap();
    let (src, dst) = (dir.join("frames"), live.clone());
    let camera = std::thread::spawn(move || {
        let start = Instant::now();
        std::fs::write(dst.join("frames.csv"), "frame,t_s\n").unwrap();
        for row in &list {
            let t: f64 = row["t_s"].parse().unwrap();
            let due = Duration::from_secs_f64(t / speed);
            std::thread::sleep(due.saturating_sub(start.elapsed()));
            let name = &row["frame"];
            let tmp = dst.join(format!("{name}.tmp"));
            std::fs::copy(src.join(name), &tmp).unwrap();
            let mut csv = std::fs::OpenOptions::new()
                .append(true)
                .open(dst.join("frames.csv"))
                .unwrap();
            std::io::Write::write_all(&mut csv, format!("{name},{t}\n").as_bytes()).unwrap();
            std::fs::rename(&tmp, dst.join(name)).unwrap();
        }
    });
    let mut setup = Setup::new(live.clone(), &stop);
    setup.opts.idle_timeout = Some(Duration::from_secs(3));
    let lead = setup.opts.lead_s;
    let ran = setup.run(&dir, &mut source);
    camera.join().unwrap();
    assert_eq!(ran.summary.frames_processed, 7, "{}", ran.status);
    let online: Vec<NavStep> = ran.steps.iter().map(|(_, s)| *s).collect();
    let off = offline(
        &dir,
        &dir.join("frames"),
        &dir.join("log.telemetry.csv"),
        lead,
    );
    assert_same_bits(&online, &off, "live vs offline");
    assert!(ran.summary.latency_max_ms.is_some_and(|m| m > 0.0));
}

/// SIGINT in the middle of `vtrn nav --follow`: the frame in hand finished, the log
/// flushed (every line whole, one per frame the summary counts), the summary printed,
/// exit status 0; `vtrn nav` on the recording (the lead of its nav-command.txt) gives
/// the online log's estimates (to EST.csv's 4 decimals) for those frames.
#[test]
fn sigint_ends_the_run_with_a_summary_and_the_recording_replays() {
    let dir = flight("online-sigint");
    let (log, rec) = (dir.join("est.ndjson"), dir.join("rec"));
    let p = |n: &str| dir.join(n).to_string_lossy().into_owned();
    let (dem, cam, cfg) = (p("log.dem.tif"), p("log.camera.toml"), p("log.filter.toml"));
    let (frames, tel, rec_s, log_s) = (
        p("frames"),
        p("log.telemetry.csv"),
        p("rec"),
        p("est.ndjson"),
    );
    let common = [
        "--dem",
        &dem,
        "--camera",
        &cam,
        "--config",
        &cfg,
        "--backend",
        "cpu",
        "--ahrs-sigma-deg",
        "0.01",
    ];
    let mut args: Vec<&str> = vec!["nav"];
    args.extend_from_slice(&common);
    args.extend_from_slice(&[
        "--frames",
        &frames,
        "--telemetry",
        &tel,
        "--follow",
        "--keep-all",
        "--play-speed",
        "0",
        "--status-every-s",
        "0.5",
        "--record",
        &rec_s,
        "--out",
        &log_s,
    ]);
    let mut child = std::process::Command::new(crate::common::vtrn_bin())
        .args(&args)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let lines = |p: &Path| {
        std::fs::read_to_string(p)
            .map(|t| t.lines().count())
            .unwrap_or(0)
    };
    while lines(&log) < 2 && t0.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(lines(&log) >= 2, "two frames navigated within 120 s");
    // SAFETY: kill(2) on the child's own pid with SIGINT.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let t1 = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break Some(st);
        }
        if t1.elapsed() > Duration::from_secs(30) {
            let _ = child.kill();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    let status = status.expect("exits within 30 s of SIGINT");
    assert!(status.success(), "exit 0 after SIGINT: {status:?}\n{err}");
    let n: usize = err
        .split("frames: ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("the summary's frame count");
    assert!(
        err.contains(&format!("frames: {n} navigated, 0 dropped")),
        "{err}"
    );
    assert!(
        err.contains("latency (frame arrival → estimate written): median"),
        "{err}"
    );
    assert!(err.contains("vtrn nav: converg"), "a status line: {err}");
    let rows: Vec<serde_json::Value> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).expect("every line whole"))
        .collect();
    assert_eq!(rows.len(), n, "every navigated frame's row is in the log");

    let cmd = std::fs::read_to_string(rec.join("nav-command.txt")).unwrap();
    let lead = cmd
        .split("--lead-s ")
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap()
        .to_string();
    let replay_out = dir.join("EST-rec.csv");
    let (rec_frames, rec_tel) = (p("rec/frames"), p("rec/TELEMETRY.csv"));
    let mut replay: Vec<&str> = vec!["nav"];
    replay.extend_from_slice(&common);
    replay.extend_from_slice(&[
        "--frames",
        &rec_frames,
        "--telemetry",
        &rec_tel,
        "--lead-s",
        &lead,
        "--out",
        s(&replay_out),
    ]);
    let o = vtrn(&replay);
    assert!(o.status.success(), "{}", stderr(&o));
    let est = read_csv(&replay_out);
    assert_eq!(est.len(), n, "the recording holds the frames navigated");
    for (row, e) in rows.iter().zip(&est) {
        for (k, c) in [("x_m", "x"), ("y_m", "y")] {
            let online = row[k].as_f64().unwrap();
            let off: f64 = e[c].parse().unwrap();
            assert!(
                (online - off).abs() <= 5e-5,
                "{k}: online {online} vs replay {off}"
            );
        }
    }
}
