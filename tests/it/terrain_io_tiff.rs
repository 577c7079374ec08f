//! GeoTIFF reader and writer: the two real files (cross-checked against independent
//! decodings), round trips, and a corrupted corpus.

use crate::common;
use std::io::Cursor;
use std::path::{Path, PathBuf};
use tiff::encoder::{colortype, TiffEncoder};
use tiff::tags::Tag;
use vtrn::error::FormatKind;
use vtrn::terrain::io::{self, geotiff};
use vtrn::terrain::{Crs, Dem};

/// A small portable generator (SplitMix64) so the tests need no RNG API.
struct SplitMix(u64);
impl SplitMix {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [a, b).
    fn uniform(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

// ---------------------------------------------------------------------------------
// pico_N38W029_deflate.tif: int16, 64×64 tiles, Deflate + predictor, geographic.

const HGT_N: usize = 1201;

/// Raw HGT posts of N38W029 (row 0 = 39 N, col 0 = 29 W), decoded here independently.
fn hgt_post(hgt: &[u8], r: usize, c: usize) -> i16 {
    let k = 2 * (r * HGT_N + c);
    i16::from_be_bytes([hgt[k], hgt[k + 1]])
}

/// Nearest HGT (row, col) to a lat/lon, asserting that the point is on a post.
fn hgt_index(lat: f64, lon: f64) -> (usize, usize) {
    let rf = (39.0 - lat) * 1200.0;
    let cf = (lon + 29.0) * 1200.0;
    let (r, c) = (rf.round(), cf.round());
    assert!(
        (rf - r).abs() < 1e-6 && (cf - c).abs() < 1e-6,
        "({lat}, {lon}) is not on an HGT post: row {rf}, col {cf}"
    );
    assert!((0.0..HGT_N as f64).contains(&r) && (0.0..HGT_N as f64).contains(&c));
    (r as usize, c as usize)
}

/// Bilinear from the raw HGT posts at lat/lon (NaN next to an HGT void).
fn hgt_bilinear(hgt: &[u8], lat: f64, lon: f64) -> f64 {
    let rf = (39.0 - lat) * 1200.0;
    let cf = (lon + 29.0) * 1200.0;
    let (r0, c0) = (
        (rf.floor() as usize).min(HGT_N - 2),
        (cf.floor() as usize).min(HGT_N - 2),
    );
    let (fr, fc) = (rf - r0 as f64, cf - c0 as f64);
    let p = |r, c| {
        let v = hgt_post(hgt, r, c);
        if v == -32768 {
            f64::NAN
        } else {
            v as f64
        }
    };
    let top = p(r0, c0) * (1.0 - fc) + p(r0, c0 + 1) * fc;
    let bot = p(r0 + 1, c0) * (1.0 - fc) + p(r0 + 1, c0 + 1) * fc;
    top * (1.0 - fr) + bot * fr
}

#[test]
fn pico_shape_georeference_and_nodata() {
    let Some(path) = common::data_file("pico_N38W029_deflate.tif") else {
        return;
    };
    let dem = geotiff::read(&path).expect("read pico");
    // 421 columns (east–west) × 301 rows (north–south).
    assert_eq!((dem.cols(), dem.rows()), (421, 301));
    assert!(dem.is_geographic());
    assert_eq!(dem.crs(), &Crs::Geographic);
    assert_eq!(dem.format, "GeoTIFF");
    assert_eq!(dem.vertical_datum, "unknown"); // no VerticalCSTypeGeoKey in the file
    let (x0, y0, dx, dy) = dem.native_geometry();
    // PixelIsArea: corner tiepoint (−28.6004167, 38.6004167) + ½ pixel.
    assert!((x0 - -28.6).abs() < 1e-9, "x0 = {x0}");
    assert!((y0 - 38.6).abs() < 1e-9, "y0 = {y0}");
    assert!((dx - 1.0 / 1200.0).abs() < 1e-15 && (dy - 1.0 / 1200.0).abs() < 1e-15);
    // Last post centre: 38.35 N, 28.25 W.
    let (xe, ye) = dem.native_of(420.0, 300.0);
    assert!(
        (xe - -28.25).abs() < 1e-9 && (ye - 38.35).abs() < 1e-9,
        "{xe} {ye}"
    );

    // The 3×3 nodata block (GDAL_NODATA −32768) in the north-west corner.
    let voids: Vec<(usize, usize)> = (0..dem.rows())
        .flat_map(|r| (0..dem.cols()).map(move |c| (r, c)))
        .filter(|&(r, c)| dem.post(r, c).is_nan())
        .collect();
    assert_eq!(voids.len(), 9, "voids: {voids:?}");
    let (r0, c0) = voids[0];
    assert!(
        r0 < 20 && c0 < 20,
        "the block is in the north-west: {voids:?}"
    );
    for (k, &(r, c)) in voids.iter().enumerate() {
        assert_eq!((r, c), (r0 + k / 3, c0 + k % 3), "a 3×3 block: {voids:?}");
    }
    // int16 values: every non-void height is an integer in the int16 range.
    assert!(dem
        .heights()
        .iter()
        .filter(|h| !h.is_nan())
        .all(|&h| h.fract() == 0.0 && (-32767.0..=32767.0).contains(&h)));
    let s = dem.stats();
    assert!(
        s.max_m > 2000.0 && s.max_m < 2352.0,
        "Pico summit: {}",
        s.max_m
    );
    eprintln!(
        "pico: nodata block at rows {r0}..{}, cols {c0}..{}",
        r0 + 2,
        c0 + 2
    );
}

#[test]
fn pico_matches_raw_hgt_posts_and_bilinear() {
    let (Some(tif), Some(hgt_path)) = (
        common::data_file("pico_N38W029_deflate.tif"),
        common::data_file("N38W029.hgt"),
    ) else {
        return;
    };
    let dem = geotiff::read(&tif).unwrap();
    let hgt = std::fs::read(&hgt_path).unwrap();
    assert_eq!(hgt.len(), 2 * HGT_N * HGT_N);

    // Every non-void post equals the HGT post at the same lat/lon.
    let mut compared = 0;
    for r in 0..dem.rows() {
        for c in 0..dem.cols() {
            let (lon, lat) = dem.native_of(c as f64, r as f64);
            let (hr, hc) = hgt_index(lat, lon);
            let h = dem.post(r, c);
            if h.is_nan() {
                continue;
            }
            assert_eq!(
                h,
                hgt_post(&hgt, hr, hc) as f32,
                "post ({r}, {c}) at {lat} N {lon} E vs HGT ({hr}, {hc})"
            );
            compared += 1;
        }
    }
    assert_eq!(compared, 421 * 301 - 9);

    // Bilinear agreement at seeded random points inside the crop.
    let (x0, y0, _, _) = dem.native_geometry();
    let (x1, y1) = dem.native_of(420.0, 300.0);
    let mut rng = SplitMix(20240607);
    let mut checked = 0;
    for _ in 0..200 {
        let lon = rng.uniform(x0, x1);
        let lat = rng.uniform(y1, y0);
        let got = dem.height_at_native(lon, lat);
        let want = hgt_bilinear(&hgt, lat, lon);
        if got.is_nan() {
            // Only next to the nodata block, in the north-west corner.
            let (c, r) = ((lon - x0) * 1200.0, (y0 - lat) * 1200.0);
            assert!(c < 25.0 && r < 25.0, "unexpected NaN at {lat} N {lon} E");
            continue;
        }
        assert!(
            (got - want).abs() < 0.01,
            "{lat} N {lon} E: GeoTIFF {got} vs HGT {want}"
        );
        checked += 1;
    }
    assert!(checked >= 195, "only {checked} points compared");
}

// ---------------------------------------------------------------------------------
// olinda_dem_utm25s.tif: float32, strips, uncompressed, projected (UTM 25 S).

/// A minimal little-endian classic-TIFF IFD reader (first IFD), written for the test.
fn ifd_values(b: &[u8]) -> std::collections::BTreeMap<u16, Vec<u64>> {
    assert_eq!(&b[0..4], b"II*\0", "little-endian classic TIFF");
    let u16_at = |o: usize| u16::from_le_bytes([b[o], b[o + 1]]);
    let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().unwrap());
    let ifd = u32_at(4) as usize;
    let n = u16_at(ifd) as usize;
    let mut out = std::collections::BTreeMap::new();
    for k in 0..n {
        let e = ifd + 2 + 12 * k;
        let (tag, typ, count) = (u16_at(e), u16_at(e + 2), u32_at(e + 4) as usize);
        let size = match typ {
            3 => 2,
            4 => 4,
            _ => continue, // only SHORT/LONG tags are needed here
        };
        let data = if size * count <= 4 {
            e + 8
        } else {
            u32_at(e + 8) as usize
        };
        let vals = (0..count)
            .map(|i| {
                let o = data + i * size;
                if size == 2 {
                    u16_at(o) as u64
                } else {
                    u32_at(o) as u64
                }
            })
            .collect();
        out.insert(tag, vals);
    }
    out
}

#[test]
fn olinda_projected_and_matches_hand_parsed_strips() {
    let Some(path) = common::data_file("olinda_dem_utm25s.tif") else {
        return;
    };
    let dem = geotiff::read(&path).expect("read olinda");
    assert_eq!((dem.rows(), dem.cols()), (111, 111));
    assert!(!dem.is_geographic());
    // The geokeys say ProjectedCSType 32767 (user-defined; ProjectionGeoKey 16125 =
    // UTM zone 25 S on a GRS80 "unknown" datum), not EPSG 32725: no EPSG code.
    match dem.crs() {
        Crs::Projected { epsg, description } => {
            assert_eq!(*epsg, None);
            assert!(
                description.starts_with("UTM Zone 25, Southern Hemisphere"),
                "{description}"
            );
            assert!(description.contains("GRS80"), "{description}");
        }
        other => panic!("expected projected, got {other:?}"),
    }
    let (x0, y0, dx, dy) = dem.native_geometry();
    assert!(
        (dx - 89.994).abs() < 1e-3 && (dy - 89.994).abs() < 1e-3,
        "{dx} {dy}"
    );
    // Corner tiepoint (288776.25, 9120760.75) → first post centre half a pixel in.
    assert!((x0 - (288776.25 + 0.5 * dx)).abs() < 1e-3, "x0 = {x0}");
    assert!((y0 - (9120760.75 - 0.5 * dy)).abs() < 1e-3, "y0 = {y0}");
    let s = dem.stats();
    assert!(
        s.min_m >= -1.0 && s.max_m <= 88.0,
        "{} .. {}",
        s.min_m,
        s.max_m
    );
    assert_eq!(s.void_fraction, 0.0);

    // Independent decoding of the uncompressed float32 strips.
    let b = std::fs::read(&path).unwrap();
    let t = ifd_values(&b);
    assert_eq!(t[&256], vec![111]);
    assert_eq!(t[&257], vec![111]);
    assert_eq!(t[&258], vec![32]); // bits per sample
    assert_eq!(t[&259], vec![1]); // uncompressed
    assert_eq!(t[&339], vec![3]); // IEEE float
    let rps = t[&278][0] as usize;
    let offsets = &t[&273];
    for r in 0..111 {
        for c in 0..111 {
            let o = offsets[r / rps] as usize + 4 * ((r % rps) * 111 + c);
            let want = f32::from_le_bytes(b[o..o + 4].try_into().unwrap());
            let got = dem.post(r, c);
            assert_eq!(got.to_bits(), want.to_bits(), "post ({r}, {c})");
        }
    }
}

// ---------------------------------------------------------------------------------
// Round trips.

fn synthetic(rows: usize, cols: usize, crs: Crs, x0: f64, y0: f64, dx: f64, dy: f64) -> Dem {
    let mut h = Vec::with_capacity(rows * cols);
    for r in 0..rows {
        for c in 0..cols {
            let v = 250.0 + 40.0 * ((r as f64) * 0.31).sin() * ((c as f64) * 0.17).cos()
                - 0.123_456_7 * r as f64;
            h.push(v as f32);
        }
    }
    for &(r, c) in &[(0, 0), (3, 5), (rows - 1, cols - 1), (rows / 2, cols / 3)] {
        h[r * cols + c] = f32::NAN;
    }
    Dem::new(rows, cols, h, crs, x0, y0, dx, dy).unwrap()
}

fn assert_same(a: &Dem, b: &Dem) {
    assert_eq!((a.rows(), a.cols()), (b.rows(), b.cols()));
    for (k, (&ha, &hb)) in a.heights().iter().zip(b.heights()).enumerate() {
        if ha.is_nan() {
            assert!(hb.is_nan(), "post {k}: void lost");
        } else {
            assert_eq!(ha.to_bits(), hb.to_bits(), "post {k}: {ha} vs {hb}");
        }
    }
    let (ga, gb) = (a.native_geometry(), b.native_geometry());
    let tol = 1e-9 * (ga.0.abs() + ga.1.abs()).max(1.0);
    assert!(
        (ga.0 - gb.0).abs() <= tol && (ga.1 - gb.1).abs() <= tol,
        "{ga:?} vs {gb:?}"
    );
    assert_eq!((ga.2, ga.3), (gb.2, gb.3), "spacing");
    assert_eq!(a.crs(), b.crs());
    assert_eq!(a.vertical_datum, b.vertical_datum);
    assert_eq!(b.format, "GeoTIFF");
}

#[test]
fn round_trip_projected_with_epsg_and_voids() {
    let dir = common::scratch("tiff_round_trip_projected");
    let crs = Crs::Projected {
        epsg: Some(32632),
        description: "WGS 84 / UTM zone 32N".into(),
    };
    let mut dem = synthetic(37, 53, crs, 512_345.5, 5_234_567.25, 30.0, 30.0);
    dem.vertical_datum = "EGM96".into();
    let path = dir.join("utm.tif");
    geotiff::write(&dem, &path).unwrap();
    let back = geotiff::read(&path).unwrap();
    assert_same(&dem, &back);
    // Nothing but the target is left in the directory (atomic write).
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("utm.tif")]);
}

