//! MAVLink on loopback: vtrn's `MavlinkIn` / `MavlinkOut` against a pymavlink
//! autopilot (`tests/mavlink/autopilot.py`), and against raw sockets. Every loop is
//! bounded in count and time; only 127.0.0.1 is used.
//!
//! The pymavlink tests need `python3` with `pymavlink`: without it they print SKIP,
//! unless `VTRN_REQUIRE_PYMAVLINK=1` or `VTRN_REQUIRE_GPU=1` (CI) makes them fail.

use crate::common;
use serde_json::Value;
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use vtrn::geo::LocalFrame;
use vtrn::online::link::{Fix, FixSink, LinkEvent, TelemetrySource};
use vtrn::online::mavlink::{GeoConvert, MavlinkConfig, MavlinkIn, MavlinkOut, OutputSet};
use vtrn::pmf::integrity::Integrity;
use vtrn::vision::mount::AirframeAttitude;

const KEY: [u8; 32] = [
    7, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25,
    26, 27, 28, 29, 30, 31,
];
/// The reset position and accuracy `autopilot.py` sends.
const RESET_LAT_LON: [f64; 2] = [47.2512345, 9.3398765];
const RESET_SIGMA_M: f64 = 25.0;
/// The test fixes: position error (m, east/north) and covariance (m²).
const FIX_ERROR_M: [f64; 2] = [4.0, -3.0];
const FIX_COV: [[f64; 2]; 2] = [[100.0, 0.0], [0.0, 64.0]];
const FIXES: usize = 8;
/// Fixes before the integrity turns converged.
const CONVERGING: usize = 4;

fn frame() -> LocalFrame {
    LocalFrame::new(47.25, 9.34)
}

/// Whether pymavlink is importable; SKIP or fail as the module docs say.
fn pymavlink() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import pymavlink"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    let required = ["VTRN_REQUIRE_PYMAVLINK", "VTRN_REQUIRE_GPU"]
        .iter()
        .any(|v| std::env::var(v).as_deref() == Ok("1"));
    if !ok && required {
        panic!("pymavlink is required (VTRN_REQUIRE_PYMAVLINK / VTRN_REQUIRE_GPU) but `python3 -c 'import pymavlink'` fails");
    }
    if !ok {
        eprintln!("SKIP: python3 with pymavlink not found (pip install pymavlink)");
    }
    ok
}

/// The autopilot script, its port, and its report line when it comes.
struct Peer {
    child: Child,
    port: u16,
    report: mpsc::Receiver<String>,
}

