//! DTED, SRTM HGT and Esri ASCII grid readers (and the .asc writer): the real files in
//! the shared data folder, an independent decoder of their raw bytes, round trips and
//! a corrupted corpus made here.

use crate::common::{self, SplitMix};
use std::path::{Path, PathBuf};
use vtrn::terrain::io::{self, asc, dted, hgt};
use vtrn::terrain::{Crs, Dem};
use vtrn::{Error, FormatKind};

fn void_count(dem: &Dem) -> usize {
    dem.heights().iter().filter(|h| h.is_nan()).count()
}

/// Bilinear on a raw post accessor `post(i, j)` at fractional (fi, fj), NaN when a
/// surrounding post is void. Written here independently of `Dem::bilinear`.
fn raw_bilinear(post: impl Fn(usize, usize) -> f64, fi: f64, fj: f64, ni: usize, nj: usize) -> f64 {
    let i0 = (fi.floor() as usize).min(ni - 2);
    let j0 = (fj.floor() as usize).min(nj - 2);
    let (ti, tj) = (fi - i0 as f64, fj - j0 as f64);
    let a = post(i0, j0);
    let b = post(i0 + 1, j0);
    let c = post(i0, j0 + 1);
    let d = post(i0 + 1, j0 + 1);
    (1.0 - ti) * (1.0 - tj) * a + ti * (1.0 - tj) * b + (1.0 - ti) * tj * c + ti * tj * d
}

/// Asserts a reader result is an error of `kind` whose message names `path`.
#[track_caller]
fn assert_format_err(r: vtrn::Result<Dem>, kind: FormatKind, path: &Path) -> Error {
    let e = match r {
        Ok(d) => panic!(
            "{}: expected a {kind:?} error, got a {}×{} DEM",
            path.display(),
            d.rows(),
            d.cols()
        ),
        Err(e) => e,
    };
    assert_eq!(e.format_kind(), Some(kind), "{}: {e}", path.display());
    let msg = e.to_string();
    assert!(
        msg.contains(&path.display().to_string()),
        "message does not name the file: {msg}"
    );
    e
}

// ---------------------------------------------------------------------------------
// HGT

/// Raw HGT post (r from the north, c from the west), decoded straight from the bytes.
fn hgt_raw(bytes: &[u8], n: usize, r: usize, c: usize) -> f64 {
    let o = 2 * (r * n + c);
    match i16::from_be_bytes([bytes[o], bytes[o + 1]]) {
        -32768 => f64::NAN,
        v => v as f64,
    }
}

fn check_hgt_against_raw(path: &Path, lat0: f64, lon0: f64, seed: u64) {
    let bytes = std::fs::read(path).unwrap();
    let n = 1201;
    assert_eq!(bytes.len(), 2 * n * n);
    let dem = io::open(path).unwrap();
    let mut rng = SplitMix(seed);
    let mut pts: Vec<(f64, f64)> = (0..200)
        .map(|_| (rng.uniform(lon0, lon0 + 1.0), rng.uniform(lat0, lat0 + 1.0)))
        .collect();
    // Corners and edges exactly.
    pts.extend([
        (lon0, lat0),
        (lon0 + 1.0, lat0 + 1.0),
        (lon0, lat0 + 1.0),
        (lon0 + 1.0, lat0),
    ]);
    for (lon, lat) in pts {
        let fr = (lat0 + 1.0 - lat) * (n - 1) as f64;
        let fc = (lon - lon0) * (n - 1) as f64;
        let want = raw_bilinear(|r, c| hgt_raw(&bytes, n, r, c), fr, fc, n, n);
        let got = dem.height_at_native(lon, lat);
        if want.is_nan() {
            assert!(got.is_nan(), "{lat} {lon}: {got} vs void");
        } else {
            assert!(
                (got - want).abs() < 0.01,
                "{lat} N {lon} E: reader {got}, raw {want}"
            );
        }
    }
    // Every post, one by one.
    for r in (0..n).step_by(7) {
        for c in 0..n {
            let want = hgt_raw(&bytes, n, r, c) as f32;
            assert_eq!(dem.post(r, c).to_bits(), want.to_bits(), "post ({r}, {c})");
        }
    }
}

#[test]
fn hgt_n47e009_shape_georef_spot_values() {
    let Some(p) = common::data_file("N47E009.hgt") else {
        return;
    };
    let dem = io::open(&p).unwrap();
    assert_eq!((dem.rows(), dem.cols()), (1201, 1201));
    assert_eq!(dem.crs(), &Crs::Geographic);
    assert_eq!(dem.format, "SRTM HGT");
    assert_eq!(dem.vertical_datum, "EGM96");
    let (x0, y0, dx, dy) = dem.native_geometry();
    assert_eq!((x0, y0), (9.0, 48.0));
    assert!((dx - 1.0 / 1200.0).abs() < 1e-15 && (dy - 1.0 / 1200.0).abs() < 1e-15);
    assert_eq!(void_count(&dem), 0);

    // Schesaplana: the maximum, 2937 m, at about 47.053 N 9.708 E.
    let max = dem.heights().iter().cloned().fold(f32::MIN, f32::max);
    assert_eq!(max, 2937.0);
    let at_max: Vec<usize> = (0..dem.heights().len())
        .filter(|&i| dem.heights()[i] == max)
        .collect();
    assert!(!at_max.is_empty());
    for i in at_max {
        let (lon, lat) = dem.native_of((i % 1201) as f64, (i / 1201) as f64);
        assert!(
            (lat - 47.053).abs() < 0.005 && (lon - 9.708).abs() < 0.005,
            "maximum at {lat} N {lon} E"
        );
        assert!((dem.height_at_native(lon, lat) - 2937.0).abs() < 1e-6);
    }
    // Lake Constance: 392-396 m (the lake surface is flattened).
    for (lat, lon) in [(47.60, 9.40), (47.55, 9.50), (47.65, 9.30), (47.58, 9.45)] {
        let h = dem.height_at_native(lon, lat);
        assert!(
            (392.0..=396.0).contains(&h),
            "Lake Constance {lat} N {lon} E: {h}"
        );
    }
    // Outside the tile: NaN.
    assert!(dem.height_at_native(8.999, 47.5).is_nan());
    assert!(dem.height_at_native(9.5, 48.0001).is_nan());
}

