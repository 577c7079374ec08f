//! A stable-Rust fuzz harness over every reader: byte and token mutations of seed
//! inputs for the DEM formats (GeoTIFF, DTED, HGT, Esri ASCII), the sensor-log CSV, the
//! filter and scenario TOML, the homography JSON and camera frames (PNG, JPEG; with
//! issue 29's image bomb and a waypoint scenario among the seeds).
//!
//! Each case mutates one seed (bit flips, interesting bytes, insertions, deletions,
//! duplicated chunks, truncation, and for text formats numbers replaced by extreme
//! ones) and feeds it to the reader. Outcomes: **read** (the result is then checked
//! for silently wrong values: finite geometry within range, finite statistics,
//! orthonormal rotations), **refused** (the error must be one line naming the
//! input), **panic**, and in the long run **abort** (the worker process died) and
//! **hang** (no progress for [`HANG_S`] seconds).
//!
//! - `fuzz_short` (part of `cargo test`): a few hundred cases per target in-process,
//!   a couple of seconds.
//! - `fuzz_long` (ignored): worker processes under a 4 GiB address-space cap, for
//!   `VTRN_FUZZ_SECS` seconds (default 1800), printing the counts:
//!
//! ```text
//! VTRN_FUZZ_SECS=1800 VTRN_DATA_DIR=/path/to/shared/data \
//!   cargo test --release --test it fuzz::fuzz_long -- --ignored --nocapture
//! ```

use crate::common::{self, SplitMix as Rng};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use vtrn::terrain::{io, Crs, Dem, SPACING_RANGE_M};

/// Seconds without progress after which a worker counts as hung.
const HANG_S: u64 = 20;
/// The worker's address-space cap (bytes): the campaign's 4 GB.
const MEMORY_CAP: u64 = 4 << 30;
/// Cases per worker process in the long run.
const WORKER_BATCH: u64 = 2000;

/// The outcome of one case.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outcome {
    Read,
    Refused,
    /// Read, but the result breaks an invariant (the string says which).
    Wrong,
    /// Refused with a message of several lines or not naming the input.
    BadMessage,
    Panic,
}

impl Outcome {
    fn name(self) -> &'static str {
        match self {
            Outcome::Read => "read",
            Outcome::Refused => "refused",
            Outcome::Wrong => "wrong",
            Outcome::BadMessage => "badmsg",
            Outcome::Panic => "panic",
        }
    }
}

/// What a reader made of an input: Ok(None) read and sound, Ok(Some(why)) read but
/// silently wrong, Err(message) refused.
type Verdict = Result<Option<String>, String>;

/// A reader under test: its name, the file name it is given, whether its input is text
/// (token mutations apply) and the function.
struct Target {
    name: &'static str,
    file: &'static str,
    text: bool,
    /// A TOML config: a range error names the key rather than the file.
    toml: bool,
    run: fn(&Path, &[u8], &Path) -> Verdict,
    seeds: Vec<Vec<u8>>,
}

/// Invariants of a DEM that was read: geometry finite and within range, heights
/// finite or void, statistics finite when there is data.
fn check_dem(r: vtrn::Result<Dem>) -> Verdict {
    let dem = r.map_err(|e| e.to_string())?;
    let (sx, sy) = dem.spacing_m();
    let (lo, hi) = SPACING_RANGE_M;
    if !(sx >= lo && sx <= hi && sy >= lo && sy <= hi) {
        return Ok(Some(format!("spacing {sx} × {sy} m")));
    }
    let (a, b, c, d) = dem.map_extent();
    if ![a, b, c, d].iter().all(|v| v.is_finite()) {
        return Ok(Some(format!("extent {a} {b} {c} {d}")));
    }
    if dem.heights().iter().any(|h| h.is_infinite()) {
        return Ok(Some("infinite height".into()));
    }
    let s = dem.stats();
    if s.void_fraction < 1.0 && !(s.min_m.is_finite() && s.max_m.is_finite()) {
        return Ok(Some(format!("stats {s:?}")));
    }
    Ok(None)
}