impl Peer {
    fn spawn(scenario: &str, vtrn_port: u16, key: Option<&[u8; 32]>) -> Peer {
        let script = common::root().join("tests/mavlink/autopilot.py");
        let mut cmd = Command::new("python3");
        cmd.arg(script)
            .args(["--vtrn", &vtrn_port.to_string(), "--scenario", scenario])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped());
        if let Some(k) = key {
            let hex: String = k.iter().map(|b| format!("{b:02x}")).collect();
            cmd.args(["--key-hex", &hex]);
        }
        let mut child = cmd.spawn().expect("start autopilot.py");
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let first: Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
        let port = first["port"].as_u64().unwrap() as u16;
        let (tx, report) = mpsc::channel();
        std::thread::spawn(move || {
            if let Some(Ok(l)) = lines.next() {
                let _ = tx.send(l);
            }
        });
        Peer {
            child,
            port,
            report,
        }
    }

    fn go(&mut self) {
        writeln!(self.child.stdin.as_mut().unwrap(), "go").unwrap();
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Fix `i`: the truth's latitude/longitude, and the fix at [`FIX_ERROR_M`] from it.
fn test_fix(i: usize) -> ([f64; 2], Fix) {
    let ll = [47.25 + 1e-4 * i as f64, 9.34 + 1e-4 * i as f64];
    let (x, y) = frame().to_local(ll[0], ll[1]);
    let integrity = if i < CONVERGING {
        Integrity::Converging
    } else {
        Integrity::Converged
    };
    let fix = Fix {
        t_s: i as f64 * 0.2,
        xy_m: [x + FIX_ERROR_M[0], y + FIX_ERROR_M[1]],
        cov_m2: FIX_COV,
        lat_lon_deg: None,
        alt_m: Some(1500.0),
        integrity,
        latency_s: 0.01,
    };
    (ll, fix)
}

/// vtrn's side: polls the source and ticks the sink every 20 ms, hands over a fix
/// every 200 ms, until the peer reports (at most 12 s). Returns the events and report.
fn drive(input: &mut MavlinkIn, out: &mut MavlinkOut, peer: &Peer) -> (Vec<LinkEvent>, Value) {
    let start = Instant::now();
    let mut events = Vec::new();
    let mut sent = 0;
    let mut integrity = Integrity::Converging;
    while start.elapsed() < Duration::from_secs(12) {
        events.extend(
            input
                .poll(Duration::from_millis(20))
                .unwrap()
                .into_iter()
                .map(|a| a.event),
        );
        if sent < FIXES && start.elapsed() >= Duration::from_millis(200 * sent as u64 + 300) {
            let (_, fix) = test_fix(sent);
            integrity = fix.integrity;
            out.fix(&fix).unwrap();
            sent += 1;
        }
        out.tick(Instant::now(), integrity).unwrap();
        if let Ok(line) = peer.report.try_recv() {
            return (events, serde_json::from_str(&line).unwrap());
        }
    }
    panic!("autopilot.py sent no report within 12 s");
}

fn config(key: Option<[u8; 32]>) -> MavlinkConfig {
    MavlinkConfig {
        key,
        outputs: OutputSet {
            gps_input: true,
            odometry: true,
        },
        geo: Some(GeoConvert::local(frame())),
        ..MavlinkConfig::default()
    }
}

/// Runs `scenario` against a fresh source and sink; returns events, counters, report.
fn run(
    scenario: &str,
    key: Option<[u8; 32]>,
) -> (Vec<LinkEvent>, vtrn::online::link::LinkCounters, Value) {
    let cfg = config(key);
    let mut input = MavlinkIn::bind("udpin:127.0.0.1:0", &cfg).unwrap();
    let port = input.local_addr().unwrap().port();
    let mut peer = Peer::spawn(scenario, port, key.as_ref());
    let mut out = MavlinkOut::connect(&format!("udpout:127.0.0.1:{}", peer.port), &cfg).unwrap();
    peer.go();
    let (events, report) = drive(&mut input, &mut out, &peer);
    assert_eq!(out.counters().send_errors, 0);
    (events, input.counters(), report)
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn pymavlink_telemetry_in_counts_and_ignores_what_it_must() {
    if !pymavlink() {
        return;
    }
    let (events, c, report) = run("telemetry", None);
    assert_eq!(events.len(), 4, "{events:?}");
    let LinkEvent::Attitude {
        t_s,
        attitude:
            AirframeAttitude::Euler {
                roll_rad,
                pitch_rad,
                yaw_rad,
            },
    } = events[0]
    else {
        panic!("{:?}", events[0]);
    };
    assert!(
        close(t_s, 1.0, 1e-12)
            && close(roll_rad, 0.1, 1e-6)
            && close(pitch_rad, -0.05, 1e-6)
            && close(yaw_rad, 1.2, 1e-6)
    );
    let LinkEvent::Attitude {
        t_s,
        attitude: AirframeAttitude::Quaternion(q),
    } = events[1]
    else {
        panic!("{:?}", events[1]);
    };
    assert!(
        close(t_s, 1.01, 1e-12) && close(q.euler_angles().2, 0.5, 1e-6),
        "{q:?}"
    );
    assert_eq!(
        events[2],
        LinkEvent::Altimeter {
            t_s: 1.02,
            agl_m: 12.34
        }
    );
    assert_eq!(
        events[3],
        LinkEvent::Altitude {
            t_s: 1.03,
            alt_m: 1523.45
        }
    );
    // heartbeat, forward range, VFR_HUD after GLOBAL_POSITION_INT; out of range; two
    // wrong senders; truncated + CRC + 50 garbage datagrams.
    assert_eq!(
        (c.accepted, c.ignored, c.out_of_range, c.wrong_sender),
        (4, 3, 1, 2),
        "{c:?}"
    );
    assert_eq!(
        (c.malformed, c.unauthenticated, c.refused_commands),
        (52, 0, 0),
        "{c:?}"
    );
    check_outputs(&report);
}

/// What the autopilot decoded of vtrn's output in the telemetry scenario.
fn check_outputs(report: &Value) {
    assert_eq!(report["bad"], 0, "{report}");
    let hb: Vec<f64> = report["heartbeats"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_f64().unwrap())
        .collect();
    assert!(
        (3..=5).contains(&hb.len()),
        "heartbeats at {hb:?} over 3.5 s"
    );
    for w in hb.windows(2).skip(1) {
        assert!(close(w[1] - w[0], 1.0, 0.2), "heartbeat interval {hb:?}");
    }
    assert_eq!(report["heartbeat_type"][0], 18); // MAV_TYPE_ONBOARD_CONTROLLER
    assert_eq!(report["heartbeat_type"][1], 8); // MAV_AUTOPILOT_INVALID
    let status: Vec<&str> = report["status"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    assert_eq!(status, ["vtrn: converging", "vtrn: converged"]);
    let gps = report["gps"].as_array().unwrap();
    assert_eq!(gps.len(), FIXES, "{report}");
    let err = (FIX_ERROR_M[0].powi(2) + FIX_ERROR_M[1].powi(2)).sqrt();
    for (i, g) in gps.iter().enumerate() {
        let (truth, fix) = test_fix(i);
        let (lat, lon) = (
            g["lat"].as_f64().unwrap() / 1e7,
            g["lon"].as_f64().unwrap() / 1e7,
        );
        let (tx, ty) = frame().to_local(truth[0], truth[1]);
        let (x, y) = frame().to_local(lat, lon);
        let d = ((x - tx).powi(2) + (y - ty).powi(2)).sqrt();
        let acc = g["horiz_accuracy"].as_f64().unwrap();
        assert!(
            close(acc, 10.0, 1e-4) && d <= acc && close(d, err, 0.05),
            "fix {i}: {d} m off, accuracy {acc}"
        );
        assert!(close(
            g["hdop"].as_f64().unwrap(),
            164f64.sqrt() / 5.0,
            1e-5
        ));
        let want = if fix.integrity.usable() { 3 } else { 1 };
        assert_eq!(g["fix_type"], want, "fix {i}");
        assert_eq!(g["ignore_flags"], 1 | 4 | 8 | 16 | 32 | 128);
        assert_eq!(g["satellites"], 0);
        assert!(g["time_week"].as_u64().unwrap() > 2048);
    }
    let odo = report["odometry"].as_array().unwrap();
    assert_eq!(odo.len(), FIXES);
    for (i, o) in odo.iter().enumerate() {
        let (_, fix) = test_fix(i);
        assert!(
            close(o["x"].as_f64().unwrap(), fix.xy_m[1], 0.01)
                && close(o["y"].as_f64().unwrap(), fix.xy_m[0], 0.01)
        );
        assert_eq!(o["frame"], 1); // MAV_FRAME_LOCAL_NED
        assert_eq!(o["cov"], serde_json::json!([64.0, 0.0, 100.0]));
        assert_eq!(o["quality"], if fix.integrity.usable() { 100 } else { -1 });
    }
}

#[test]
fn pymavlink_signed_link_refuses_unsigned_forged_and_replayed_resets() {
    if !pymavlink() {
        return;
    }
    let (events, c, report) = run("security", Some(KEY));
    assert_eq!(events.len(), 3, "{events:?}");
    assert!(matches!(events[0], LinkEvent::Attitude { t_s, .. } if t_s == 2.0));
    let geo = GeoConvert::local(frame());
    let as_f32 = [
        RESET_LAT_LON[0] as f32 as f64,
        RESET_LAT_LON[1] as f32 as f64,
    ];
    for (event, ll, tol) in [(events[1], as_f32, 1e-6), (events[2], RESET_LAT_LON, 0.02)] {
        let LinkEvent::Reset { t_s, xy_m, sigma_m } = event else {
            panic!("{event:?}");
        };
        let want = geo.from_wgs84(ll).unwrap();
        assert!(
            close(xy_m[0], want[0], tol) && close(xy_m[1], want[1], tol),
            "{xy_m:?} vs {want:?}"
        );
        assert!(
            sigma_m == RESET_SIGMA_M && (2.0..3.0).contains(&t_s),
            "{event:?}"
        );
    }
    // unsigned reset, other key, replay, unsigned attitude; + the unsupported command.
    assert_eq!((c.unauthenticated, c.refused_commands), (4, 4), "{c:?}");
    assert_eq!(
        (c.accepted, c.ignored, c.malformed, c.wrong_sender),
        (3, 1, 0, 0),
        "{c:?}"
    );
    // ACKs: two accepted resets and the unsupported command, all correctly signed.
    assert_eq!(
        report["acks"],
        serde_json::json!([[43003, 0], [43003, 0], [31010, 3]]),
        "{report}"
    );
    assert_eq!(
        (report["bad"].as_u64(), report["unsigned"].as_u64()),
        (Some(0), Some(0)),
        "{report}"
    );
    assert!(!report["heartbeats"].as_array().unwrap().is_empty());
    assert_eq!(report["gps"].as_array().unwrap().len(), FIXES);
}

#[test]
fn peer_gone_counts_send_errors_and_never_fails() {
    let gone = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = gone.local_addr().unwrap().port();
    drop(gone);
    let mut out = MavlinkOut::connect(&format!("udpout:127.0.0.1:{port}"), &config(None)).unwrap();
    let t0 = Instant::now();
    for i in 0..20 {
        out.fix(&test_fix(i % FIXES).1).unwrap();
        out.tick(
            t0 + Duration::from_millis(100 * i as u64),
            Integrity::Converged,
        )
        .unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    let c = out.counters();
    // Loopback answers each datagram with an ICMP port-unreachable, which the next
    // send on the connected socket reports.
    assert!(c.send_errors >= 10, "{c:?}");
}

#[test]
fn listen_address_forms_and_wildcard_refused_unless_allowed() {
    let cfg = MavlinkConfig::default();
    let e = MavlinkIn::bind("udpin:0.0.0.0:0", &cfg)
        .err()
        .expect("wildcard refused");
    assert!(e.to_string().contains("every interface"), "{e}");
    assert!(MavlinkIn::bind("udpin:[::]:0", &cfg).is_err());
    let allowed = MavlinkConfig {
        allow_wildcard: true,
        ..MavlinkConfig::default()
    };
    let open = MavlinkIn::bind("udpin:0.0.0.0:0", &allowed).unwrap();
    assert!(open.local_addr().unwrap().ip().is_unspecified());
    for bad in [
        "tcp:127.0.0.1:5760",
        "udpin:127.0.0.1",
        "udpout:127.0.0.1:14550",
        "127.0.0.1:14550",
    ] {
        let e = MavlinkIn::bind(bad, &cfg)
            .err()
            .unwrap_or_else(|| panic!("{bad} accepted"));
        assert!(e.to_string().contains(bad), "{e}");
    }
    let e = MavlinkOut::connect(
        "udpout:127.0.0.1:14551",
        &MavlinkConfig {
            geo: None,
            ..config(None)
        },
    )
    .err();
    assert!(e
        .expect("GPS_INPUT without a conversion")
        .to_string()
        .contains("GPS_INPUT"));
}

/// Sends `datagrams` to a fresh source (from `sender`'s (system, component) view: the
/// source accepts only 1/1) and returns its events and counters.
fn feed(cfg: &MavlinkConfig, datagrams: &[Vec<u8>]) -> (usize, vtrn::online::link::LinkCounters) {
    let mut input = MavlinkIn::bind("udpin:127.0.0.1:0", cfg).unwrap();
    let to = input.local_addr().unwrap();
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut events = 0;
    for chunk in datagrams.chunks(64) {
        for d in chunk {
            s.send_to(d, to).unwrap();
        }
        events += input.poll(Duration::from_millis(20)).unwrap().len();
    }
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(300) {
        events += input.poll(Duration::from_millis(50)).unwrap().len();
    }
    (events, input.counters())
}

#[test]
fn mutated_and_random_datagrams_never_panic_nor_make_events() {
    use vtrn::online::mavlink::wire::Sender;
    let mut rng = common::SplitMix(26);
    let attitude = |t: u32| {
        mavlink::dialects::common::MavMessage::ATTITUDE(mavlink::dialects::common::ATTITUDE_DATA {
            time_boot_ms: t,
            roll: 0.1,
            ..Default::default()
        })
    };
    for key in [None, Some(KEY)] {
        let mut tx = Sender::new(1, 1, key, 0);
        let mut datagrams = Vec::new();
        for i in 0..600u32 {
            let mut d = tx.encode(&attitude(i));
            match i % 3 {
                0 => {
                    let at = rng.below(d.len());
                    d[at] ^= 1 << rng.below(8); // one flipped bit
                }
                1 => d.truncate(rng.below(d.len())), // cut anywhere (maybe empty)
                _ => d = (0..rng.below(300)).map(|_| rng.next_u64() as u8).collect(),
            }
            datagrams.push(d);
        }
        let (events, c) = feed(
            &MavlinkConfig {
                key,
                ..MavlinkConfig::default()
            },
            &datagrams,
        );
        assert_eq!(
            (events, c.accepted),
            (0, 0),
            "key {:?}: {c:?}",
            key.is_some()
        );
        assert!(c.malformed >= 300, "{c:?}");
        // The same frames intact are all accepted (the mutations made the difference).
        let mut tx = Sender::new(1, 1, key, 0);
        let good: Vec<Vec<u8>> = (0..50).map(|i| tx.encode(&attitude(i))).collect();
        let (events, c) = feed(
            &MavlinkConfig {
                key,
                ..MavlinkConfig::default()
            },
            &good,
        );
        assert_eq!((events, c.accepted, c.malformed), (50, 50, 0), "{c:?}");
    }
}

#[test]
fn signing_key_file_forms() {
    let dir = common::scratch("mavlink_key");
    let raw = dir.join("raw.key");
    std::fs::write(&raw, KEY).unwrap();
    assert_eq!(MavlinkConfig::read_key(&raw).unwrap(), KEY);
    let hex = dir.join("hex.key");
    let text: String = KEY.iter().map(|b| format!("{b:02X}")).collect();
    std::fs::write(&hex, format!("{text}\n")).unwrap();
    assert_eq!(MavlinkConfig::read_key(&hex).unwrap(), KEY);
    std::fs::write(&hex, &text[..62]).unwrap();
    let e = MavlinkConfig::read_key(&hex).unwrap_err();
    assert_eq!(
        e.format_kind(),
        Some(vtrn::error::FormatKind::WrongSize),
        "{e}"
    );
    std::fs::write(&hex, format!("{}zz", &text[..62])).unwrap();
    let e = MavlinkConfig::read_key(&hex).unwrap_err();
    assert!(
        e.to_string().contains("at byte 62") && e.to_string().contains("hex.key"),
        "{e}"
    );
}

#[test]
fn geo_convert_for_dems_utm_geographic_and_refused() {
    let geo = common::projected_dem(2, 2, vec![0.0; 4], 600_000.0, 1_000_000.0, 30.0, 30.0);
    let e = GeoConvert::for_dem(&geo).unwrap_err();
    assert!(e.to_string().contains("`test` (no EPSG code)"), "{e}");
    let swiss = vtrn::terrain::Dem::new(
        2,
        2,
        vec![0.0; 4],
        vtrn::terrain::Crs::Projected {
            epsg: Some(2056),
            description: "CH1903+ / LV95".into(),
        },
        2.7e6,
        1.2e6,
        25.0,
        25.0,
    )
    .unwrap();
    let e = GeoConvert::for_dem(&swiss).unwrap_err();
    assert!(e.to_string().contains("EPSG:2056 (CH1903+ / LV95)"), "{e}");
    let Some(path) = common::data_file("olinda_dem_utm25s.tif") else {
        return;
    };
    let dem = vtrn::terrain::io::geotiff::read(&path).unwrap();
    let g = GeoConvert::for_dem(&dem).unwrap();
    assert_eq!(g.describe(), "UTM 25S");
    // Olinda, Pernambuco, Brazil: about 8.0° S, 34.85° W.
    let [lat, lon] = g.to_wgs84(g.origin_xy_m);
    assert!(
        close(lat, -8.0, 0.2) && close(lon, -34.85, 0.2),
        "{lat}, {lon}"
    );
    let back = g.from_wgs84([lat, lon]).unwrap();
    // The series' round trip: about 1 mm.
    assert!(close(back[0], g.origin_xy_m[0], 1e-3) && close(back[1], g.origin_xy_m[1], 1e-3));
}
