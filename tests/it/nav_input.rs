//! The navigator's inputs from disk: TELEMETRY.csv (round trip, the two attitude
//! conventions, every bad input an error naming the file, line and column) and the
//! frames' times (`frames.csv` checked against the directory, or a frame rate).

use crate::common::scratch;
use nalgebra::{Unit, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};
use vtrn::nav::{frame_times, write_frames_csv, Telemetry};
use vtrn::vision::mount::AirframeAttitude;
use vtrn::FormatKind;

fn parse(text: &str) -> vtrn::Result<Telemetry> {
    Telemetry::parse(text.as_bytes(), Path::new("tele.csv"))
}

/// The error message of bad telemetry, checked to name the file.
fn refused(text: &str) -> (String, Option<FormatKind>) {
    let e = parse(text).unwrap_err();
    let m = e.to_string();
    assert!(m.starts_with("tele.csv"), "{m}");
    assert!(!m.contains('\n'), "{m}");
    (m, e.format_kind())
}

/// The unit quaternion of z-y-x Euler angles (degrees), composed from its three
/// elementary turns.
fn quaternion(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    let turn = |axis: Vector3<f64>, deg: f64| {
        UnitQuaternion::from_axis_angle(&Unit::new_normalize(axis), f64::to_radians(deg))
    };
    turn(Vector3::z(), yaw) * turn(Vector3::y(), pitch) * turn(Vector3::x(), roll)
}

fn max_diff(a: &AirframeAttitude, b: &AirframeAttitude) -> f64 {
    (a.body_to_ned().matrix() - b.body_to_ned().matrix())
        .abs()
        .max()
}

const GOOD: &str = "\
t_s,agl_m,alt_m,roll_deg,pitch_deg,yaw_deg,truth_x_m,truth_y_m
0,1500.5,2000,0.5,-1.25,359.5,100,200
0.02,,,0.6,-1.2,359.4,,
0.1,1501,2000.25,,,,101.5,203
";

#[test]
fn a_good_file_round_trips() {
    let t = parse(GOOD).unwrap();
    assert_eq!(t.rows.len(), 3);
    assert_eq!(t.rows[1].line, 3);
    assert_eq!(t.rows[1].agl_m, None);
    assert_eq!(t.rows[2].attitude, None);
    assert_eq!(t.rows[0].truth, Some([100.0, 200.0]));
    assert_eq!(t.end_s(), Some(0.1));
    let back = parse(&t.to_csv()).unwrap();
    assert_eq!(back.rows.len(), t.rows.len());
    for (a, b) in t.rows.iter().zip(&back.rows) {
        assert_eq!(
            (a.line, a.t_s, a.agl_m, a.alt_m, a.truth),
            (b.line, b.t_s, b.agl_m, b.alt_m, b.truth)
        );
        match (a.attitude, b.attitude) {
            (Some(x), Some(y)) => assert!(max_diff(&x, &y) < 1e-12, "{x:?} {y:?}"),
            (x, y) => assert_eq!(x, y),
        }
    }
    // Quaternion rows, columns in another order, and a file with only times.
    let q = quaternion(1.0, 2.0, 3.0);
    let text = format!("qz,t_s,qx,qy,qw\n{},5,{},{},{}\n", q.k, q.i, q.j, q.w);
    let t = parse(&text).unwrap();
    let back = parse(&t.to_csv()).unwrap();
    assert_eq!(back, t);
    assert!(
        t.to_csv().starts_with("t_s,qw,qx,qy,qz\n"),
        "{}",
        t.to_csv()
    );
    assert_eq!(parse("t_s\n1\n2\n").unwrap().to_csv(), "t_s\n1\n2\n");
}

