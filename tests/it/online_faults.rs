//! The online runner's faults, each with its own outcome: a telemetry gap (stale, no
//! fix handed over), a frame that fails the VO, a half-written frame, frames out of
//! order, a clock jump (frames forward, telemetry back), the fix output's peer gone, a
//! full disk under --record, frames faster than the navigator (dropped, the newest
//! kept; the navigator across the longer interval), a reset.

use crate::common::online::{flight, navigator, Setup};
use crate::common::read_csv;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use vtrn::error::{Error, Result};
use vtrn::nav::offline::navigate;
use vtrn::nav::Telemetry;
use vtrn::online::csv_source::CsvSource;
use vtrn::online::follow::{Discard, FollowOptions, Follower};
use vtrn::online::link::{Arrived, Fix, FixSink, LinkCounters, LinkEvent, TelemetrySource};
use vtrn::online::order::TelemetryQueue;
use vtrn::online::record::Recorder;
use vtrn::pmf::integrity::Integrity;
use vtrn::vision::image::load_luminance;

/// A sink that counts the fixes it is given, or refuses each (a peer gone).
#[derive(Default)]
struct TestSink {
    fixes: Vec<Fix>,
    fail: bool,
    ticks: u64,
}

impl FixSink for TestSink {
    fn fix(&mut self, fix: &Fix) -> Result<()> {
        if self.fail {
            let e = std::io::Error::from(std::io::ErrorKind::ConnectionRefused);
            return Err(Error::io("udpout:127.0.0.1:9", e));
        }
        self.fixes.push(*fix);
        Ok(())
    }
    fn tick(&mut self, _now: Instant, _integrity: Integrity) -> Result<()> {
        self.ticks += 1;
        Ok(())
    }
    fn counters(&self) -> LinkCounters {
        LinkCounters::default()
    }
}

/// A source that gives one batch of events per poll, then is finished.
struct Batches(std::collections::VecDeque<Vec<LinkEvent>>);

impl TelemetrySource for Batches {
    fn poll(&mut self, _timeout: Duration) -> Result<Vec<Arrived>> {
        let at = Instant::now();
        let b = self.0.pop_front().unwrap_or_default();
        Ok(b.into_iter().map(|event| Arrived { at, event }).collect())
    }
    fn counters(&self) -> LinkCounters {
        LinkCounters::default()
    }
    fn finished(&self) -> bool {
        self.0.is_empty()
    }
}

/// The flight's telemetry as events (attitude, altimeter, altitude per row).
fn events(dir: &Path) -> Vec<LinkEvent> {
    let tel = Telemetry::read(&dir.join("log.telemetry.csv")).unwrap();
    let mut out = Vec::new();
    for r in &tel.rows {
        out.push(LinkEvent::Attitude {
            t_s: r.t_s,
            attitude: r.attitude.unwrap(),
        });
        out.push(LinkEvent::Altimeter {
            t_s: r.t_s,
            agl_m: r.agl_m.unwrap(),
        });
        out.push(LinkEvent::Altitude {
            t_s: r.t_s,
            alt_m: r.alt_m.unwrap(),
        });
    }
    out
}

fn all_at_once(dir: &Path) -> CsvSource {
    CsvSource::new(
        Telemetry::read(&dir.join("log.telemetry.csv")).unwrap(),
        0.0,
    )
    .unwrap()
}

/// Rewrites frames.csv with the time of each frame from `times`.
fn retime(dir: &Path, times: &[f64]) {
    let mut s = String::from("frame,t_s\n");
    for (k, t) in times.iter().enumerate() {
        s.push_str(&format!("frame_{k:04}.png,{t}\n"));
    }
    std::fs::write(dir.join("frames/frames.csv"), s).unwrap();
}

/// Telemetry without the rows at t = 2, 3, 4: those frames are stale (no reading within
/// 0.5 s before them), say so in the log and give no fix; the rest give theirs.
#[test]
fn a_telemetry_gap_makes_the_fix_stale_and_withheld() {
    let dir = flight("online-gap");
    let mut tel = Telemetry::read(&dir.join("log.telemetry.csv")).unwrap();
    tel.rows.retain(|r| !(1.5..4.5).contains(&r.t_s));
    tel.write(&dir.join("log.telemetry.csv")).unwrap();
    let stop = AtomicBool::new(false);
    let mut sink = TestSink::default();
    let mut setup = Setup::new(dir.join("frames"), &stop);
    setup.opts.stale_s = 0.5;
    setup.sinks.push(&mut sink);
    let ran = setup.run(&dir, &mut all_at_once(&dir));
    assert_eq!(ran.summary.frames_processed, 7);
    assert_eq!(ran.summary.frames_stale, 3);
    let stale: Vec<bool> = ran
        .rows
        .iter()
        .map(|r| r["stale"].as_bool().unwrap())
        .collect();
    assert_eq!(stale, [false, false, true, true, true, false, false]);
    assert_ne!(ran.rows[3]["status"], "ok", "no readings at t = 3");
    let times: Vec<f64> = sink.fixes.iter().map(|f| f.t_s).collect();
    assert_eq!(times, [0.0, 1.0, 5.0, 6.0], "no fix while stale");
}