fn run_tiff(p: &Path, b: &[u8], _: &Path) -> Verdict {
    check_dem(io::geotiff::decode(p, b))
}
fn run_dted(p: &Path, b: &[u8], _: &Path) -> Verdict {
    check_dem(io::dted::parse(b, p))
}
fn run_hgt(p: &Path, b: &[u8], _: &Path) -> Verdict {
    check_dem(io::hgt::parse(b, p))
}
fn run_asc(p: &Path, b: &[u8], _: &Path) -> Verdict {
    check_dem(io::asc::parse(b, p, common::projected()))
}
fn run_log(p: &Path, b: &[u8], _: &Path) -> Verdict {
    vtrn::sensor_log::parse(b, p)
        .map(|_| None)
        .map_err(|e| e.to_string())
}
/// The TOML readers take a file: the input is written to `scratch` first.
fn run_filter(p: &Path, b: &[u8], scratch: &Path) -> Verdict {
    let f = scratch.join(p.file_name().unwrap());
    std::fs::write(&f, b).unwrap();
    vtrn::pmf::config::FilterFile::load(&f)
        .map(|_| None)
        .map_err(|e| e.to_string())
}
/// A camera frame: decoded only within the pixel limit (an image bomb is refused from
/// its header), luminance finite in [0, 1].
fn run_image(p: &Path, b: &[u8], _: &Path) -> Verdict {
    let g = vtrn::vision::image::decode_luminance(b, p).map_err(|e| e.to_string())?;
    if (g.width * g.height) as u64 > vtrn::vision::image::MAX_FRAME_PIXELS {
        return Ok(Some(format!("decoded {} × {} px", g.width, g.height)));
    }
    if g.data.iter().any(|v| !(0.0..=1.0).contains(v)) {
        return Ok(Some("luminance outside [0, 1]".into()));
    }
    Ok(None)
}

/// Image seeds: a small grey PNG, a small JPEG, and a JPEG whose header claims
/// 20000 × 20000 px (issue 29's bomb).
fn seed_images() -> Vec<Vec<u8>> {
    let img = image::GrayImage::from_fn(32, 24, |x, y| image::Luma([(x * 7 + y * 5) as u8]));
    let enc = |f: image::ImageFormat| {
        let mut out = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut out), f)
            .unwrap();
        out
    };
    let png = enc(image::ImageFormat::Png);
    let jpg = enc(image::ImageFormat::Jpeg);
    let mut bomb = jpg.clone();
    let sof = bomb.windows(2).position(|m| m == [0xFF, 0xC0]).unwrap();
    bomb[sof + 5..sof + 9].copy_from_slice(&[0x4E, 0x20, 0x4E, 0x20]);
    vec![png, jpg, bomb]
}

/// A scenario flown along waypoints (issue 29: waypoints at 1e308 m aborted).
const WAYPOINT_SCENARIO: &str = "[terrain]\npreset = \"rough\"\nsize_m = [5000.0, 5000.0]\n[trajectory]\nwaypoints_m = [[0, -1800], [300, 0], [0, 1800]]\nspeed_mps = 30\n";

fn run_scenario(p: &Path, b: &[u8], _: &Path) -> Verdict {
    let text = String::from_utf8_lossy(b);
    vtrn::sim::scenario::Scenario::parse(&text, p)
        .map(|_| None)
        .map_err(|e| e.to_string())
}
/// Homography output: every rotation orthonormal with determinant 1.
fn run_homography(p: &Path, b: &[u8], _: &Path) -> Verdict {
    let text = String::from_utf8_lossy(b);
    let (json, _) = vtrn::cli::homography::compute(p, &text, 0).map_err(|e| e.to_string())?;
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let items = match v {
        serde_json::Value::Array(a) => a,
        o => vec![o],
    };
    for it in &items {
        for s in it["solutions"].as_array().into_iter().flatten() {
            let r: Vec<f64> = s["R"]
                .as_array()
                .into_iter()
                .flatten()
                .flat_map(|row| row.as_array().cloned().unwrap_or_default())
                .filter_map(|x| x.as_f64())
                .collect();
            if r.len() != 9 {
                return Ok(Some(format!("R has {} finite entries", r.len())));
            }
            let m = nalgebra::Matrix3::from_row_slice(&r);
            let ortho = (m.transpose() * m - nalgebra::Matrix3::identity())
                .abs()
                .max();
            if !(ortho < 1e-6 && (m.determinant() - 1.0).abs() < 1e-6) {
                return Ok(Some(format!("R not a rotation (|RᵀR−I| {ortho:e})")));
            }
        }
    }
    Ok(None)
}

