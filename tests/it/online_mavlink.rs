//! `vtrn nav --follow` with a real MAVLink peer: `tests/online/mavlink_flight.py`
//! (pymavlink) flies a simulated flight's telemetry to vtrn on 127.0.0.1 and decodes
//! what vtrn sends back. Needs `python3` with `pymavlink`: without it the test says
//! SKIP (and fails when `VTRN_REQUIRE_PYMAVLINK` is set).

use crate::common::online::low_flight;
use crate::common::{root, s};
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Whether pymavlink can be imported (a visible SKIP otherwise, or a failure when
/// it is required).
fn have_pymavlink() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import pymavlink"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok || std::env::var_os("VTRN_REQUIRE_PYMAVLINK").is_none(),
        "VTRN_REQUIRE_PYMAVLINK is set but python3 cannot import pymavlink"
    );
    if !ok {
        eprintln!("SKIP online_mavlink: python3 with pymavlink not found");
    }
    ok
}

/// A free UDP port on loopback (bound, read, released).
fn free_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

/// The flight's telemetry over MAVLink (ATTITUDE, DISTANCE_SENSOR, ALTITUDE at 5×
/// speed) into `vtrn nav --follow`, ODOMETRY back: every frame navigated with its
/// telemetry (not stale), one ODOMETRY per estimate whose position is the log's
/// (x north, y east of the origin: the first fix, the DEM having no WGS84 conversion) and whose quality follows the integrity
/// (100 converged, −1 otherwise), heartbeats about once a second.
#[test]
fn mavlink_telemetry_in_odometry_out() {
    if !have_pymavlink() {
        return;
    }
    let dir = low_flight("online-mavlink");
    let script = root().join("tests/online/mavlink_flight.py");
    let tel = dir.join("log.telemetry.csv");
    let vtrn_port = free_port();
    let mut peer = Command::new("python3")
        .args([
            s(&script),
            "--vtrn",
            &vtrn_port.to_string(),
            "--telemetry",
            s(&tel),
        ])
        .args(["--speed", "5", "--listen-s", "2.5"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(peer.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let port: serde_json::Value = serde_json::from_str(&line).unwrap();
    let peer_port = port["port"].as_u64().unwrap();
    let log = dir.join("est.ndjson");
    let (udpin, udpout) = (
        format!("udpin:127.0.0.1:{vtrn_port}"),
        format!("udpout:127.0.0.1:{peer_port}"),
    );
    let p = |n: &str| dir.join(n).to_string_lossy().into_owned();
    let mut nav = Command::new(crate::common::vtrn_bin())
        .args([
            "nav",
            "--follow",
            "--keep-all",
            "--backend",
            "cpu",
            "--ahrs-sigma-deg",
            "0.01",
        ])
        .args([
            "--dem",
            &p("log.dem.tif"),
            "--camera",
            &p("log.camera.toml"),
        ])
        .args(["--config", &p("log.filter.toml"), "--frames", &p("frames")])
        .args([
            "--mavlink-in",
            &udpin,
            "--mavlink-out",
            &udpout,
            "--mavlink-send",
            "odometry",
        ])
        .args(["--idle-timeout", "3", "--out", s(&log)])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let nav_err = nav.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut all = String::new();
        for l in BufReader::new(nav_err).lines().map_while(Result::ok) {
            if l.starts_with("vtrn nav --follow:") {
                let _ = tx.send(());
            }
            all.push_str(&l);
            all.push('\n');
        }
        all
    });
    let started = rx.recv_timeout(Duration::from_secs(60)).is_ok();
    writeln!(peer.stdin.as_mut().unwrap(), "go").unwrap();
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = nav.try_wait().unwrap() {
            break st;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "vtrn ends within 120 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let err = reader.join().unwrap();
    assert!(started && status.success(), "{err}");
    line.clear();
    out.read_line(&mut line).unwrap();
    let _ = peer.wait();
    let report: serde_json::Value = serde_json::from_str(&line).expect("the peer's report");

    let rows: Vec<serde_json::Value> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 7, "{err}");
    assert!(
        rows.iter().all(|r| r["stale"] == false),
        "telemetry at every frame: {rows:?}"
    );
    let odo = report["odometry"].as_array().unwrap();
    assert_eq!(odo.len(), 7, "one ODOMETRY per estimate: {report}");
    // The synthetic DEM has no WGS84 conversion: the ODOMETRY origin is the first fix.
    let centre = [
        rows[0]["x_m"].as_f64().unwrap(),
        rows[0]["y_m"].as_f64().unwrap(),
    ];
    for (o, r) in odo.iter().zip(&rows) {
        let north = r["y_m"].as_f64().unwrap() - centre[1];
        let east = r["x_m"].as_f64().unwrap() - centre[0];
        assert!(
            (o["x"].as_f64().unwrap() - north).abs() < 0.01,
            "x north: {o} vs {r}"
        );
        assert!(
            (o["y"].as_f64().unwrap() - east).abs() < 0.01,
            "y east: {o} vs {r}"
        );
        let q = if r["integrity"] == "converged" {
            100
        } else {
            -1
        };
        assert_eq!(
            o["quality"].as_i64().unwrap(),
            q,
            "quality follows the integrity: {r}"
        );
    }
    let beats = report["heartbeat"].as_array().unwrap();
    let span = report["odometry"][6]["t"].as_f64().unwrap() - odo[0]["t"].as_f64().unwrap();
    assert!(
        beats.len() as f64 >= span.floor(),
        "{} heartbeats over {span} s",
        beats.len()
    );
}