#[test]
fn euler_and_quaternion_rows_give_the_same_attitude() {
    for (r, p, y) in [(0.0, 0.0, 0.0), (2.5, -3.0, 271.0), (-30.0, 60.0, -120.0)] {
        let q = quaternion(r, p, y);
        let text = format!(
            "t_s,roll_deg,pitch_deg,yaw_deg,qw,qx,qy,qz\n0,{r},{p},{y},,,,\n1,,,,{},{},{},{}\n",
            q.w, q.i, q.j, q.k
        );
        let t = parse(&text).unwrap();
        let (e, q) = (t.rows[0].attitude.unwrap(), t.rows[1].attitude.unwrap());
        assert!(matches!(e, AirframeAttitude::Euler { .. }), "{e:?}");
        assert!(matches!(q, AirframeAttitude::Quaternion(_)), "{q:?}");
        assert!(
            max_diff(&e, &q) < 1e-12,
            "{r} {p} {y}: {}",
            max_diff(&e, &q)
        );
    }
    // A quaternion rounded to 4 decimals is normalised; one with a wrong norm is refused.
    let t = parse("t_s,qw,qx,qy,qz\n0,0.7071,0,0,0.7071\n").unwrap();
    let AirframeAttitude::Quaternion(q) = t.rows[0].attitude.unwrap() else {
        panic!("not a quaternion")
    };
    assert!((q.angle().to_degrees() - 90.0).abs() < 1e-9);
    let (m, _) = refused("t_s,qw,qx,qy,qz\n0,1,0,0,0.1\n");
    assert!(
        m.contains("line 2, column `qw`") && m.contains("|q|"),
        "{m}"
    );
}

#[test]
fn bad_telemetry_names_the_line_and_column() {
    use FormatKind::{BadValue, Header, Missing, NotNumeric};
    // (file, what the error must say, its kind).
    let cases: [(&str, &[&str], Option<FormatKind>); 13] = [
        // An unknown column (a typo), named with all the unknown ones.
        (
            "t_s,agl_m,rol_deg,yawdeg\n0,1,2,3\n",
            &["line 1", "`rol_deg`, `yawdeg`"],
            Some(Header),
        ),
        // Two of the three angles: in the header, and on a row.
        (
            "t_s,roll_deg,pitch_deg\n0,1,2\n",
            &["line 1", "yaw_deg"],
            Some(Missing),
        ),
        (
            "t_s,roll_deg,pitch_deg,yaw_deg\n0,1,2,3\n1,1,,3\n",
            &["line 3, column `pitch_deg`"],
            Some(Missing),
        ),
        // Not a number.
        (
            "t_s,agl_m\n0,1500\n1,15OO\n",
            &["line 3, column `agl_m`", "15OO"],
            Some(NotNumeric),
        ),
        // Out of range: the altimeter, the pitch.
        (
            "t_s,agl_m\n0,1500\n1,-3\n",
            &["line 3, column `agl_m`", "-3"],
            Some(BadValue),
        ),
        (
            "t_s,pitch_deg,roll_deg,yaw_deg\n0,91,0,0\n",
            &["line 2, column `pitch_deg`"],
            Some(BadValue),
        ),
        // A time going backwards, and a repeated one: both times and lines named.
        (
            "t_s,agl_m\n0,1500\n2,1500\n1.5,1500\n",
            &["line 4, column `t_s`", "1.5", "2 s on line 3"],
            Some(BadValue),
        ),
        (
            "t_s,agl_m\n0,1500\n1,1500\n1,1501\n",
            &["line 4, column `t_s`", "repeats 1 s"],
            Some(BadValue),
        ),
        // A row with a missing field, an empty time, no t_s column, no rows.
        ("t_s,agl_m\n0,1500\n1\n", &["line 3"], None),
        (
            "t_s,agl_m\n,1500\n",
            &["line 2, column `t_s`"],
            Some(Missing),
        ),
        ("agl_m\n1500\n", &["t_s"], Some(Missing)),
        ("t_s,agl_m\n", &["no rows"], Some(Missing)),
        // The same attitude twice on a row.
        (
            "t_s,roll_deg,pitch_deg,yaw_deg,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n",
            &["line 2", "twice"],
            Some(BadValue),
        ),
    ];
    for (text, says, kind) in cases {
        let (m, k) = refused(text);
        for s in says {
            assert!(m.contains(s), "{text:?}: `{s}` not in {m}");
        }
        if kind.is_some() {
            assert_eq!(k, kind, "{m}");
        }
    }
}