/// A small float32 GeoTIFF written by vtrn (projected, with voids).
fn seed_tiff(dir: &Path, geographic: bool) -> Vec<u8> {
    let (rows, cols) = (9, 7);
    let mut h: Vec<f32> = (0..rows * cols).map(|k| (k * 37 % 101) as f32).collect();
    h[10] = f32::NAN;
    let dem = if geographic {
        Dem::new(
            rows,
            cols,
            h,
            Crs::Geographic,
            9.5,
            47.5,
            1.0 / 1200.0,
            1.0 / 1200.0,
        )
    } else {
        let crs = Crs::Projected {
            epsg: Some(32632),
            description: "UTM 32N".into(),
        };
        Dem::new(rows, cols, h, crs, 500_000.0, 5_200_000.0, 30.0, 30.0)
    }
    .unwrap();
    let p = dir.join(if geographic { "g.tif" } else { "p.tif" });
    io::save(&dem, &p).unwrap();
    std::fs::read(p).unwrap()
}

/// A DTED with `n_lon` × `n_lat` posts at 3″ (valid checksums), south-west 6°E 0°N.
fn seed_dted(n_lon: usize, n_lat: usize) -> Vec<u8> {
    let uhl = format!("UHL10060000E0000000N003000300010U  FUZZ        {n_lon:04}{n_lat:04}0");
    common::dted_file(&uhl, b"DTED1", b"E96WGS84", n_lon, n_lat, |i, j| {
        (i * 7 + j * 3) as u16
    })
}

fn seed_filter() -> Vec<u8> {
    b"[grid]\nspacing = 30.0\nspan_sigma = 4.0\nmax_cells = 4194304\n\n[noise]\nodometry_sigma = 5.0\naltimeter_sigma = 3.0\n\n[prior]\nx = 1000.0\ny = 2000.0\nsigma_x = 100.0\nsigma_y = 100.0\n".to_vec()
}

fn seed_log() -> Vec<u8> {
    let mut s = String::from("t,dx,dy,alt,agl,true_x,true_y,q_xx,q_xy,q_yy\n");
    for k in 0..12 {
        s.push_str(&format!(
            "{},{},{},2000,{},{},{},4,0.5,4\n",
            k,
            30.0 + k as f64 * 0.1,
            -2.5,
            1500 + 7 * k,
            30 * k,
            -2 * k
        ));
    }
    s.into_bytes()
}