#[test]
fn hgt_n47e009_matches_independent_decoder() {
    let Some(p) = common::data_file("N47E009.hgt") else {
        return;
    };
    check_hgt_against_raw(&p, 47.0, 9.0, 47009);
}

#[test]
fn hgt_n38w029_shape_georef_and_independent_decoder() {
    let Some(p) = common::data_file("N38W029.hgt") else {
        return;
    };
    let dem = io::open(&p).unwrap();
    assert_eq!((dem.rows(), dem.cols()), (1201, 1201));
    assert_eq!(dem.crs(), &Crs::Geographic);
    assert_eq!(dem.format, "SRTM HGT");
    let (x0, y0, _, _) = dem.native_geometry();
    assert_eq!((x0, y0), (-29.0, 39.0));
    assert_eq!(void_count(&dem), 0);
    let s = dem.stats();
    assert_eq!(s.max_m, 2304.0, "Pico");
    assert!(
        s.min_m < 0.0 && s.min_m >= -8.0,
        "slightly negative coast posts: {}",
        s.min_m
    );
    check_hgt_against_raw(&p, 38.0, -29.0, 38029);
}

#[test]
fn hgt_name_forms() {
    // The corner comes from the first 7 characters of the name, case-insensitively.
    let dir = common::scratch("hgt_name_forms");
    let n = 1201;
    let mut bytes = vec![0u8; 2 * n * n];
    // A void in the middle and a known post at (row 10, col 20).
    bytes[2 * (600 * n + 600)..2 * (600 * n + 600) + 2].copy_from_slice(&(-32768i16).to_be_bytes());
    bytes[2 * (10 * n + 20)..2 * (10 * n + 20) + 2].copy_from_slice(&(-5i16).to_be_bytes());
    for (name, lat0, lon0) in [
        ("N47E009.SRTMGL3.hgt", 47.0, 9.0),
        ("s46w066.hgt", -46.0, -66.0),
        ("S01E179_v3.HGT", -1.0, 179.0),
    ] {
        let p = dir.join(name);
        std::fs::write(&p, &bytes).unwrap();
        let dem = io::open(&p).unwrap();
        let (x0, y0, _, _) = dem.native_geometry();
        assert_eq!((x0, y0), (lon0, lat0 + 1.0), "{name}");
        assert_eq!(void_count(&dem), 1);
        assert!(dem.post(600, 600).is_nan());
        assert_eq!(dem.post(10, 20), -5.0);
    }
}

#[test]
fn hgt_one_arcsecond_layouts() {
    // 3601² and 1801 × 3601 (columns × rows) are recognised by size alone.
    for (rows, cols) in [(3601usize, 3601usize), (3601, 1801)] {
        let mut bytes = vec![0u8; 2 * rows * cols];
        let (r, c) = (1234, 777);
        bytes[2 * (r * cols + c)..2 * (r * cols + c) + 2].copy_from_slice(&321i16.to_be_bytes());
        let dem = hgt::parse(&bytes, Path::new("N60E010.hgt")).unwrap();
        assert_eq!((dem.rows(), dem.cols()), (rows, cols));
        let (x0, y0, dx, dy) = dem.native_geometry();
        assert_eq!((x0, y0), (10.0, 61.0));
        assert!((dx - 1.0 / (cols - 1) as f64).abs() < 1e-15);
        assert!((dy - 1.0 / 3600.0).abs() < 1e-15);
        assert_eq!(dem.post(r, c), 321.0);
    }
}

// ---------------------------------------------------------------------------------
// DTED

const DTED_DATA: usize = 3428;

/// Raw DTED post (column `i` from the west, `j` from the south), decoded from the
/// record layout: signed magnitude, -32767 void.
fn dted_raw(bytes: &[u8], n_lat: usize, i: usize, j: usize) -> f64 {
    let o = DTED_DATA + i * (12 + 2 * n_lat) + 8 + 2 * j;
    let (hi, lo) = (bytes[o], bytes[o + 1]);
    let mag = (((hi & 0x7f) as i32) << 8) | lo as i32;
    let v = if hi & 0x80 != 0 { -mag } else { mag };
    if v == -32767 {
        f64::NAN
    } else {
        v as f64
    }
}

fn dted_path() -> Option<PathBuf> {
    common::data_file("n00_e006_3arc_v2.dt1")
}