#[test]
fn round_trip_projected_local_metres_without_epsg() {
    let dir = common::scratch("tiff_round_trip_local");
    let crs = Crs::Projected {
        epsg: None,
        description: "synthetic local metres".into(),
    };
    let mut dem = synthetic(20, 31, crs, -1500.0, 2500.0, 12.5, 10.0);
    dem.vertical_datum = "mean sea level (synthetic)".into();
    let path = dir.join("local.tif");
    // Through the extension dispatch in terrain::io.
    io::save(&dem, &path).unwrap();
    let back = io::open(&path).unwrap();
    assert_same(&dem, &back);
}

#[test]
fn round_trip_geographic() {
    let dir = common::scratch("tiff_round_trip_geographic");
    let d = 1.0 / 1200.0;
    let dem = synthetic(41, 29, Crs::Geographic, 9.2 + 0.5 * d, 47.3, d, d);
    let path = dir.join("geo.tif");
    geotiff::write(&dem, &path).unwrap();
    let back = geotiff::read(&path).unwrap();
    assert_same(&dem, &back);
    assert!(back.frame().is_some());
    // Same map frame (centred on the DEM).
    let (fa, fb) = (dem.map_grid(), back.map_grid());
    assert!((fa.dx - fb.dx).abs() < 1e-9 && (fa.x0 - fb.x0).abs() < 1e-6);
}