fn seed_homography() -> Vec<u8> {
    let pts = |o: f64| {
        (0..8)
            .map(|k| {
                let (u, v) = (60.0 + 61.0 * k as f64, 40.0 + 43.0 * (k * k % 9) as f64);
                format!("[{}, {}]", u + o * (1.0 + 0.001 * v), v - 0.5 * o)
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    format!(
        r#"[{{"K": [[800, 0, 320], [0, 800, 240], [0, 0, 1]], "d": 1500, "normal_hint": [0, 0, 1], "p0": [{}], "p1": [{}]}},
 {{"K": [[700, 0, 300], [0, 700, 200], [0, 0, 1]], "d": 900, "p0": [{}], "p1": [{}], "ransac_threshold_px": 2.0}}]"#,
        pts(0.0),
        pts(6.0),
        pts(0.0),
        pts(-4.0)
    )
    .into_bytes()
}

/// The targets and their seeds; `real` adds the real data files (large, slower).
fn targets(dir: &Path, real: bool) -> Vec<Target> {
    let data = |name: &str| -> Option<Vec<u8>> {
        if !real {
            return None;
        }
        let p = common::data_dir().join(name);
        std::fs::read(p).ok()
    };
    let mut tiff = vec![seed_tiff(dir, false), seed_tiff(dir, true)];
    tiff.extend(data("pico_N38W029_deflate.tif"));
    tiff.extend(data("olinda_dem_utm25s.tif"));
    let mut dted = vec![seed_dted(5, 7), seed_dted(3, 3)];
    dted.extend(data("n00_e006_3arc_v2.dt1"));
    // HGT sizes are fixed (1201² or 3601²): a void-free synthetic 1201² tile.
    let mut hgt = vec![(0..1201 * 1201)
        .flat_map(|k: usize| ((k % 3001) as i16).to_be_bytes())
        .collect::<Vec<u8>>()];
    hgt.extend(data("N38W029.hgt"));
    let asc_dem = {
        let h: Vec<f32> = (0..30).map(|k| k as f32 * 2.5 - 4.0).collect();
        let d = common::projected_dem(5, 6, h, 100.0, 900.0, 10.0, 10.0);
        let p = dir.join("seed.asc");
        io::asc::write(&d, &p).unwrap();
        std::fs::read(p).unwrap()
    };
    let scenarios: Vec<Vec<u8>> = std::fs::read_dir(common::root().join("scenarios"))
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "toml"))
                .filter_map(|p| std::fs::read(p).ok())
                .collect()
        })
        .unwrap_or_default();
    let mut scenarios = scenarios;
    scenarios.push(WAYPOINT_SCENARIO.as_bytes().to_vec());
    vec![
        Target {
            name: "geotiff",
            file: "fuzz.tif",
            text: false,
            toml: false,
            run: run_tiff,
            seeds: tiff,
        },
        Target {
            name: "dted",
            file: "fuzz.dt1",
            text: false,
            toml: false,
            run: run_dted,
            seeds: dted,
        },
        Target {
            name: "hgt",
            file: "N38W029.hgt",
            text: false,
            toml: false,
            run: run_hgt,
            seeds: hgt,
        },
        Target {
            name: "asc",
            file: "fuzz.asc",
            text: true,
            toml: false,
            run: run_asc,
            seeds: vec![asc_dem],
        },
        Target {
            name: "sensor-log",
            file: "fuzz.csv",
            text: true,
            toml: false,
            run: run_log,
            seeds: vec![seed_log()],
        },
        Target {
            name: "filter",
            file: "fuzz_filter.toml",
            text: true,
            toml: true,
            run: run_filter,
            seeds: vec![seed_filter()],
        },
        Target {
            name: "scenario",
            file: "fuzz_scenario.toml",
            text: true,
            toml: true,
            run: run_scenario,
            seeds: scenarios,
        },
        Target {
            name: "homography",
            file: "fuzz.json",
            text: true,
            toml: false,
            run: run_homography,
            seeds: vec![seed_homography()],
        },
        Target {
            name: "image",
            file: "fuzz.png",
            text: false,
            toml: false,
            run: run_image,
            seeds: seed_images(),
        },
    ]
}

/// Numbers that break naive readers.
const NASTY_NUMBERS: [&str; 16] = [
    "0",
    "-0",
    "1e308",
    "-1e308",
    "5e-324",
    "1e-300",
    "nan",
    "inf",
    "-1",
    "268435456",
    "4294967296",
    "1e17",
    "1e300",
    "2",
    "-32768",
    "0.000001",
];
const NASTY_BYTES: [u8; 6] = [0x00, 0xFF, 0x7F, 0x80, 0x01, 0xFE];

/// One mutation of `b` (1-4 edits); text formats also get number replacements.
fn mutate(rng: &mut Rng, seed: &[u8], text: bool) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        if b.is_empty() {
            b.push(b'0');
        }
        // Binary edits favour the first 4 KiB (headers, directories, tags).
        let span = if !text && rng.below(4) != 0 {
            b.len().min(4096)
        } else {
            b.len()
        };
        let k = rng.below(span);
        match rng.below(if text { 8 } else { 6 }) {
            0 => b[k] ^= 1 << rng.below(8),
            1 => b[k] = NASTY_BYTES[rng.below(NASTY_BYTES.len())],
            2 => {
                let n = 1 + rng.below(8);
                let ins: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
                b.splice(k..k, ins);
            }
            3 => {
                let end = (k + 1 + rng.below(16)).min(b.len());
                b.drain(k..end);
            }
            4 => {
                let end = (k + 1 + rng.below(64)).min(b.len());
                let chunk = b[k..end].to_vec();
                let at = rng.below(b.len());
                b.splice(at..at, chunk);
            }
            5 => b.truncate(k),
            _ => replace_number(rng, &mut b),
        }
    }
    b
}