#[test]
fn telemetry_read_names_a_missing_file() {
    let e = Telemetry::read(Path::new("/nonexistent/tele.csv")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/tele.csv"), "{e}");
}

/// A frame directory with the (undecoded) images `names`.
fn frame_dir(test: &str, names: &[&str]) -> PathBuf {
    let dir = scratch(test);
    for n in names {
        std::fs::write(dir.join(n), b"not decoded here").unwrap();
    }
    dir
}

#[test]
fn frame_times_from_a_frames_csv_or_a_rate() {
    let dir = frame_dir("nav-frames-good", &["b.png", "a.png", "c.JPG"]);
    std::fs::write(dir.join("notes.txt"), b"not a frame").unwrap();
    // Without frames.csv: name order at k / rate.
    let f = frame_times(&dir, None, Some(4.0)).unwrap();
    let names: Vec<_> = f
        .iter()
        .map(|(p, t)| (p.file_name().unwrap().to_str().unwrap(), *t))
        .collect();
    assert_eq!(names, [("a.png", 0.0), ("b.png", 0.25), ("c.JPG", 0.5)]);
    // A frames.csv written and read back, in its own (time) order.
    let csv = dir.join("frames.csv");
    let listed = [
        ("c.JPG".to_string(), 0.5),
        ("a.png".into(), 1.25),
        ("b.png".into(), 2.0),
    ];
    write_frames_csv(&csv, &listed).unwrap();
    let f = frame_times(&dir, Some(&csv), None).unwrap();
    assert_eq!(f.len(), 3);
    for ((p, t), (n, want)) in f.iter().zip(&listed) {
        assert_eq!((p, t), (&dir.join(n), want));
    }
    assert_eq!(vtrn::nav::default_frames_csv(&dir), Some(csv.clone()));
    // Both, or neither: the error says what to give.
    let e = frame_times(&dir, Some(&csv), Some(1.0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("--frame-rate or a frames.csv"), "{e}");
    let e = frame_times(&dir, None, None).unwrap_err().to_string();
    assert!(e.contains("--frame-rate or a frames.csv"), "{e}");
    assert!(frame_times(&dir, None, Some(0.0)).is_err());
}

#[test]
fn bad_frames_csv_names_the_csv_line_and_file() {
    let dir = frame_dir("nav-frames-bad", &["f0.png", "f1.png", "f2.png"]);
    let csv = dir.join("frames.csv");
    let refused = |text: &str| {
        std::fs::write(&csv, text).unwrap();
        let m = frame_times(&dir, Some(&csv), None).unwrap_err().to_string();
        assert!(m.contains(csv.to_str().unwrap()), "{m}");
        m
    };
    // An image of the directory left out.
    let m = refused("frame,t_s\nf0.png,0\nf1.png,1\n");
    assert!(m.contains("f2.png") && m.contains("no row"), "{m}");
    // A listed file that is not there.
    let m = refused("frame,t_s\nf0.png,0\nf1.png,1\nf9.png,2\nf2.png,3\n");
    assert!(
        m.contains("line 4, column `frame`") && m.contains("f9.png"),
        "{m}"
    );
    // Times going backwards, and repeated.
    let m = refused("frame,t_s\nf0.png,0\nf1.png,2\nf2.png,1\n");
    assert!(
        m.contains("line 4, column `t_s`") && m.contains("goes back"),
        "{m}"
    );
    let m = refused("frame,t_s\nf0.png,0\nf1.png,1\nf2.png,1\n");
    assert!(
        m.contains("line 4, column `t_s`") && m.contains("repeats"),
        "{m}"
    );
    // A frame listed twice, a path instead of a name, a bad header, a bad time.
    let m = refused("frame,t_s\nf0.png,0\nf0.png,1\n");
    assert!(m.contains("line 3") && m.contains("twice"), "{m}");
    let m = refused("frame,t_s\n../f0.png,0\n");
    assert!(m.contains("line 2") && m.contains("not a file name"), "{m}");
    let m = refused("frame,time\nf0.png,0\n");
    assert!(m.contains("line 1") && m.contains("time"), "{m}");
    let m = refused("frame,t_s\nf0.png,soon\n");
    assert!(m.contains("line 2, column `t_s`"), "{m}");
}