#[test]
fn dted_sao_tome_shape_georef_voids_spot_values() {
    let Some(p) = dted_path() else { return };
    let dem = io::open(&p).unwrap();
    assert_eq!((dem.rows(), dem.cols()), (1201, 1201));
    assert_eq!(dem.crs(), &Crs::Geographic);
    assert_eq!(dem.format, "DTED1");
    assert_eq!(dem.vertical_datum, "EGM96");
    let (x0, y0, dx, dy) = dem.native_geometry();
    assert_eq!(x0, 6.0);
    assert!((y0 - 1.0).abs() < 1e-12, "{y0}");
    assert!((dx - 3.0 / 3600.0).abs() < 1e-15 && (dy - 3.0 / 3600.0).abs() < 1e-15);
    assert_eq!(void_count(&dem), 4072);
    let s = dem.stats();
    assert_eq!(s.max_m, 1979.0);
    assert_eq!(s.min_m, -7.0);

    // The -7 m post: column 676, post 65 from the south, stored as 80 07 at 1,635,430.
    let bytes = std::fs::read(&p).unwrap();
    assert_eq!(&bytes[1_635_430..1_635_432], &[0x80, 0x07]);
    assert_eq!(dem.post(1200 - 65, 676), -7.0);
    let (lon, lat) = (6.0 + 676.0 / 1200.0, 65.0 / 1200.0);
    assert!((dem.height_at_native(lon, lat) + 7.0).abs() < 1e-6);
    assert!((lat - 0.054).abs() < 0.001 && (lon - 6.563).abs() < 0.001);

    // The 5 km window at the summit (0.27 N 6.56 E) is about 30% void (PROVENANCE.md);
    // the rough window at 0.244 N 6.652 E is void-free.
    let window_voids = |lat_c: f64, lon_c: f64| {
        let (mut n, mut v) = (0, 0);
        for r in 0..dem.rows() {
            for c in 0..dem.cols() {
                let (lon, lat) = dem.native_of(c as f64, r as f64);
                if (lon - lon_c).abs() <= 2500.0 / 111_000.0
                    && (lat - lat_c).abs() <= 2500.0 / 110_600.0
                {
                    n += 1;
                    v += dem.post(r, c).is_nan() as usize;
                }
            }
        }
        v as f64 / n as f64
    };
    let f = window_voids(0.27, 6.56);
    assert!((0.25..0.35).contains(&f), "summit window void fraction {f}");
    assert_eq!(window_voids(0.244, 6.652), 0.0);
}

#[test]
fn dted_matches_independent_decoder() {
    let Some(p) = dted_path() else { return };
    let bytes = std::fs::read(&p).unwrap();
    let dem = io::open(&p).unwrap();
    let n = 1201;
    let mut rng = SplitMix(6);
    let mut pts: Vec<(f64, f64)> = (0..200)
        .map(|_| (rng.uniform(6.0, 7.0), rng.uniform(0.0, 1.0)))
        .collect();
    // Plus the void area around the summit, so void handling is compared too.
    pts.extend((0..100).map(|_| (rng.uniform(6.54, 6.58), rng.uniform(0.25, 0.29))));
    let mut nans = 0;
    for (lon, lat) in pts {
        let fi = (lon - 6.0) * 1200.0;
        let fj = lat * 1200.0;
        let want = raw_bilinear(|i, j| dted_raw(&bytes, n, i, j), fi, fj, n, n);
        let got = dem.height_at_native(lon, lat);
        if want.is_nan() {
            nans += 1;
            assert!(got.is_nan(), "{lat} N {lon} E: {got} vs void");
        } else {
            assert!(
                (got - want).abs() < 0.01,
                "{lat} N {lon} E: reader {got}, raw {want}"
            );
        }
    }
    assert!(nans > 10, "the summit sample should touch voids ({nans})");
    // Every post of a few records, and the raw void count.
    let mut raw_voids = 0;
    for i in 0..n {
        for j in 0..n {
            let want = dted_raw(&bytes, n, i, j);
            if want.is_nan() {
                raw_voids += 1;
            }
            if i % 50 == 0 {
                let got = dem.post(n - 1 - j, i);
                assert!(
                    (want.is_nan() && got.is_nan()) || got as f64 == want,
                    "column {i} post {j}: {got} vs {want}"
                );
            }
        }
    }
    assert_eq!(raw_voids, 4072);
}

#[test]
fn dted_tape_labels_are_skipped() {
    let Some(p) = dted_path() else { return };
    let bytes = std::fs::read(&p).unwrap();
    let mut labelled = Vec::new();
    for l in [&b"VOL1"[..], &b"HDR1"[..]] {
        let mut rec = l.to_vec();
        rec.resize(80, b' ');
        labelled.extend(rec);
    }
    labelled.extend_from_slice(&bytes);
    let a = dted::parse(&bytes, &p).unwrap();
    let b = dted::parse(&labelled, Path::new("labelled.dt1")).unwrap();
    assert_eq!(a.native_geometry(), b.native_geometry());
    assert!(a
        .heights()
        .iter()
        .zip(b.heights())
        .all(|(x, y)| x.to_bits() == y.to_bits()));
}