/// Replaces a random number token in text with a nasty one.
fn replace_number(rng: &mut Rng, b: &mut Vec<u8>) {
    let is_num = |c: u8| c.is_ascii_digit() || c == b'.' || c == b'-' || c == b'e' || c == b'+';
    let starts: Vec<usize> = (0..b.len())
        .filter(|&i| b[i].is_ascii_digit() && (i == 0 || !is_num(b[i - 1])))
        .collect();
    if starts.is_empty() {
        return;
    }
    let s = starts[rng.below(starts.len())];
    let mut e = s;
    while e < b.len() && is_num(b[e]) {
        e += 1;
    }
    let n = NASTY_NUMBERS[rng.below(NASTY_NUMBERS.len())];
    b.splice(s..e, n.bytes());
}

/// Runs case `i` on its target: (target index, outcome, detail).
fn run_case(targets: &[Target], i: u64, scratch: &Path) -> (usize, Outcome, String) {
    let t = (i % targets.len() as u64) as usize;
    let target = &targets[t];
    let mut rng = Rng(i.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0x5eed);
    if target.seeds.is_empty() {
        return (t, Outcome::Refused, "no seed".into());
    }
    let seed = &target.seeds[rng.below(target.seeds.len())];
    let input = mutate(&mut rng, seed, target.text);
    let path = PathBuf::from(target.file);
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        (target.run)(&path, &input, scratch)
    }));
    match r {
        Err(_) => (t, Outcome::Panic, format!("case {i}")),
        Ok(Ok(None)) => (t, Outcome::Read, String::new()),
        Ok(Ok(Some(why))) => (t, Outcome::Wrong, format!("case {i}: {why}")),
        Ok(Err(msg)) => {
            // A refusal is one line naming the input, or (TOML ranges) the key.
            let stem = Path::new(target.file)
                .file_stem()
                .unwrap()
                .to_string_lossy();
            let names = msg.contains(&*stem) || (target.toml && msg.starts_with("invalid "));
            if msg.contains('\n') || !names {
                (t, Outcome::BadMessage, format!("case {i}: {msg}"))
            } else {
                (t, Outcome::Refused, String::new())
            }
        }
    }
}

/// Counts per outcome, and the first few details of the bad ones.
#[derive(Default)]
struct Tally {
    cases: u64,
    read: u64,
    refused: u64,
    wrong: u64,
    bad_message: u64,
    panics: u64,
    aborts: u64,
    hangs: u64,
    examples: Vec<String>,
}

impl Tally {
    fn add(&mut self, target: &str, o: Outcome, detail: String) {
        self.cases += 1;
        let slot = match o {
            Outcome::Read => &mut self.read,
            Outcome::Refused => &mut self.refused,
            Outcome::Wrong => &mut self.wrong,
            Outcome::BadMessage => &mut self.bad_message,
            Outcome::Panic => &mut self.panics,
        };
        *slot += 1;
        if !matches!(o, Outcome::Read | Outcome::Refused) && self.examples.len() < 20 {
            self.examples
                .push(format!("{target} {}: {detail}", o.name()));
        }
    }
    fn summary(&self) -> String {
        format!(
            "{} cases: {} read, {} refused, {} silently wrong, {} bad messages, {} panics, {} aborts, {} hangs",
            self.cases, self.read, self.refused, self.wrong, self.bad_message, self.panics, self.aborts, self.hangs
        )
    }
    fn assert_clean(&self) {
        assert!(
            self.wrong + self.bad_message + self.panics + self.aborts + self.hangs == 0,
            "{}\n{}",
            self.summary(),
            self.examples.join("\n")
        );
    }
}

/// In-process run: ~500 cases per target on the small synthetic seeds.
#[test]
fn fuzz_short() {
    let dir = common::scratch("fuzz_short");
    let ts = targets(&dir, false);
    let mut tally = Tally::default();
    let n = 500 * ts.len() as u64;
    for i in 0..n {
        // The HGT seed is a whole tile: fewer of those keep the run short.
        if i % ts.len() as u64 == 2 && i % 10 != 2 {
            continue;
        }
        let (t, o, d) = run_case(&ts, i, &dir);
        tally.add(ts[t].name, o, d);
    }
    eprintln!("fuzz_short: {}", tally.summary());
    assert!(tally.refused > 0 && tally.read > 0);
    tally.assert_clean();
}