// ---------------------------------------------------------------------------------
// Hand-made TIFFs: variants the reader must accept or reject.

/// GeoTIFF tags to attach to a test image.
struct Geo<'a> {
    scale: Option<&'a [f64]>,
    tie: Option<&'a [f64]>,
    matrix: Option<&'a [f64]>,
    keys: Option<&'a [u16]>,
    nodata: Option<&'a str>,
    /// GDAL_METADATA (42112) XML.
    metadata: Option<&'a str>,
}

const GEO_KEYS_4326: &[u16] = &[1, 1, 0, 3, 1024, 0, 1, 2, 1025, 0, 1, 1, 2048, 0, 1, 4326];

impl Geo<'_> {
    fn plain() -> Geo<'static> {
        Geo {
            scale: Some(&[0.001, 0.001, 0.0]),
            tie: Some(&[0.0, 0.0, 0.0, 10.0, 45.0, 0.0]),
            matrix: None,
            keys: Some(GEO_KEYS_4326),
            nodata: None,
            metadata: None,
        }
    }
    fn none() -> Geo<'static> {
        Geo {
            scale: None,
            tie: None,
            matrix: None,
            keys: None,
            nodata: None,
            metadata: None,
        }
    }
}

fn write_geo<W: std::io::Write + std::io::Seek, K: tiff::encoder::TiffKind>(
    d: &mut tiff::encoder::DirectoryEncoder<'_, W, K>,
    g: &Geo,
) {
    if let Some(s) = g.scale {
        d.write_tag(Tag::Unknown(33550), s).unwrap();
    }
    if let Some(t) = g.tie {
        d.write_tag(Tag::Unknown(33922), t).unwrap();
    }
    if let Some(m) = g.matrix {
        d.write_tag(Tag::Unknown(34264), m).unwrap();
    }
    if let Some(k) = g.keys {
        d.write_tag(Tag::Unknown(34735), k).unwrap();
    }
    if let Some(n) = g.nodata {
        d.write_tag(Tag::Unknown(42113), n).unwrap();
    }
    if let Some(m) = g.metadata {
        d.write_tag(Tag::Unknown(42112), m).unwrap();
    }
}