/// A small synthetic DTED: `n_lon` × `n_lat` posts, heights from `h(i, j)` (None =
/// void), with valid checksums.
fn synth_dted(
    n_lon: usize,
    n_lat: usize,
    lon: &str,
    lat: &str,
    lon_int: u32,
    lat_int: u32,
    h: impl Fn(usize, usize) -> Option<i32>,
) -> Vec<u8> {
    let uhl =
        format!("UHL1{lon}{lat}{lon_int:04}{lat_int:04}0010U  TEST        {n_lon:04}{n_lat:04}0");
    // Signed magnitude: the sign in the top bit; a void is -32767.
    common::dted_file(&uhl, b"DTED2", b"MSL", n_lon, n_lat, |i, j| {
        let v = h(i, j).unwrap_or(-32767);
        let m = v.unsigned_abs() as u16;
        if v < 0 {
            m | 0x8000
        } else {
            m
        }
    })
}

#[test]
fn dted_non_square_southern_western_cell() {
    // Zone II-like: longitude interval twice the latitude interval, n_lon != n_lat,
    // south-west origin 56°30'S 70°W.
    let (n_lon, n_lat) = (7, 13);
    let bytes = synth_dted(n_lon, n_lat, "0700000W", "0563000S", 60, 30, |i, j| {
        if (i, j) == (3, 4) {
            None
        } else {
            Some(100 * i as i32 - 7 * j as i32)
        }
    });
    let dem = dted::parse(&bytes, Path::new("s57_w070.dt2")).unwrap();
    assert_eq!((dem.rows(), dem.cols()), (n_lat, n_lon));
    assert_eq!(dem.format, "DTED2");
    assert_eq!(dem.vertical_datum, "MSL");
    let (x0, y0, dx, dy) = dem.native_geometry();
    assert_eq!(x0, -70.0);
    assert!((dx - 60.0 / 36000.0).abs() < 1e-15 && (dy - 30.0 / 36000.0).abs() < 1e-15);
    assert!((y0 - (-56.5 + 12.0 * 30.0 / 36000.0)).abs() < 1e-12, "{y0}");
    // North-up: row 0 is the last post of each record.
    for i in 0..n_lon {
        for j in 0..n_lat {
            let got = dem.post(n_lat - 1 - j, i);
            if (i, j) == (3, 4) {
                assert!(got.is_nan());
            } else {
                assert_eq!(got, (100 * i as i32 - 7 * j as i32) as f32, "({i}, {j})");
            }
        }
    }
}

#[test]
fn dted_twos_complement_workaround() {
    // A producer that wrote -7 in two's complement (0xFFF9): signed magnitude would be
    // -32761 m; the reader takes it as -7 (see the module docs).
    let mut bytes = synth_dted(3, 3, "0060000E", "0000000N", 30, 30, |_, _| Some(5));
    let o = DTED_DATA + (12 + 6) + 8 + 2; // column 1, post 1
    bytes[o..o + 2].copy_from_slice(&[0xFF, 0xF9]);
    let rec = DTED_DATA + 12 + 6;
    let sum: u32 = bytes[rec..rec + 8 + 6].iter().map(|&b| b as u32).sum();
    bytes[rec + 14..rec + 18].copy_from_slice(&sum.to_be_bytes());
    let dem = dted::parse(&bytes, Path::new("x.dt1")).unwrap();
    assert_eq!(dem.post(1, 1), -7.0);
}

// ---------------------------------------------------------------------------------
// Esri ASCII grid

/// A projected CRS with an EPSG code (UTM 32N), which an Esri ASCII grid does not store.
fn projected() -> Crs {
    Crs::Projected {
        epsg: Some(32632),
        description: "test".into(),
    }
}

fn sample_dem(rows: usize, cols: usize, crs: Crs, x0: f64, y0: f64, dx: f64, dy: f64) -> Dem {
    let mut rng = SplitMix(rows as u64 * 1000 + cols as u64);
    let mut h: Vec<f32> = (0..rows * cols)
        .map(|_| rng.uniform(-50.0, 4000.0) as f32)
        .collect();
    for _ in 0..4 {
        let i = rng.below(h.len());
        h[i] = f32::NAN;
    }
    // Awkward values: tiny, negative zero, many digits, large.
    h[1] = 1e-7;
    h[2] = -0.0;
    h[3] = 1234.5677;
    h[4] = 3.0e38;
    Dem::new(rows, cols, h, crs, x0, y0, dx, dy).unwrap()
}

fn assert_same_heights(a: &Dem, b: &Dem) {
    assert_eq!((a.rows(), a.cols()), (b.rows(), b.cols()));
    for (i, (x, y)) in a.heights().iter().zip(b.heights()).enumerate() {
        assert!(
            (x.is_nan() && y.is_nan()) || x.to_bits() == y.to_bits(),
            "post {i}: {x} vs {y}"
        );
    }
}

fn assert_same_geometry(a: &Dem, b: &Dem) {
    let (ga, gb) = (a.native_geometry(), b.native_geometry());
    let tol = 1e-9 * ga.2.min(ga.3);
    for (x, y) in [(ga.0, gb.0), (ga.1, gb.1), (ga.2, gb.2), (ga.3, gb.3)] {
        assert!((x - y).abs() <= tol, "{ga:?} vs {gb:?}");
    }
}