/// A worker of the long run (ignored; started by `fuzz_long` with VTRN_FUZZ_START):
/// caps its address space, runs its cases and prints `start i` before and
/// `done i t outcome` after each.
#[test]
#[ignore]
fn fuzz_worker() {
    let (Ok(start), Ok(count)) = (
        std::env::var("VTRN_FUZZ_START"),
        std::env::var("VTRN_FUZZ_COUNT"),
    ) else {
        return;
    };
    let (start, count): (u64, u64) = (start.parse().unwrap(), count.parse().unwrap());
    let lim = libc::rlimit {
        rlim_cur: MEMORY_CAP as libc::rlim_t,
        rlim_max: MEMORY_CAP as libc::rlim_t,
    };
    // SAFETY: setrlimit with a valid, initialised struct.
    assert_eq!(unsafe { libc::setrlimit(libc::RLIMIT_AS, &lim) }, 0);
    let dir = common::scratch(&format!("fuzz_worker_{start}"));
    let ts = targets(&dir, true);
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    for i in start..start + count {
        writeln!(out, "start {i}").unwrap();
        out.flush().unwrap();
        let (t, o, d) = run_case(&ts, i, &dir);
        writeln!(out, "done {i} {t} {} {}", o.name(), d.replace('\n', " | ")).unwrap();
        out.flush().unwrap();
    }
}

/// Counts the case a worker was in when it was lost (`what`: hang or abort), if any,
/// and moves `next` past it.
fn lost(tally: &mut Tally, names: &[&str], current: Option<u64>, what: &str, next: &mut u64) {
    let Some(i) = current else { return };
    if what == "hang" {
        tally.hangs += 1;
    } else {
        tally.aborts += 1;
    }
    tally.cases += 1;
    let target = names[(i % names.len() as u64) as usize];
    tally.examples.push(format!("{what}: case {i} ({target})"));
    *next = i + 1;
}

/// The long run: worker processes for `VTRN_FUZZ_SECS` seconds (default 1800); a
/// worker that dies counts its current case as an abort, one silent for [`HANG_S`]
/// seconds is killed and its case counted as a hang; the run continues after it.
#[test]
#[ignore]
fn fuzz_long() {
    let secs: u64 = std::env::var("VTRN_FUZZ_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1800);
    let names: Vec<&str> = targets(&common::scratch("fuzz_long"), false)
        .iter()
        .map(|t| t.name)
        .collect();
    let deadline = Instant::now() + Duration::from_secs(secs);
    let exe = std::env::current_exe().unwrap();
    let mut tally = Tally::default();
    let mut next = 0u64;
    while Instant::now() < deadline {
        let mut child = Command::new(&exe)
            .args([
                "fuzz::fuzz_worker",
                "--exact",
                "--ignored",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("VTRN_FUZZ_START", next.to_string())
            .env("VTRN_FUZZ_COUNT", WORKER_BATCH.to_string())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let (tx, rx) = mpsc::channel();
        let stdout = child.stdout.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(|l| l.ok()) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut current: Option<u64> = None;
        let mut finished = false;
        loop {
            match rx.recv_timeout(Duration::from_secs(HANG_S)) {
                Ok(line) => {
                    let w: Vec<&str> = line.splitn(5, ' ').collect();
                    match w.as_slice() {
                        ["start", i] => current = i.parse().ok(),
                        ["done", i, t, o, rest @ ..] => {
                            let i: u64 = i.parse().unwrap();
                            let t: usize = t.parse().unwrap();
                            let o = match *o {
                                "read" => Outcome::Read,
                                "refused" => Outcome::Refused,
                                "wrong" => Outcome::Wrong,
                                "badmsg" => Outcome::BadMessage,
                                _ => Outcome::Panic,
                            };
                            tally.add(names[t], o, rest.join(" "));
                            current = None;
                            next = i + 1;
                            if Instant::now() >= deadline {
                                let _ = child.kill();
                                finished = true;
                                break;
                            }
                        }
                        _ => {}
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    let _ = child.kill();
                    lost(&mut tally, &names, current, "hang", &mut next);
                    break;
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    let status = child.wait().unwrap();
                    let what = format!("abort ({status})");
                    lost(&mut tally, &names, current, &what, &mut next);
                    break;
                }
            }
        }
        let _ = child.wait();
        if finished {
            break;
        }
    }
    eprintln!("fuzz_long ({secs} s, 4 GiB cap): {}", tally.summary());
    for e in &tally.examples {
        eprintln!("  {e}");
    }
    tally.assert_clean();
}