/// A 6-column × 4-row float32 TIFF with the given tags.
fn f32_tiff(g: &Geo) -> Vec<u8> {
    let data: Vec<f32> = (0..24).map(|k| k as f32 * 1.5).collect();
    let mut cur = Cursor::new(Vec::new());
    {
        let mut enc = TiffEncoder::new(&mut cur).unwrap();
        let mut img = enc.new_image::<colortype::Gray32Float>(6, 4).unwrap();
        write_geo(img.encoder(), g);
        img.write_data(&data).unwrap();
    }
    cur.into_inner()
}

/// A 6×4 int16 TIFF, LZW + horizontal predictor, in 1-row strips.
fn i16_tiff(g: &Geo, data: &[i16]) -> Vec<u8> {
    let mut cur = Cursor::new(Vec::new());
    {
        let mut enc = TiffEncoder::new(&mut cur)
            .unwrap()
            .with_compression(tiff::encoder::Compression::Lzw)
            .with_predictor(tiff::encoder::Predictor::Horizontal);
        let mut img = enc.new_image::<colortype::GrayI16>(6, 4).unwrap();
        img.rows_per_strip(1).unwrap();
        write_geo(img.encoder(), g);
        img.write_data(data).unwrap();
    }
    cur.into_inner()
}

fn put(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn int16_lzw_predictor_strips_with_padded_nodata_and_pixel_is_point() {
    let dir = common::scratch("tiff_int16_variants");
    let mut data: Vec<i16> = (0..24).map(|k| 100 - 7 * k as i16).collect();
    data[7] = -9999;
    data[20] = -9999;
    // GDAL_NODATA with surrounding whitespace; PixelIsPoint raster type.
    let keys = [1, 1, 0, 3, 1024, 0, 1, 2, 1025, 0, 1, 2, 2048, 0, 1, 4326];
    let g = Geo {
        keys: Some(&keys),
        nodata: Some("  -9999 \t"),
        ..Geo::plain()
    };
    let p = put(&dir, "i16.tif", &i16_tiff(&g, &data));
    let dem = geotiff::read(&p).unwrap();
    assert_eq!((dem.rows(), dem.cols()), (4, 6));
    for (k, &v) in data.iter().enumerate() {
        let h = dem.heights()[k];
        if v == -9999 {
            assert!(h.is_nan(), "post {k}");
        } else {
            assert_eq!(h, v as f32, "post {k}");
        }
    }
    // PixelIsPoint: the tiepoint is the first post centre itself.
    let (x0, y0, dx, dy) = dem.native_geometry();
    assert_eq!((x0, y0, dx, dy), (10.0, 45.0, 0.001, 0.001));
}

#[test]
fn model_transformation_without_rotation_is_accepted() {
    let dir = common::scratch("tiff_transformation");
    let m = [
        2.0, 0.0, 0.0, 1000.0, //
        0.0, -3.0, 0.0, 5000.0, //
        0.0, 0.0, 0.0, 0.0, //
        0.0, 0.0, 0.0, 1.0,
    ];
    let keys = [1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, 32725];
    let g = Geo {
        scale: None,
        tie: None,
        matrix: Some(&m),
        keys: Some(&keys),
        nodata: None,
        metadata: None,
    };
    let p = put(&dir, "matrix.tif", &f32_tiff(&g));
    let dem = geotiff::read(&p).unwrap();
    assert_eq!(dem.native_geometry(), (1001.0, 4998.5, 2.0, 3.0));
    assert_eq!(
        dem.crs(),
        &Crs::Projected {
            epsg: Some(32725),
            // No citation: the name from the EPSG table.
            description: "WGS 84 / UTM zone 25S".into()
        }
    );

    let mut rot = m;
    rot[1] = 0.5;
    let g = Geo {
        matrix: Some(&rot),
        ..g
    };
    let p = put(&dir, "rotated.tif", &f32_tiff(&g));
    let err = geotiff::read(&p).unwrap_err();
    assert_eq!(err.format_kind(), Some(FormatKind::Unsupported), "{err}");
}

// ---------------------------------------------------------------------------------
// Corrupted corpus.

fn expect_kind(path: &Path, kind: FormatKind) {
    let err = match geotiff::read(path) {
        Ok(d) => panic!(
            "{}: read a {}×{} DEM, expected {kind}",
            path.display(),
            d.rows(),
            d.cols()
        ),
        Err(e) => e,
    };
    let msg = err.to_string();
    eprintln!("{msg}");
    assert_eq!(err.format_kind(), Some(kind), "{msg}");
    let name = path.file_name().unwrap().to_string_lossy();
    assert!(
        msg.contains(name.as_ref()),
        "message does not name the file: {msg}"
    );
}

#[test]
fn corrupted_corpus_gives_typed_errors() {
    let dir = common::scratch("tiff_corrupted");

    // Files derived from the real one.
    if let Some(pico) = common::data_file("pico_N38W029_deflate.tif") {
        let b = std::fs::read(pico).unwrap();
        expect_kind(
            &put(&dir, "trunc_1000.tif", &b[..1000]),
            FormatKind::Truncated,
        );
        expect_kind(
            &put(&dir, "trunc_half.tif", &b[..b.len() / 2]),
            FormatKind::Truncated,
        );
        expect_kind(&put(&dir, "trunc_40.tif", &b[..40]), FormatKind::Truncated);
        let mut flipped = b.clone();
        flipped[2] ^= 0xFF; // the magic 42 → 213
        expect_kind(&put(&dir, "bad_magic.tif", &flipped), FormatKind::Header);
        let mut flipped = b.clone();
        flipped[0] = b'X'; // byte-order mark
        expect_kind(&put(&dir, "bad_order.tif", &flipped), FormatKind::Header);
    }

    // Garbage and near-empty files.
    let mut rng = SplitMix(7);
    let mut garbage: Vec<u8> = (0..4096).map(|_| rng.next_u64() as u8).collect();
    garbage[0] = b'G';
    expect_kind(&put(&dir, "garbage.tif", &garbage), FormatKind::Header);
    expect_kind(&put(&dir, "empty.tif", b""), FormatKind::Header);
    expect_kind(
        &put(&dir, "text.tif", b"this is not a TIFF file\n"),
        FormatKind::Header,
    );

    // A valid TIFF with no GeoTIFF tags.
    expect_kind(
        &put(&dir, "no_geo.tif", &f32_tiff(&Geo::none())),
        FormatKind::Missing,
    );
    // Georeferenced but without a GeoKeyDirectory.
    let g = Geo {
        keys: None,
        ..Geo::plain()
    };
    expect_kind(
        &put(&dir, "no_keys.tif", &f32_tiff(&g)),
        FormatKind::Missing,
    );
    // A tiepoint without a pixel scale.
    let g = Geo {
        scale: None,
        ..Geo::plain()
    };
    expect_kind(
        &put(&dir, "no_scale.tif", &f32_tiff(&g)),
        FormatKind::Missing,
    );
    // Negative and zero pixel scale.
    for (name, s) in [
        ("neg_scale.tif", [0.001, -0.001, 0.0]),
        ("zero_scale.tif", [0.0, 0.001, 0.0]),
    ] {
        let g = Geo {
            scale: Some(&s),
            ..Geo::plain()
        };
        expect_kind(&put(&dir, name, &f32_tiff(&g)), FormatKind::BadValue);
    }
    // A GDAL_NODATA that is not a number.
    let g = Geo {
        nodata: Some("none"),
        ..Geo::plain()
    };
    expect_kind(
        &put(&dir, "nodata_text.tif", &f32_tiff(&g)),
        FormatKind::NotNumeric,
    );
    // A GeoKeyDirectory announcing more keys than it holds.
    let keys = [1, 1, 0, 9, 1024, 0, 1, 2];
    let g = Geo {
        keys: Some(&keys),
        ..Geo::plain()
    };
    expect_kind(
        &put(&dir, "short_keys.tif", &f32_tiff(&g)),
        FormatKind::BadValue,
    );

    // An RGB (3-band) TIFF, georeferenced.
    let rgb = {
        let mut cur = Cursor::new(Vec::new());
        {
            let mut enc = TiffEncoder::new(&mut cur).unwrap();
            let mut img = enc.new_image::<colortype::RGB8>(8, 8).unwrap();
            write_geo(img.encoder(), &Geo::plain());
            img.write_data(&[128u8; 8 * 8 * 3]).unwrap();
        }
        cur.into_inner()
    };
    expect_kind(&put(&dir, "rgb.tif", &rgb), FormatKind::Unsupported);
    // A 64-bit integer band (an unsupported sample type).
    let i64_tif = {
        let mut cur = Cursor::new(Vec::new());
        {
            let mut enc = TiffEncoder::new(&mut cur).unwrap();
            let mut img = enc.new_image::<colortype::GrayI64>(4, 4).unwrap();
            write_geo(img.encoder(), &Geo::plain());
            img.write_data(&[5i64; 16]).unwrap();
        }
        cur.into_inner()
    };
    expect_kind(&put(&dir, "int64.tif", &i64_tif), FormatKind::Unsupported);
}

/// Sets the value count of `tag` in the first IFD of a little-endian classic TIFF.
fn set_tag_count(b: &mut [u8], tag: u16, count: u32) {
    let ifd = u32::from_le_bytes(b[4..8].try_into().unwrap()) as usize;
    let n = u16::from_le_bytes([b[ifd], b[ifd + 1]]) as usize;
    for k in 0..n {
        let e = ifd + 2 + 12 * k;
        if u16::from_le_bytes([b[e], b[e + 1]]) == tag {
            b[e + 4..e + 8].copy_from_slice(&count.to_le_bytes());
            return;
        }
    }
    panic!("tag {tag} not in the IFD");
}

/// A SampleFormat tag with zero values (the `tiff` crate panics on it, index out of
/// bounds in `Image::from_reader`, before 0.11) is refused: the error names the tag,
/// and the CLI prints one line with no panic message.
#[test]
fn empty_sample_format_is_one_typed_line() {
    let dir = common::scratch("tiff_empty_sample_format");
    let mut b = f32_tiff(&Geo::plain());
    set_tag_count(&mut b, 339, 0); // SampleFormat with no values
    let p = put(&dir, "empty_sample_format.tif", &b);
    expect_kind(&p, FormatKind::BadValue);
    let e = geotiff::read(&p).unwrap_err().to_string();
    assert!(e.contains("SampleFormat"), "{e}");
    let out = common::vtrn(&["terrain", "info", common::s(&p)]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("SampleFormat"), "{stderr}");
}

/// Random byte mutations of the real files: every one reads or fails with a typed
/// format error naming the file; none panics (the reader's `catch_unwind` guard
/// included).
#[test]
fn mutated_files_never_panic() {
    let (Some(pico), Some(olinda)) = (
        common::data_file("pico_N38W029_deflate.tif"),
        common::data_file("olinda_dem_utm25s.tif"),
    ) else {
        return;
    };
    let name = Path::new("mutant.tif");
    let mut rng = SplitMix(99);
    let (mut ok, mut failed) = (0, 0);
    for (b, header_len) in [
        (std::fs::read(pico).unwrap(), 736),
        (std::fs::read(olinda).unwrap(), 638),
    ] {
        for i in 0..1000 {
            let mut m = b.clone();
            // Mostly the header, IFD and tag data, sometimes the pixel data.
            let span = if i % 4 == 0 { m.len() } else { header_len };
            for _ in 0..1 + rng.below(4) {
                let k = rng.below(span);
                m[k] = rng.next_u64() as u8;
            }
            if i % 7 == 0 {
                m.truncate(rng.below(m.len()));
            }
            match geotiff::decode(name, &m) {
                Ok(_) => ok += 1,
                Err(e) => {
                    assert!(e.format_kind().is_some(), "not a format error: {e}");
                    assert!(e.to_string().contains("mutant.tif"), "{e}");
                    failed += 1;
                }
            }
        }
    }
    eprintln!("mutants: {ok} read, {failed} rejected");
    assert!(failed > 0);
}

// ---------------------------------------------------------------------------------
// Units, datums, GDAL scale/offset, absurd pixel scales.

/// A projected 6×4 float32 GeoTIFF with 300-unit pixels and the given GeoKeys.
fn projected_tiff(keys: &[u16], metadata: Option<&str>) -> Vec<u8> {
    f32_tiff(&Geo {
        scale: Some(&[300.0, 300.0, 0.0]),
        tie: Some(&[0.0, 0.0, 0.0, 2_000_000.0, 300_000.0, 0.0]),
        keys: Some(keys),
        metadata,
        ..Geo::plain()
    })
}

/// GeoKeys: projected, PixelIsArea, ProjectedCSType `pcs`, then `extra` key entries.
fn projected_keys(pcs: u16, extra: &[[u16; 4]]) -> Vec<u16> {
    let mut k = vec![1, 1, 0, 3 + extra.len() as u16];
    k.extend([1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, pcs]);
    k.extend(extra.iter().flatten());
    k
}

/// Mean slope of `f32_tiff`'s heights (k · 1.5, row-major 6 × 4) at `s` m posts.
fn f32_tiff_slope_deg(s: f64) -> f64 {
    let (gx, gy) = (1.5 / s, 6.0 * 1.5 / s);
    (gx * gx + gy * gy).sqrt().atan().to_degrees()
}

#[test]
fn projected_feet_are_converted_to_metres() {
    let dir = common::scratch("tiff_feet");
    let us_ft = 1200.0 / 3937.0;
    // EPSG:2272 (Pennsylvania South, US survey feet) without a unit key: the EPSG
    // definition gives the unit; with ProjLinearUnitsGeoKey 9002 (foot) the key does.
    for (name, keys, m) in [
        ("epsg2272.tif", projected_keys(2272, &[]), us_ft),
        (
            "key9003.tif",
            projected_keys(32767, &[[3076, 0, 1, 9003]]),
            us_ft,
        ),
        (
            "key9002.tif",
            projected_keys(2272, &[[3076, 0, 1, 9002]]),
            0.3048,
        ),
    ] {
        let p = put(&dir, name, &projected_tiff(&keys, None));
        let dem = geotiff::read(&p).unwrap();
        let (sx, sy) = dem.spacing_m();
        assert!(
            (sx - 300.0 * m).abs() < 1e-9 && (sy - 300.0 * m).abs() < 1e-9,
            "{name}: {sx} {sy}"
        );
        let (x0, _, _, _) = dem.native_geometry();
        assert!((x0 - 2_000_150.0 * m).abs() < 1e-6, "{name}: {x0}");
        let slope = dem.stats().mean_slope_deg;
        assert!(
            (slope - f32_tiff_slope_deg(300.0 * m)).abs() < 1e-6,
            "{name}: {slope}"
        );
        let Crs::Projected { description, .. } = dem.crs() else {
            panic!("projected")
        };
        assert!(description.contains("foot"), "{description}");
        // What vtrn writes states metres, and reads back the same geometry.
        let out = dir.join(format!("back_{name}"));
        io::save(&dem, &out).unwrap();
        let back = geotiff::read(&out).unwrap();
        assert!((back.spacing_m().0 - sx).abs() < 1e-9);
    }
    // A unit without a conversion (3076 = 9037, the Clarke yard) is refused, naming it.
    let p = put(
        &dir,
        "yard.tif",
        &projected_tiff(&projected_keys(32767, &[[3076, 0, 1, 9037]]), None),
    );
    expect_kind(&p, FormatKind::Unsupported);
    assert!(geotiff::read(&p).unwrap_err().to_string().contains("9037"));
    // An EPSG code outside the table without a unit key: the unit is unknown.
    let p = put(
        &dir,
        "unknown_pcs.tif",
        &projected_tiff(&projected_keys(9999, &[]), None),
    );
    expect_kind(&p, FormatKind::Unsupported);
}

#[test]
fn non_wgs84_geographic_crs_is_refused_naming_it() {
    let dir = common::scratch("tiff_datums");
    let geo = |extra: &[[u16; 4]]| {
        let mut k = vec![
            1,
            1,
            0,
            2 + extra.len() as u16,
            1024,
            0,
            1,
            2,
            1025,
            0,
            1,
            1,
        ];
        k.extend(extra.iter().flatten());
        k
    };
    for (name, keys, needle) in [
        ("nad27.tif", geo(&[[2048, 0, 1, 4267]]), "NAD27"),
        ("wgs72.tif", geo(&[[2048, 0, 1, 4322]]), "WGS 72"),
        ("ntf_paris.tif", geo(&[[2048, 0, 1, 4807]]), "grad"),
        (
            "grads.tif",
            geo(&[[2048, 0, 1, 32767], [2054, 0, 1, 9105]]),
            "grad",
        ),
        (
            "datum.tif",
            geo(&[[2048, 0, 1, 32767], [2050, 0, 1, 6267]]),
            "6267",
        ),
    ] {
        let g = Geo {
            keys: Some(&keys),
            ..Geo::plain()
        };
        let p = put(&dir, name, &f32_tiff(&g));
        expect_kind(&p, FormatKind::Unsupported);
        let e = geotiff::read(&p).unwrap_err().to_string();
        assert!(e.contains(needle) && e.contains("WGS84"), "{name}: {e}");
    }
    // WGS84 stated through the datum key reads.
    let keys = geo(&[[2048, 0, 1, 32767], [2050, 0, 1, 6326], [2054, 0, 1, 9102]]);
    let g = Geo {
        keys: Some(&keys),
        ..Geo::plain()
    };
    assert!(geotiff::read(&put(&dir, "wgs84_datum.tif", &f32_tiff(&g))).is_ok());
}

#[test]
fn gdal_scale_offset_and_vertical_units_are_applied() {
    let dir = common::scratch("tiff_scale_offset");
    let md = r#"<GDALMetadata>
  <Item name="OFFSET" sample="0" role="offset">100</Item>
  <Item name="SCALE" sample="0" role="scale">0.1</Item>
</GDALMetadata>"#;
    let keys = projected_keys(32625, &[]);
    let dem = geotiff::read(&put(&dir, "scaled.tif", &projected_tiff(&keys, Some(md)))).unwrap();
    for (k, &h) in dem.heights().iter().enumerate() {
        let want = (k as f32 * 1.5) as f64 * 0.1 + 100.0;
        assert!((h as f64 - want).abs() < 1e-4, "{k}: {h} vs {want}");
    }
    // Heights in feet (VerticalUnitsGeoKey 9002).
    let keys = projected_keys(32625, &[[4099, 0, 1, 9002]]);
    let dem = geotiff::read(&put(&dir, "feet.tif", &projected_tiff(&keys, None))).unwrap();
    assert!((dem.heights()[2] as f64 - 3.0 * 0.3048).abs() < 1e-6);
    // Malformed metadata, a zero scale, a non-numeric offset: refused.
    let keys = projected_keys(32625, &[]);
    for (name, md, kind) in [
        (
            "bad_xml.tif",
            "<GDALMetadata><Item role=\"scale\">0.1</GDALMetadata>",
            FormatKind::BadValue,
        ),
        (
            "zero.tif",
            "<GDALMetadata><Item role=\"scale\">0</Item></GDALMetadata>",
            FormatKind::BadValue,
        ),
        (
            "text.tif",
            "<GDALMetadata><Item role=\"offset\">ten</Item></GDALMetadata>",
            FormatKind::NotNumeric,
        ),
    ] {
        let p = put(&dir, name, &projected_tiff(&keys, Some(md)));
        expect_kind(&p, kind);
        assert!(geotiff::read(&p)
            .unwrap_err()
            .to_string()
            .contains("GDAL_METADATA"));
    }
}

#[test]
fn absurd_pixel_scales_are_refused() {
    let dir = common::scratch("tiff_absurd_scale");
    for (name, s) in [
        ("huge.tif", [1e308, 1e308, 0.0]),
        ("tiny.tif", [5e-324, 5e-324, 0.0]),
    ] {
        let g = Geo {
            scale: Some(&s),
            ..Geo::plain()
        };
        let p = put(&dir, name, &f32_tiff(&g));
        expect_kind(&p, FormatKind::BadValue);
        assert!(geotiff::read(&p)
            .unwrap_err()
            .to_string()
            .contains("ModelPixelScale"));
    }
}