#[test]
fn asc_round_trip_projected() {
    let dir = common::scratch("asc_round_trip_projected");
    for (k, (dx, dy)) in [(30.0, 30.0), (25.5, 40.25)].into_iter().enumerate() {
        let dem = sample_dem(9, 13, projected(), 512_345.5, 5_270_010.25, dx, dy);
        let p = dir.join(format!("rt{k}.asc"));
        io::save(&dem, &p).unwrap();
        let back = io::open(&p).unwrap();
        assert_same_heights(&dem, &back);
        assert_same_geometry(&dem, &back);
        assert_eq!(void_count(&back), void_count(&dem));
        assert_eq!(back.format, "Esri ASCII grid");
        assert_eq!(
            back.crs(),
            &Crs::Projected {
                epsg: None,
                description: asc::PROJECTED_DESCRIPTION.into()
            }
        );
        assert!(!p.with_extension("prj").exists());
        // The text: xllcorner form, NODATA -9999, no temporary left behind.
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains("xllcorner ") && text.contains("yllcorner "));
        assert!(text.contains("NODATA_value -9999\n"));
        assert!(text.contains(if dx == dy { "cellsize " } else { "dx " }));
        let leftovers: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
            .collect();
        assert!(leftovers.is_empty());
    }
}

#[test]
fn asc_round_trip_geographic_writes_prj() {
    let dir = common::scratch("asc_round_trip_geographic");
    let d = 3.0 / 3600.0;
    let dem = sample_dem(11, 8, Crs::Geographic, 9.25, 47.5, d, d);
    let p = dir.join("geo.asc");
    asc::write(&dem, &p).unwrap();
    assert!(p.with_extension("prj").is_file());
    let back = asc::read(&p).unwrap();
    assert_eq!(back.crs(), &Crs::Geographic);
    assert_same_heights(&dem, &back);
    assert_same_geometry(&dem, &back);
    // Without the .prj the CRS is unknown (projected, map units as stored).
    std::fs::remove_file(p.with_extension("prj")).unwrap();
    assert!(!asc::read(&p).unwrap().is_geographic());
}

#[test]
fn asc_nodata_collision_picks_another_value() {
    let dir = common::scratch("asc_nodata_collision");
    let h = vec![-9999.0, 1.0, f32::NAN, 2.0];
    let dem = Dem::new(2, 2, h, projected(), 0.0, 10.0, 10.0, 10.0).unwrap();
    let p = dir.join("c.asc");
    asc::write(&dem, &p).unwrap();
    let back = asc::read(&p).unwrap();
    assert_eq!(back.post(0, 0), -9999.0);
    assert!(back.post(1, 0).is_nan());
    assert!(std::fs::read_to_string(&p)
        .unwrap()
        .contains("NODATA_value -99999\n"));
}

#[test]
fn asc_header_forms_and_registration() {
    // Corner form: the lower-left cell's centre is half a cell in.
    let corner = b"ncols 3\nnrows 2\nxllcorner 100\nyllcorner 200\ncellsize 10\nNODATA_value -1\n1 2 3\n4 -1 6\n";
    let d = asc::parse(corner, Path::new("c.asc"), projected()).unwrap();
    assert_eq!(d.native_geometry(), (105.0, 215.0, 10.0, 10.0));
    assert_eq!(d.post(0, 0), 1.0);
    assert_eq!(d.post(1, 2), 6.0);
    assert!(d.post(1, 1).is_nan());
    assert!(
        d.height_at_native(105.0, 205.0).is_nan(),
        "the void poisons its cells"
    );

    // Centre form, keys in another order and case, values wrapped across lines, CRLF,
    // no NODATA_value.
    let centre = b"NRows 2\r\nCELLSIZE 10\r\nyllCenter 205\r\nNCOLS 3\r\nXLLCENTER 105\r\n1 2\r\n3 4\r\n5 6\r\n";
    let d = asc::parse(centre, Path::new("c.asc"), projected()).unwrap();
    assert_eq!(d.native_geometry(), (105.0, 215.0, 10.0, 10.0));
    assert_eq!(d.post(1, 0), 4.0);
    assert_eq!(void_count(&d), 0);
    assert_eq!(d.height_at_native(105.0, 205.0), 4.0);
    assert_eq!(d.height_at_native(110.0, 210.0), 3.0); // mean of 1, 2, 4, 5

    // A UTF-8 byte-order mark is skipped.
    let bom = b"\xEF\xBB\xBFncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 2\n3 4\n";
    assert_eq!(
        asc::parse(bom, Path::new("c.asc"), projected())
            .unwrap()
            .post(1, 1),
        4.0
    );

    // NODATA_value nan: nan tokens are voids.
    let nan =
        b"ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\nnodata_value NaN\n1 nan\n3 4\n";
    let d = asc::parse(nan, Path::new("c.asc"), projected()).unwrap();
    assert!(d.post(0, 1).is_nan());
    assert_eq!(void_count(&d), 1);

    // dx/dy instead of cellsize.
    let dxdy = b"ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ndx 2\ndy 4\n1 2\n3 4\n";
    let d = asc::parse(dxdy, Path::new("c.asc"), projected()).unwrap();
    assert_eq!(d.native_geometry(), (1.0, 6.0, 2.0, 4.0));
}

// ---------------------------------------------------------------------------------
// The corrupted corpus