/// A blank frame fails the VO: its row says vo_failed, its estimate is finite, the
/// next frame is navigated across it.
#[test]
fn a_frame_that_fails_the_vo_is_bridged() {
    let dir = flight("online-vo-fail");
    let p = dir.join("frames/frame_0003.png");
    let (w, h) = image::image_dimensions(&p).unwrap();
    image::GrayImage::from_pixel(w, h, image::Luma([128]))
        .save(&p)
        .unwrap();
    let stop = AtomicBool::new(false);
    let ran = Setup::new(dir.join("frames"), &stop).run(&dir, &mut all_at_once(&dir));
    assert_eq!(ran.summary.frames_processed, 7);
    let status = |k: usize| ran.rows[k]["status"].as_str().unwrap().to_string();
    assert!(status(3).starts_with("vo_failed"), "{}", status(3));
    assert_eq!(status(4), "ok");
    assert!(ran
        .rows
        .iter()
        .all(|r| r["x_m"].as_f64().unwrap().is_finite()));
}

/// A frame written in place, half at first: not read while incomplete (no PNG end,
/// or a decode failure while its size is stable), read whole once complete; one that
/// stays half-written is given up as unreadable after the retries.
#[test]
fn a_half_written_frame_is_never_read_half_way() {
    let dir = flight("online-half");
    let live = dir.join("live");
    std::fs::create_dir_all(&live).unwrap();
    let whole = std::fs::read(dir.join("frames/frame_0000.png")).unwrap();
    let opts = FollowOptions {
        settle: Duration::from_millis(40),
        retries: 3,
        keep_all: true,
    };
    let mut f = Follower::new(&live, opts).unwrap();
    let target = live.join("a.png");
    std::fs::write(&target, &whole[..whole.len() / 2]).unwrap();
    f.scan(Instant::now()).unwrap();
    assert!(
        f.take(Instant::now()).is_none(),
        "no end marker, not settled"
    );
    std::thread::sleep(Duration::from_millis(60));
    f.scan(Instant::now()).unwrap();
    assert!(
        f.take(Instant::now()).is_none(),
        "settled but does not decode: tried again later"
    );
    std::fs::write(&target, &whole).unwrap();
    f.scan(Instant::now()).unwrap();
    let got = f.take(Instant::now()).expect("whole now");
    assert_eq!(got.bytes, whole);
    assert_eq!(
        got.image,
        load_luminance(&dir.join("frames/frame_0000.png")).unwrap()
    );

    std::fs::write(live.join("b.png"), &whole[..whole.len() / 3]).unwrap();
    let t0 = Instant::now();
    let mut given_up = Vec::new();
    while given_up.is_empty() && t0.elapsed() < Duration::from_secs(5) {
        f.scan(Instant::now()).unwrap();
        assert!(f.take(Instant::now()).is_none());
        given_up = f.discards();
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(given_up.len(), 1);
    assert_eq!(given_up[0].0, "b.png");
    assert!(
        matches!(given_up[0].1, Discard::Unreadable(_)),
        "{:?}",
        given_up[0].1
    );
}

/// Frames faster than the navigator: the newest ready frame is taken, the older ones
/// dropped and reported; a frame that appears with a name before the last taken is out
/// of order. In the runner: all seven frames there at once, one navigated (the newest),
/// six dropped, each with its row.
#[test]
fn frames_faster_than_the_navigator_are_dropped_newest_kept() {
    let dir = flight("online-drop");
    let live = dir.join("live");
    std::fs::create_dir_all(&live).unwrap();
    let src = dir.join("frames/frame_0000.png");
    for n in ["f2.png", "f4.png"] {
        std::fs::copy(&src, live.join(n)).unwrap();
    }
    let mut f = Follower::new(&live, FollowOptions::default()).unwrap();
    f.scan(Instant::now()).unwrap();
    assert_eq!(f.take(Instant::now()).unwrap().name, "f4.png");
    assert_eq!(f.discards(), [("f2.png".to_string(), Discard::Dropped)]);
    std::fs::copy(&src, live.join("f3.png")).unwrap();
    f.scan(Instant::now()).unwrap();
    assert!(f.take(Instant::now()).is_none());
    assert_eq!(f.discards(), [("f3.png".to_string(), Discard::OutOfOrder)]);

    let stop = AtomicBool::new(false);
    let mut setup = Setup::new(dir.join("frames"), &stop);
    setup.follow.keep_all = false;
    let ran = setup.run(&dir, &mut all_at_once(&dir));
    assert_eq!(ran.summary.frames_processed, 1);
    assert_eq!(ran.summary.frames_dropped, 6);
    assert_eq!(ran.steps[0].0, "frame_0006.png");
    let dropped = ran.rows.iter().filter(|r| r["status"] == "dropped").count();
    assert_eq!(dropped, 6);
}

/// The navigator across the longer intervals that dropping makes: every other frame of
/// the flight still gives terrain VO steps and ok statuses.
#[test]
fn the_navigator_bridges_dropped_frames() {
    let dir = flight("online-bridge");
    let (mut nav, camera, _) = navigator(&dir);
    let tel = Telemetry::read(&dir.join("log.telemetry.csv")).unwrap();
    let rows = read_csv(&dir.join("frames/frames.csv"));
    let frames: Vec<(f64, std::path::PathBuf)> = rows
        .iter()
        .step_by(2)
        .map(|r| {
            (
                r["t_s"].parse().unwrap(),
                dir.join("frames").join(&r["frame"]),
            )
        })
        .collect();
    let images = frames.iter().map(|(t, p)| (*t, move || load_luminance(p)));
    let steps = navigate(&mut nav, &tel, &camera.mount, 0.05, images, |_| {}).unwrap();
    assert_eq!(steps.len(), 4);
    for s in &steps[1..] {
        assert_eq!(s.status.name(), "ok", "t = {}", s.t_s);
        assert_eq!(s.vo.unwrap().method.name(), "terrain", "t = {}", s.t_s);
    }
}

/// A frame whose time is not after the last navigated one (frames.csv going back) is
/// skipped as out of order; the frames after it are navigated.
#[test]
fn a_frame_earlier_than_the_last_is_skipped() {
    let dir = flight("online-order");
    retime(&dir, &[0.0, 1.0, 2.0, 1.5, 4.0, 5.0, 6.0]);
    let stop = AtomicBool::new(false);
    let ran = Setup::new(dir.join("frames"), &stop).run(&dir, &mut all_at_once(&dir));
    assert_eq!(ran.summary.frames_processed, 6);
    assert_eq!(ran.summary.frames_out_of_order, 1);
    let skipped: Vec<&str> = ran
        .rows
        .iter()
        .filter(|r| r["status"] == "out_of_order")
        .map(|r| r["frame"].as_str().unwrap())
        .collect();
    assert_eq!(skipped, ["frame_0003.png"]);
}

/// The frames' clock jumps forward by ~1000 s: the frames after it have no telemetry
/// (stale, no fix) and finite estimates. The telemetry's clock jumps back (a reboot):
/// readings at or before what the frames took are late, counted, never given.
#[test]
fn a_clock_jump_is_stale_or_late_never_nan() {
    let dir = flight("online-jump");
    retime(&dir, &[0.0, 1.0, 2.0, 1000.0, 1001.0, 1002.0, 1003.0]);
    let stop = AtomicBool::new(false);
    let mut sink = TestSink::default();
    let mut setup = Setup::new(dir.join("frames"), &stop);
    setup.sinks.push(&mut sink);
    let ran = setup.run(&dir, &mut all_at_once(&dir));
    assert_eq!(ran.summary.frames_processed, 7);
    assert_eq!(ran.summary.frames_stale, 4);
    assert_eq!(sink.fixes.len(), 3);
    for r in &ran.rows {
        for k in ["x_m", "y_m", "var_x_m2", "var_y_m2"] {
            assert!(r[k].as_f64().unwrap().is_finite(), "{k} in {r}");
        }
    }

    let ev = events(&dir);
    let mut q = TelemetryQueue::new(0.0);
    let at = Instant::now();
    let wrap = |e: &[LinkEvent]| {
        e.iter()
            .map(|&event| Arrived { at, event })
            .collect::<Vec<_>>()
    };
    q.ingest(&wrap(&ev[..12]));
    assert_eq!(q.take_until(3.05).len(), 12);
    let back: Vec<LinkEvent> = ev[12..]
        .iter()
        .map(|e| match *e {
            LinkEvent::Altimeter { t_s, agl_m } => LinkEvent::Altimeter {
                t_s: t_s - 3.5,
                agl_m,
            },
            LinkEvent::Altitude { t_s, alt_m } => LinkEvent::Altitude {
                t_s: t_s - 3.5,
                alt_m,
            },
            LinkEvent::Attitude { t_s, attitude } => LinkEvent::Attitude {
                t_s: t_s - 3.5,
                attitude,
            },
            r => r,
        })
        .collect();
    q.ingest(&wrap(&back));
    assert_eq!(q.counters.late, 9, "rows 4, 5, 6 moved to 0.5, 1.5, 2.5 s");
    assert_eq!(q.held(), 0);
}

/// The fix output's peer gone: every fix refused, counted, warned about once; the run
/// navigates every frame and another sink gets every fix.
#[test]
fn a_fix_output_that_fails_is_counted_and_the_run_goes_on() {
    let dir = flight("online-peer");
    let stop = AtomicBool::new(false);
    let (mut gone, mut ok) = (
        TestSink {
            fail: true,
            ..Default::default()
        },
        TestSink::default(),
    );
    let mut setup = Setup::new(dir.join("frames"), &stop);
    setup.sinks.push(&mut gone);
    setup.sinks.push(&mut ok);
    let ran = setup.run(&dir, &mut all_at_once(&dir));
    assert_eq!(ran.summary.frames_processed, 7);
    assert_eq!(ran.summary.sink_errors, 7);
    assert_eq!(
        ran.status.matches("warning: fix output").count(),
        1,
        "{}",
        ran.status
    );
    assert_eq!(ok.fixes.len(), 7);
    assert!(ok.ticks > 0, "ticks for the heartbeat");
}

/// A full disk under --record (an injected write error): said once, in the summary,
/// and every frame is navigated.
#[test]
fn a_full_disk_under_record_stops_the_recording_not_the_run() {
    let dir = flight("online-full");
    let stop = AtomicBool::new(false);
    let mut setup = Setup::new(dir.join("frames"), &stop);
    let rec = Recorder::create(&dir.join("rec"), Instant::now()).unwrap();
    setup.record = Some(rec.with_byte_budget(4096));
    let ran = setup.run(&dir, &mut all_at_once(&dir));
    assert_eq!(ran.summary.frames_processed, 7);
    let why = ran
        .summary
        .record_failed
        .clone()
        .expect("the recording stopped");
    assert!(why.contains("no space left"), "{why}");
    assert_eq!(
        ran.status.matches("--record stopped").count(),
        1,
        "{}",
        ran.status
    );
}

/// A reset mid-flight to a fix 500 m east of the estimate: the next frame starts again
/// from it (no VO step, the estimate within 3σ of the fix), counted in the summary.
#[test]
fn a_reset_reinitialises_the_filter() {
    let dir = flight("online-reset");
    let ev = events(&dir);
    let (first, _, _) = navigator(&dir);
    let mean = first.filter().prior().mean;
    let fix = [mean[0] + 500.0, mean[1]];
    let mut batches: std::collections::VecDeque<Vec<LinkEvent>> = [ev].into_iter().collect();
    for _ in 0..3 {
        batches.push_back(Vec::new());
    }
    batches.push_back(vec![LinkEvent::Reset {
        t_s: 3.0,
        xy_m: fix,
        sigma_m: 50.0,
    }]);
    let stop = AtomicBool::new(false);
    let ran = Setup::new(dir.join("frames"), &stop).run(&dir, &mut Batches(batches));
    assert_eq!(ran.summary.resets, 1, "{}", ran.status);
    assert_eq!(ran.summary.frames_processed, 7);
    let restarted: Vec<usize> = (1..7).filter(|&k| ran.steps[k].1.vo.is_none()).collect();
    assert_eq!(restarted.len(), 1, "one frame starts again");
    let m = ran.steps[restarted[0]].1.estimate.moments.mean;
    let d = ((m[0] - fix[0]).powi(2) + (m[1] - fix[1]).powi(2)).sqrt();
    assert!(d < 150.0, "{d} m from the reset's fix");
    let before = ran.steps[restarted[0] - 1].1.estimate.moments.mean;
    assert!(
        (before[0] - fix[0]).abs() > 300.0,
        "the estimate before was elsewhere"
    );
}