#[test]
fn corrupted_hgt() {
    let dir = common::scratch("corrupted_hgt");
    let n = 1201;
    let good = vec![0u8; 2 * n * n];

    let p = dir.join("N47E009.hgt");
    std::fs::write(&p, &good[..good.len() - 1000]).unwrap();
    let e = assert_format_err(io::open(&p), FormatKind::WrongSize, &p);
    let m = e.to_string();
    assert!(
        m.contains("2884802") && m.contains("25934402"),
        "sizes allowed: {m}"
    );

    let p = dir.join("N47E009x.hgt");
    std::fs::write(&p, b"").unwrap();
    assert_format_err(io::open(&p), FormatKind::WrongSize, &p);

    for name in [
        "X47E009.hgt",
        "N4xE009.hgt",
        "N47Q009.hgt",
        "N47E0a9.hgt",
        "N47.hgt",
        "tile.hgt",
    ] {
        let p = dir.join(name);
        std::fs::write(&p, &good).unwrap();
        let e = assert_format_err(io::open(&p), FormatKind::Header, &p);
        assert!(e.to_string().contains("[NS]yy[EW]xxx"), "{e}");
    }
    // Out of range corner.
    let p = dir.join("N95E009.hgt");
    std::fs::write(&p, &good).unwrap();
    assert_format_err(io::open(&p), FormatKind::BadValue, &p);
    // A missing file is an I/O error naming it.
    let p = dir.join("N00E000.hgt");
    let e = io::open(&p).unwrap_err();
    assert!(matches!(e, Error::Io { .. }) && e.to_string().contains(&p.display().to_string()));
}

#[test]
fn corrupted_dted() {
    let Some(src) = dted_path() else { return };
    let good = std::fs::read(&src).unwrap();
    let dir = common::scratch("corrupted_dted");
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };

    // Truncated inside the data, and inside the headers.
    let p = write("trunc.dt1", &good[..2_000_000]);
    let e = assert_format_err(io::open(&p), FormatKind::Truncated, &p);
    assert!(e.to_string().contains("2902642"), "{e}");
    let p = write("trunc_hdr.dt1", &good[..1000]);
    assert_format_err(io::open(&p), FormatKind::Truncated, &p);
    // Too long.
    let mut long = good.clone();
    long.extend([0u8; 10]);
    let p = write("long.dt1", &long);
    assert_format_err(io::open(&p), FormatKind::WrongSize, &p);

    // Bad UHL, DSI, ACC sentinels.
    for (off, name) in [(0usize, "uhl.dt1"), (80, "dsi.dt1"), (728, "acc.dt1")] {
        let mut b = good.clone();
        b[off] = b'X';
        let p = write(name, &b);
        let e = assert_format_err(io::open(&p), FormatKind::Header, &p);
        assert!(e.to_string().contains(&format!("at byte {off}")), "{e}");
    }

    // A flipped height byte in column 500: checksum error naming the column and offset.
    let col = 500;
    let rec = DTED_DATA + col * 2414;
    let mut b = good.clone();
    b[rec + 8 + 2 * 300 + 1] ^= 0x10;
    let p = write("checksum.dt1", &b);
    let e = assert_format_err(io::open(&p), FormatKind::Checksum, &p);
    let m = e.to_string();
    assert!(
        m.contains("column 500") && m.contains(&format!("at byte {rec}")),
        "{m}"
    );

    // Bad record sentinel in column 10.
    let mut b = good.clone();
    b[DTED_DATA + 10 * 2414] = 0x00;
    let p = write("sentinel.dt1", &b);
    let e = assert_format_err(io::open(&p), FormatKind::Header, &p);
    assert!(e.to_string().contains("column 10"), "{e}");

    // Non-numeric row count ("12x1" at UHL positions 52-55), and a bad origin.
    let mut b = good.clone();
    b[51..55].copy_from_slice(b"12x1");
    let p = write("rows.dt1", &b);
    let e = assert_format_err(io::open(&p), FormatKind::NotNumeric, &p);
    assert!(e.to_string().contains("12x1"), "{e}");
    let mut b = good.clone();
    b[4..12].copy_from_slice(b"006A000E");
    let p = write("origin.dt1", &b);
    assert_format_err(io::open(&p), FormatKind::NotNumeric, &p);
    let mut b = good.clone();
    b[4..12].copy_from_slice(b"0067000E");
    let p = write("minutes.dt1", &b);
    assert_format_err(io::open(&p), FormatKind::BadValue, &p);

    // A record's longitude count that disagrees with its position.
    let mut b = good.clone();
    let rec = DTED_DATA + 20 * 2414;
    b[rec + 5] ^= 1;
    let p = write("loncount.dt1", &b);
    assert_format_err(io::open(&p), FormatKind::BadValue, &p);
}

#[test]
fn dted_random_corruption_never_panics() {
    let Some(src) = dted_path() else { return };
    let good = std::fs::read(&src).unwrap();
    let path = Path::new("fuzz.dt1");
    let mut rng = SplitMix(99);
    for k in 0..200 {
        let mut b = good.clone();
        match k % 3 {
            // Random bytes in the headers or the first record.
            0 | 1 => {
                for _ in 0..1 + rng.below(8) {
                    let i = rng.below(DTED_DATA + 2414);
                    b[i] = rng.next_u64() as u8;
                }
            }
            // Random length.
            _ => b.truncate(rng.below(good.len())),
        }
        if let Err(e) = dted::parse(&b, path) {
            assert!(e.format_kind().is_some(), "{e}");
            assert!(e.to_string().contains("fuzz.dt1"), "{e}");
        }
    }
    // Small synthetic files with random UHL counts and lengths.
    for _ in 0..300 {
        let mut b = synth_dted(3, 4, "0060000E", "0000000N", 30, 30, |i, j| {
            Some((i * j) as i32)
        });
        let len = rng.below(b.len() + 20);
        b.resize(len, rng.next_u64() as u8);
        let i = rng.below(80);
        if let Some(x) = b.get_mut(i) {
            *x = b"0123456789 NSEW"[rng.below(15)];
        }
        let _ = dted::parse(&b, path);
    }
}

#[test]
fn corrupted_asc() {
    let dir = common::scratch("corrupted_asc");
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let hdr = "ncols 3\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\nNODATA_value -9999\n";

    let p = write(
        "missing.asc",
        b"ncols 3\nnrows 2\nxllcorner 0\nyllcorner 0\n1 2 3\n4 5 6\n",
    );
    let e = assert_format_err(io::open(&p), FormatKind::Missing, &p);
    assert!(e.to_string().contains("cellsize"), "{e}");
    let p = write(
        "missing_x.asc",
        b"ncols 3\nnrows 2\nyllcorner 0\ncellsize 1\n1 2 3\n4 5 6\n",
    );
    let e = assert_format_err(io::open(&p), FormatKind::Missing, &p);
    assert!(e.to_string().contains("xllcorner"), "{e}");

    let p = write("token.asc", format!("{hdr}1 2 3\n4 5x 6\n").as_bytes());
    let e = assert_format_err(io::open(&p), FormatKind::NotNumeric, &p);
    assert!(
        e.to_string().contains("line 8") && e.to_string().contains("5x"),
        "{e}"
    );
    let p = write("header_token.asc", b"ncols 3\nnrows two\n");
    let e = assert_format_err(io::open(&p), FormatKind::NotNumeric, &p);
    assert!(e.to_string().contains("line 2"), "{e}");

    let p = write("few.asc", format!("{hdr}1 2 3\n4 5\n").as_bytes());
    let e = assert_format_err(io::open(&p), FormatKind::Truncated, &p);
    assert!(e.to_string().contains("5 values"), "{e}");
    let p = write("many.asc", format!("{hdr}1 2 3\n4 5 6\n7\n").as_bytes());
    let e = assert_format_err(io::open(&p), FormatKind::BadValue, &p);
    assert!(e.to_string().contains("line 9"), "{e}");
    for (name, v) in [("nan.asc", "NaN"), ("inf.asc", "inf"), ("big.asc", "1e39")] {
        let p = write(name, format!("{hdr}1 2 3\n4 {v} 6\n").as_bytes());
        let e = assert_format_err(io::open(&p), FormatKind::BadValue, &p);
        assert!(e.to_string().contains("line 8"), "{e}");
    }
    let p = write(
        "zero.asc",
        b"ncols 3\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 0\n1 2 3 4 5 6",
    );
    assert_format_err(io::open(&p), FormatKind::BadValue, &p);
    let p = write(
        "one_row.asc",
        b"ncols 3\nnrows 1\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 2 3",
    );
    assert_format_err(io::open(&p), FormatKind::BadValue, &p);
    let p = write(
        "unknown_key.asc",
        format!("bands 1\n{hdr}1 2 3\n4 5 6\n").as_bytes(),
    );
    assert_format_err(io::open(&p), FormatKind::Header, &p);
    let p = write(
        "twice.asc",
        format!("{hdr}ncols 3\n1 2 3\n4 5 6\n").as_bytes(),
    );
    assert_format_err(io::open(&p), FormatKind::Header, &p);
    let p = write("empty.asc", b"");
    assert_format_err(io::open(&p), FormatKind::Header, &p);

    // Garbage: random binary, several seeds.
    let mut rng = SplitMix(1234);
    for k in 0..20 {
        let bytes: Vec<u8> = (0..4096).map(|_| rng.next_u64() as u8).collect();
        let p = write(&format!("garbage{k}.asc"), &bytes);
        assert_format_err(io::open(&p), FormatKind::Header, &p);
    }
}

#[test]
fn asc_random_mutation_never_panics() {
    let good = b"ncols 4\nnrows 3\nxllcenter 0.5\nyllcenter -3\ncellsize 0.25\nNODATA_value -9999\n1 2 3 4\n5 -9999 7 8\n9 10 11 12\n";
    assert!(asc::parse(good, Path::new("m.asc"), projected()).is_ok());
    let mut rng = SplitMix(5);
    let alphabet = b"0123456789 \n.-+eEnaNIfx_";
    for _ in 0..2000 {
        let mut b = good.to_vec();
        for _ in 0..1 + rng.below(4) {
            match rng.below(3) {
                0 => {
                    let i = rng.below(b.len());
                    b[i] = alphabet[rng.below(alphabet.len())];
                }
                1 => {
                    let i = rng.below(b.len());
                    b.remove(i);
                }
                _ => {
                    let i = rng.below(b.len() + 1);
                    b.insert(i, alphabet[rng.below(alphabet.len())]);
                }
            }
        }
        if let Err(e) = asc::parse(&b, Path::new("m.asc"), projected()) {
            assert!(e.format_kind().is_some(), "{e}");
        }
    }
}

// ---------------------------------------------------------------------------------
// DTED partial cells and datums, absurd ASC cell sizes, degenerate shapes,
// samples on the outer posts.

/// Keeps only the data records of `keep` (file indices) of a `synth_dted` file.
fn drop_records(full: &[u8], n_lat: usize, keep: &[usize]) -> Vec<u8> {
    let rec = 12 + 2 * n_lat;
    let mut out = full[..DTED_DATA].to_vec();
    for &k in keep {
        out.extend(&full[DTED_DATA + k * rec..DTED_DATA + (k + 1) * rec]);
    }
    out
}

#[test]
fn dted_partial_cell_reads_missing_columns_as_voids() {
    let (n_lon, n_lat) = (5, 4);
    let full = synth_dted(n_lon, n_lat, "0060000E", "0000000N", 30, 30, |i, j| {
        Some(10 * i as i32 + j as i32)
    });
    let part = drop_records(&full, n_lat, &[1, 3]);
    let dem = dted::parse(&part, Path::new("partial.dt1")).unwrap();
    assert_eq!((dem.rows(), dem.cols()), (n_lat, n_lon));
    for i in 0..n_lon {
        for j in 0..n_lat {
            let got = dem.post(n_lat - 1 - j, i);
            if i == 1 || i == 3 {
                assert_eq!(got, (10 * i + j) as f32, "({i}, {j})");
            } else {
                assert!(got.is_nan(), "({i}, {j}) should be void: {got}");
            }
        }
    }
    // Records out of order are refused naming the partial cell.
    let swapped = drop_records(&full, n_lat, &[3, 1]);
    let e = dted::parse(&swapped, Path::new("swapped.dt1")).unwrap_err();
    assert_eq!(e.format_kind(), Some(FormatKind::BadValue));
    assert!(e.to_string().contains("partial cell"), "{e}");
    // Half a record is still truncated, and says so.
    let cut = &part[..part.len() - 3];
    let e = dted::parse(cut, Path::new("cut.dt1")).unwrap_err();
    assert_eq!(e.format_kind(), Some(FormatKind::Truncated));
    assert!(e.to_string().contains("partial cell"), "{e}");
}

#[test]
fn dted_other_horizontal_datums_are_refused() {
    let mut b = synth_dted(3, 3, "0060000E", "0000000N", 30, 30, |_, _| Some(5));
    b[80 + 144..80 + 149].copy_from_slice(b"WGS72");
    let e = dted::parse(&b, Path::new("wgs72.dt1")).unwrap_err();
    assert_eq!(e.format_kind(), Some(FormatKind::Unsupported));
    let m = e.to_string();
    assert!(m.contains("WGS72") && m.contains("byte 224"), "{m}");
    b[80 + 144..80 + 149].copy_from_slice(b"WGS84");
    assert!(dted::parse(&b, Path::new("wgs84.dt1")).is_ok());
}

#[test]
fn asc_absurd_cellsize_is_refused() {
    let dir = common::scratch("asc_absurd_cellsize");
    for (name, cs) in [("tiny.asc", "1e-300"), ("huge.asc", "1e300")] {
        let p = dir.join(name);
        let text = format!(
            "ncols 3\nnrows 3\nxllcorner 0\nyllcorner 0\ncellsize {cs}\n1 2 3\n4 5 6\n7 8 9\n"
        );
        std::fs::write(&p, text).unwrap();
        let e = assert_format_err(io::open(&p), FormatKind::BadValue, &p);
        let m = e.to_string();
        assert!(
            m.contains("cellsize") && (m.contains("spacing") || m.contains("±")),
            "{m}"
        );
    }
}

#[test]
fn two_column_raster_has_a_finite_slope() {
    // h = 0.1·x: slope atan(0.1) = 5.71°, whatever the shape.
    for (rows, cols) in [(2, 2), (2, 5), (5, 2), (4, 4)] {
        let h: Vec<f32> = (0..rows * cols)
            .map(|k| ((k % cols) as f32) * 3.0)
            .collect();
        let dem = Dem::new(rows, cols, h, projected(), 0.0, 100.0, 30.0, 30.0).unwrap();
        let slope = dem.stats().mean_slope_deg;
        assert!(
            (slope - 0.1f64.atan().to_degrees()).abs() < 1e-9,
            "{rows}×{cols}: {slope}"
        );
    }
}

#[test]
fn samples_on_the_outer_posts_are_inside() {
    // 3″ posts from 28.6 W: the eastern and southern edges, as printed to 6 decimals
    // and as computed, sample the edge posts; a whole cell beyond is outside.
    let d = 3.0 / 3600.0;
    let (rows, cols) = (121, 121);
    let h: Vec<f32> = (0..rows * cols).map(|k| k as f32).collect();
    let dem = Dem::new(rows, cols, h, Crs::Geographic, -28.6, 38.6, d, d).unwrap();
    let (x1, y1) = dem.native_of((cols - 1) as f64, (rows - 1) as f64);
    let printed = |v: f64| format!("{v:.6}").parse::<f64>().unwrap();
    let corner = dem.post(rows - 1, cols - 1) as f64;
    for (x, y) in [(x1, y1), (printed(x1), printed(y1)), (-28.5, 38.5)] {
        let got = dem.height_at_native(x, y);
        assert!((got - corner).abs() < 0.5, "({x}, {y}): {got} vs {corner}");
    }
    assert!(dem.height_at_native(-28.6, 38.6) == dem.post(0, 0) as f64);
    assert!(dem.height_at_native(x1 + d, y1).is_nan());
    assert!(dem.height_at_native(x1, y1 - d).is_nan());
    // Through the map frame too (rounding of the local-frame round trip).
    let (mx, my) = dem.native_to_map(x1, y1);
    assert!(!dem.height_at(mx, my).is_nan());
}
