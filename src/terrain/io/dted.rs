//! DTED level 0/1/2 reader (MIL-PRF-89020B): tape labels, the UHL/DSI/ACC headers and
//! the checksummed longitude records, read into a north-up [`Dem`].
//!
//! # What is read
//!
//! - Any leading 80-byte tape labels starting with `VOL` or `HDR` are skipped (as GDAL
//!   does), then the three headers: **UHL** (80 bytes: SW origin `DDDMMSSH`, intervals
//!   in tenths of an arc-second, column and row counts), **DSI** (648 bytes: product
//!   level → [`Dem::format`] `"DTED0"`/`"DTED1"`/`"DTED2"`; vertical datum →
//!   [`Dem::vertical_datum`], `E96` → `"EGM96"`, `MSL` → `"MSL"`) and **ACC**
//!   (2700 bytes, sentinel only). Early products that swapped latitude and longitude in
//!   the UHL (the "longitude" hemisphere letter is N or S) are swapped back.
//! - The UHL counts are trusted: the file must be exactly
//!   `labels + 3428 + n_lon·(12 + 2·n_lat)` bytes (shorter → [`FormatKind::Truncated`],
//!   longer → [`FormatKind::WrongSize`]), or hold whole records for fewer columns: a
//!   **partial cell** (as GDAL reads them), whose records name their columns by their
//!   longitude counts (strictly increasing) and whose missing columns read as voids.
//!   `n_lon` may differ from `n_lat` (above 50° the longitude interval grows).
//! - One data record per longitude line, west to east: sentinel `0xAA`, block count,
//!   longitude count (must equal the column index), latitude count (must be 0),
//!   `n_lat` big-endian **signed-magnitude** heights south → north, and a 32-bit
//!   checksum (the byte sum of the record before it), which is always verified
//!   ([`FormatKind::Checksum`], naming the column and the record's byte offset).
//! - Void −32767 becomes NaN.
//! - The DSI horizontal datum must be `WGS84` (or blank, taken as WGS84): any other
//!   (`WGS72`, ...) is refused naming it, since the posts would be off by the datum
//!   shift.
//! - **Two's-complement workaround** (as GDAL's): some producers store negative heights
//!   in two's complement. A signed-magnitude decode below −16000 m that is not the
//!   void −32767 cannot be a real height, so such a post is re-read as two's
//!   complement (`0xFFF9` → −7 m instead of −32761 m). No warning is emitted; a
//!   correct file never triggers it.
//!
//! # Georeference
//!
//! Posts are points (pixel-is-point): [`Crs::Geographic`], `x0` = origin longitude,
//! `y0` = origin latitude + (n_lat − 1)·Δlat, `dx` = Δlon, `dy` = Δlat, in degrees
//! (intervals / 36000). Records are transposed to the north-up, row-major grid of
//! [`Dem`]: `grid[row][col] = record[col].height[n_lat − 1 − row]`.
use crate::error::{Error, FormatKind, Location, Result};
use crate::terrain::{Crs, Dem};
use std::path::Path;

/// Length of a tape label (`VOL…`/`HDR…`) that may precede the UHL: one 80-byte card.
const TAPE_LABEL_LEN: usize = 80;
/// The starts of the tape labels skipped before the UHL (the ones GDAL skips).
const TAPE_LABEL_PREFIXES: [&[u8]; 2] = [b"VOL", b"HDR"];
/// Length of the UHL record.
const UHL_LEN: usize = 80;
/// Length of the DSI record.
const DSI_LEN: usize = 648;
/// Length of the ACC record.
const ACC_LEN: usize = 2700;
/// Bytes of UHL + DSI + ACC.
const HEADERS_LEN: usize = UHL_LEN + DSI_LEN + ACC_LEN;

/// A fixed-width ASCII field of a header record, at a **1-based** position as the
/// specification (and GDAL's `DTEDGetField`) numbers them.
#[derive(Clone, Copy)]
struct Field {
    pos: usize,
    len: usize,
}

impl Field {
    /// The field's 0-based byte offset in the file, in the record starting at `rec_off`.
    const fn start(self, rec_off: usize) -> usize {
        rec_off + self.pos - 1
    }

    /// The field's bytes, in the record starting at `rec_off`.
    fn of(self, bytes: &[u8], rec_off: usize) -> &[u8] {
        let start = self.start(rec_off);
        &bytes[start..start + self.len]
    }
}

/// A record's 3-byte sentinel (`UHL`, `DSI`, `ACC`), at the record's start.
const SENTINEL: Field = Field { pos: 1, len: 3 };

/// One axis of the UHL's south-west origin: a `DDDMMSSH` field, H its hemisphere letter.
struct OriginAxis {
    field: Field,
    /// The field's name in errors.
    what: &'static str,
    /// The hemisphere letters of positive and negative angles.
    positive: u8,
    negative: u8,
    /// The largest angle, degrees.
    max_deg: f64,
}

impl OriginAxis {
    /// The axis whose `DDDMMSSH` field (8 bytes) is at 1-based position `pos`.
    const fn at(pos: usize, what: &'static str, positive: u8, negative: u8, max_deg: f64) -> Self {
        OriginAxis {
            field: Field { pos, len: 8 },
            what,
            positive,
            negative,
            max_deg,
        }
    }

    fn is_hemisphere(&self, h: u8) -> bool {
        h == self.positive || h == self.negative
    }
}

/// UHL longitude of the origin: E or W, at most 180°.
const LON: OriginAxis = OriginAxis::at(5, "UHL origin longitude", b'E', b'W', 180.0);
/// UHL latitude of the origin: N or S, at most 90° (also the bound of the northern
/// posts).
const LAT: OriginAxis = OriginAxis::at(13, "UHL origin latitude", b'N', b'S', 90.0);
/// UHL longitude interval, tenths of an arc-second.
const UHL_LON_INTERVAL: Field = Field { pos: 21, len: 4 };
/// UHL latitude interval, tenths of an arc-second.
const UHL_LAT_INTERVAL: Field = Field { pos: 25, len: 4 };
/// UHL number of longitude lines (columns, data records).
const UHL_N_LON: Field = Field { pos: 48, len: 4 };
/// UHL number of latitude points per longitude line (rows).
const UHL_N_LAT: Field = Field { pos: 52, len: 4 };
/// DSI product level, `DTED0`/`DTED1`/`DTED2`.
const DSI_LEVEL: Field = Field { pos: 60, len: 5 };
/// DSI vertical datum, e.g. `E96` or `MSL`.
const DSI_VERTICAL_DATUM: Field = Field { pos: 142, len: 3 };
/// DSI horizontal datum, e.g. `WGS84`.
const DSI_HORIZONTAL_DATUM: Field = Field { pos: 145, len: 5 };
/// The horizontal datum read (the only one: heights on another datum are refused).
const WGS84: &str = "WGS84";

/// The product levels that name [`Dem::format`]; any other level reads as `"DTED"`.
const LEVELS: [&[u8]; 3] = [b"DTED0", b"DTED1", b"DTED2"];
/// The fewest posts along each axis: a grid needs two to have a spacing.
const MIN_POSTS: usize = 2;
/// Tenths of an arc-second per degree: the unit of the UHL intervals.
const INTERVAL_UNITS_PER_DEGREE: f64 = 36000.0;
/// Slack on the northern posts' 90° check: the rounding of
/// origin + (n_lat − 1)·Δlat in f64, not a real overshoot.
const POLE_SLACK_DEG: f64 = 1e-9;
/// Minutes and seconds of a `DDDMMSS` angle are below this.
const SEXAGESIMAL_BASE: f64 = 60.0;

/// Sentinel byte of a data record.
const RECORD_SENTINEL: u8 = 0xAA;
/// Offset in a data record of its longitude count (big-endian u16): after the
/// sentinel (1 byte) and the block count (3 bytes).
const RECORD_LON_COUNT: usize = 4;
/// Offset in a data record of its latitude count (big-endian u16).
const RECORD_LAT_COUNT: usize = 6;
/// Bytes of a data record before its heights: sentinel, block, longitude and latitude
/// counts.
const RECORD_HEAD_LEN: usize = 8;
/// Bytes of the checksum that closes a data record.
const CHECKSUM_LEN: usize = 4;
/// Bytes of one height in a data record (big-endian signed magnitude).
const HEIGHT_BYTES: usize = 2;
/// Bytes of a data record besides its heights (the 12 of `12 + 2·n_lat`).
const RECORD_OVERHEAD: usize = RECORD_HEAD_LEN + CHECKSUM_LEN;

/// The void (null) value.
const VOID: i32 = -32767;
/// The lowest signed-magnitude decode taken as a real height: nothing on Earth is
/// anywhere near 16 km below the geoid, so a lower value (other than [`VOID`]) is a
/// two's-complement negative height (see the module docs).
const LOWEST_HEIGHT_M: i32 = -16000;

/// Reads a DTED file.
pub fn read(path: &Path) -> Result<Dem> {
    let bytes = crate::fsio::read_bytes(path)?;
    parse(&bytes, path)
}

/// Parses DTED bytes; `path` only names the source in errors.
pub fn parse(bytes: &[u8], path: &Path) -> Result<Dem> {
    let parser = DtedParser { bytes, path };
    let base = tape_labels_len(bytes);
    parser.check_headers_fit(base)?;
    let uhl = parser.uhl(base)?;
    let dsi = base + UHL_LEN;
    let (format, vertical_datum) = parser.dsi(dsi)?;
    let acc = dsi + DSI_LEN;
    parser.sentinel(acc, "ACC")?;
    let data = acc + ACC_LEN;
    let n_records = parser.check_size(base, data, &uhl)?;
    let heights = parser.records(data, &uhl, n_records)?;
    let mut dem = parser.georeference(base, &uhl, heights)?;
    dem.format = format;
    dem.vertical_datum = vertical_datum;
    Ok(dem)
}

/// Bytes of the leading tape labels (none, or several 80-byte `VOL`/`HDR` cards).
fn tape_labels_len(bytes: &[u8]) -> usize {
    let mut base = 0usize;
    while bytes.len() >= base + TAPE_LABEL_LEN
        && TAPE_LABEL_PREFIXES
            .iter()
            .any(|p| bytes[base..].starts_with(p))
    {
        base += TAPE_LABEL_LEN;
    }
    base
}

/// What the UHL says about the grid.
struct Uhl {
    /// South-west origin, degrees (west and south negative).
    lon0: f64,
    lat0: f64,
    /// File offset of the latitude origin field (named by the 90° check).
    lat_off: usize,
    /// Post intervals, tenths of an arc-second.
    lon_int: usize,
    lat_int: usize,
    /// Longitude lines (columns) and latitude points (rows).
    n_lon: usize,
    n_lat: usize,
}

impl Uhl {
    /// Length of one data record.
    fn record_len(&self) -> usize {
        RECORD_OVERHEAD + HEIGHT_BYTES * self.n_lat
    }
}

/// The parser of one DTED file: its bytes, and its path for the errors (which name
/// the byte offset).
struct DtedParser<'a> {
    bytes: &'a [u8],
    path: &'a Path,
}

impl DtedParser<'_> {
    fn err(&self, off: usize, kind: FormatKind, detail: String) -> Error {
        Error::format(self.path, Location::Byte(off as u64), kind, detail)
    }

    /// The three headers must fit before anything in them is read.
    fn check_headers_fit(&self, base: usize) -> Result<()> {
        let len = self.bytes.len();
        if len >= base + HEADERS_LEN {
            return Ok(());
        }
        Err(self.err(
            len,
            FormatKind::Truncated,
            format!(
                "file is {len} bytes, too short for the DTED headers (UHL + DSI + ACC = {HEADERS_LEN} bytes{})",
                if base > 0 { format!(" after {base} bytes of tape labels") } else { String::new() }
            ),
        ))
    }

    /// The record at `off` must start with its sentinel `name`.
    fn sentinel(&self, off: usize, name: &str) -> Result<()> {
        let found = SENTINEL.of(self.bytes, off);
        if found == name.as_bytes() {
            return Ok(());
        }
        Err(self.err(
            off,
            FormatKind::Header,
            format!(
                "expected the {name} sentinel `{name}`, found `{}`",
                show(found)
            ),
        ))
    }

    /// The UHL at `base`: origin, intervals and counts, checked.
    fn uhl(&self, base: usize) -> Result<Uhl> {
        self.sentinel(base, "UHL")?;
        let (lon0, lat0, lat_off) = self.origin(base)?;
        let count = |f: Field, what: &str| parse_count(self.bytes, base, f, what, self.path);
        let lon_int = count(UHL_LON_INTERVAL, "UHL longitude interval (0.1″)")?;
        let lat_int = count(UHL_LAT_INTERVAL, "UHL latitude interval (0.1″)")?;
        let n_lon = count(UHL_N_LON, "UHL number of longitude lines")?;
        let n_lat = count(UHL_N_LAT, "UHL number of latitude points")?;
        if lon_int == 0 || lat_int == 0 {
            return Err(self.err(
                UHL_LON_INTERVAL.start(base),
                FormatKind::BadValue,
                format!("UHL intervals {lon_int} × {lat_int} (0.1″): must be > 0"),
            ));
        }
        if n_lon < MIN_POSTS || n_lat < MIN_POSTS {
            return Err(self.err(
                UHL_N_LON.start(base),
                FormatKind::BadValue,
                format!(
                    "UHL counts {n_lon} longitude lines × {n_lat} latitude points: need at least {MIN_POSTS} × {MIN_POSTS}"
                ),
            ));
        }
        Ok(Uhl {
            lon0,
            lat0,
            lat_off,
            lon_int,
            lat_int,
            n_lon,
            n_lat,
        })
    }

    /// The UHL's south-west origin (lon0, lat0) in signed degrees, and the file offset of
    /// its latitude field.
    fn origin(&self, base: usize) -> Result<(f64, f64, usize)> {
        let angle = |axis: &OriginAxis| {
            let f = axis.field;
            parse_angle(f.of(self.bytes, base), f.start(base), axis.what, self.path)
        };
        let mut lon = angle(&LON)?;
        let mut lat = angle(&LAT)?;
        // Early MIL-D-89020 products swapped the two fields: detect by hemisphere letter.
        if LAT.is_hemisphere(lon.1) && LON.is_hemisphere(lat.1) {
            std::mem::swap(&mut lon, &mut lat);
        }
        let lon0 = self.signed(base, &LON, lon)?;
        let lat0 = self.signed(base, &LAT, lat)?;
        Ok((lon0, lat0, LAT.field.start(base)))
    }

    /// An origin angle `(degrees, hemisphere)` read from `axis`'s field, checked against
    /// the axis (errors name that field), as signed degrees.
    fn signed(&self, base: usize, axis: &OriginAxis, (deg, h): (f64, u8)) -> Result<f64> {
        if !axis.is_hemisphere(h) || deg > axis.max_deg {
            let f = axis.field;
            return Err(self.err(
                f.start(base),
                FormatKind::BadValue,
                format!(
                    "{} `{}`: expected DDDMMSS then {} or {}, at most {}°",
                    axis.what,
                    show(f.of(self.bytes, base)),
                    axis.positive as char,
                    axis.negative as char,
                    axis.max_deg
                ),
            ));
        }
        Ok(if h == axis.negative { -deg } else { deg })
    }

    /// The DSI at `dsi`: ([`Dem::format`], [`Dem::vertical_datum`]).
    fn dsi(&self, dsi: usize) -> Result<(String, String)> {
        self.sentinel(dsi, "DSI")?;
        let level = DSI_LEVEL.of(self.bytes, dsi);
        let format = if LEVELS.contains(&level) {
            String::from_utf8_lossy(level).into_owned()
        } else {
            "DTED".to_string()
        };
        let hd = DSI_HORIZONTAL_DATUM.of(self.bytes, dsi);
        let hd_text = String::from_utf8_lossy(hd);
        let hd_text = hd_text.trim();
        if !(hd_text.is_empty() || hd_text == WGS84) {
            return Err(self.err(
                DSI_HORIZONTAL_DATUM.start(dsi),
                FormatKind::Unsupported,
                format!(
                    "DSI horizontal datum `{}`: only {WGS84} is supported (a datum shift is a position error of up to hundreds of metres)",
                    show(hd)
                ),
            ));
        }
        let vd = DSI_VERTICAL_DATUM.of(self.bytes, dsi);
        let vertical_datum = match String::from_utf8_lossy(vd).trim() {
            "E96" => "EGM96".to_string(),
            "MSL" => "MSL".to_string(),
            "" => "unknown".to_string(),
            other => other.to_string(),
        };
        Ok((format, vertical_datum))
    }

    /// The UHL counts are trusted: the file must hold exactly `n_lon` data records, or
    /// (a partial cell) whole records for at least one but fewer columns. The number of
    /// records.
    fn check_size(&self, base: usize, data: usize, uhl: &Uhl) -> Result<usize> {
        let (n_lon, n_lat) = (uhl.n_lon, uhl.n_lat);
        let len = self.bytes.len();
        let rec_len = uhl.record_len();
        let expected = data + n_lon * rec_len;
        if len == expected {
            return Ok(n_lon);
        }
        if len > data && len < expected && (len - data).is_multiple_of(rec_len) {
            return Ok((len - data) / rec_len);
        }
        let layout = format!(
            "{}{HEADERS_LEN} header bytes + {n_lon} records × ({RECORD_OVERHEAD} + {HEIGHT_BYTES}·{n_lat}) = {expected} bytes (UHL: {n_lon} longitude lines × {n_lat} latitude points)",
            if base > 0 { format!("{base} label bytes + ") } else { String::new() }
        );
        Err(if len < expected {
            let rec = (len - data) / rec_len;
            self.err(
                len,
                FormatKind::Truncated,
                format!(
                    "file is {len} bytes and ends inside data record {rec}; expected {layout}, or whole records for fewer columns (a partial cell)"
                ),
            )
        } else {
            self.err(
                expected,
                FormatKind::WrongSize,
                format!(
                    "file is {len} bytes, {} more than expected: {layout}",
                    len - expected
                ),
            )
        })
    }

    /// The `n_records` data records, from `data` on, transposed to the north-up
    /// row-major grid. A full cell's record k is column k; a partial cell's records
    /// name their columns (longitude counts strictly increasing, below `n_lon`), and
    /// the columns without a record stay void.
    fn records(&self, data: usize, uhl: &Uhl, n_records: usize) -> Result<Vec<f32>> {
        let (n_lon, n_lat) = (uhl.n_lon, uhl.n_lat);
        let rec_len = uhl.record_len();
        let mut heights = vec![f32::NAN; n_lon * n_lat];
        let mut next = 0usize; // the lowest column the next record may hold
        for k in 0..n_records {
            let off = data + k * rec_len;
            let col = self.lon_count(off);
            let ok = if n_records == n_lon {
                col == k
            } else {
                col >= next && col < n_lon
            };
            if !ok {
                let expected = if n_records == n_lon {
                    format!("{k}")
                } else {
                    format!(
                        "a column in {next}..{} (a partial cell of {n_records} of {n_lon} columns, in increasing order)",
                        n_lon - 1
                    )
                };
                return Err(self.err(
                    off + RECORD_LON_COUNT,
                    FormatKind::BadValue,
                    format!("data record {k}: longitude count {col}, expected {expected}"),
                ));
            }
            next = col + 1;
            let body = self.record(k, off, rec_len)?;
            for (j, hl) in body.chunks_exact(HEIGHT_BYTES).enumerate() {
                let row = n_lat - 1 - j;
                heights[row * n_lon + col] = decode_height(hl[0], hl[1]);
            }
        }
        Ok(heights)
    }

    /// The longitude count (the column) of the data record at `off`.
    fn lon_count(&self, off: usize) -> usize {
        let at = off + RECORD_LON_COUNT;
        u16::from_be_bytes([self.bytes[at], self.bytes[at + 1]]) as usize
    }

    /// Data record `col` (its index in the file) at `off`, checked (sentinel, latitude
    /// count, checksum): its heights' bytes, south → north.
    fn record(&self, col: usize, off: usize, rec_len: usize) -> Result<&[u8]> {
        let rec = &self.bytes[off..off + rec_len];
        if rec[0] != RECORD_SENTINEL {
            return Err(self.err(
                off,
                FormatKind::Header,
                format!(
                    "data record of column {col}: expected the sentinel 0x{RECORD_SENTINEL:02X}, found 0x{:02X}",
                    rec[0]
                ),
            ));
        }
        let be16 = |at: usize| u16::from_be_bytes([rec[at], rec[at + 1]]) as usize;
        let lat_count = be16(RECORD_LAT_COUNT);
        if lat_count != 0 {
            return Err(self.err(
                off + RECORD_LAT_COUNT,
                FormatKind::BadValue,
                format!("data record {col}: latitude count {lat_count}, expected 0"),
            ));
        }
        let body = rec_len - CHECKSUM_LEN;
        let computed = rec[..body]
            .iter()
            .fold(0u32, |s, &b| s.wrapping_add(b as u32));
        let stored = u32::from_be_bytes([rec[body], rec[body + 1], rec[body + 2], rec[body + 3]]);
        if computed != stored {
            return Err(self.err(
                off,
                FormatKind::Checksum,
                format!(
                    "data record of column {col} (checksum at byte {}): stored checksum {stored}, computed {computed}",
                    off + body
                ),
            ));
        }
        Ok(&rec[RECORD_HEAD_LEN..body])
    }

    /// The pixel-is-point geographic DEM: spacings from the intervals, `y0` the northern
    /// posts, which must not lie beyond the pole.
    fn georeference(&self, base: usize, uhl: &Uhl, heights: Vec<f32>) -> Result<Dem> {
        let dx = uhl.lon_int as f64 / INTERVAL_UNITS_PER_DEGREE;
        let dy = uhl.lat_int as f64 / INTERVAL_UNITS_PER_DEGREE;
        let (lat0, n_lat) = (uhl.lat0, uhl.n_lat);
        let y0 = lat0 + (n_lat - 1) as f64 * dy;
        if y0 > LAT.max_deg + POLE_SLACK_DEG {
            return Err(self.err(
                uhl.lat_off,
                FormatKind::BadValue,
                format!(
                    "UHL origin latitude {lat0}° + {} × {dy}° puts the northern posts at {y0}°, beyond {}°",
                    n_lat - 1,
                    LAT.max_deg
                ),
            ));
        }
        Dem::new(
            n_lat,
            uhl.n_lon,
            heights,
            Crs::Geographic,
            uhl.lon0,
            y0,
            dx,
            dy,
        )
        .map_err(|e| self.err(base, FormatKind::BadValue, format!("UHL georeference: {e}")))
    }
}

/// Decodes one signed-magnitude height (NaN for the void), with the two's-complement
/// workaround described in the module docs.
#[inline]
fn decode_height(hi: u8, lo: u8) -> f32 {
    let mag = (((hi & 0x7F) as i32) << 8) | lo as i32;
    let v = if hi & 0x80 != 0 { -mag } else { mag };
    if v == VOID {
        f32::NAN
    } else if v < LOWEST_HEIGHT_M {
        i16::from_be_bytes([hi, lo]) as f32
    } else {
        v as f32
    }
}

/// Parses a `DDDMMSSH` angle: (degrees, hemisphere letter).
fn parse_angle(f: &[u8], off: usize, what: &str, path: &Path) -> Result<(f64, u8)> {
    let digits = &f[..7];
    if !digits.iter().all(u8::is_ascii_digit) {
        return Err(Error::format(
            path,
            Location::Byte(off as u64),
            FormatKind::NotNumeric,
            format!(
                "{what} `{}`: expected DDDMMSS digits then a hemisphere letter",
                show(f)
            ),
        ));
    }
    let num = |a: usize, b: usize| -> f64 {
        digits[a..b]
            .iter()
            .fold(0u32, |s, &d| s * 10 + (d - b'0') as u32) as f64
    };
    let (d, m, s) = (num(0, 3), num(3, 5), num(5, 7));
    if m >= SEXAGESIMAL_BASE || s >= SEXAGESIMAL_BASE {
        return Err(Error::format(
            path,
            Location::Byte(off as u64),
            FormatKind::BadValue,
            format!("{what} `{}`: minutes and seconds must be below 60", show(f)),
        ));
    }
    let base = SEXAGESIMAL_BASE;
    Ok((d + m / base + s / (base * base), f[7].to_ascii_uppercase()))
}

/// Parses a fixed-width unsigned decimal field of the record at `rec_off` (blanks around
/// the digits allowed).
fn parse_count(
    bytes: &[u8],
    rec_off: usize,
    field: Field,
    what: &str,
    path: &Path,
) -> Result<usize> {
    let (start, len) = (field.start(rec_off), field.len);
    let f = field.of(bytes, rec_off);
    let text = std::str::from_utf8(f).unwrap_or("").trim();
    if text.is_empty() || !text.bytes().all(|b| b.is_ascii_digit()) {
        return Err(Error::format(
            path,
            Location::Byte(start as u64),
            FormatKind::NotNumeric,
            format!("{what} `{}`: expected {len} decimal digits", show(f)),
        ));
    }
    // At most 4 digits: cannot overflow.
    Ok(text.parse().expect("checked digits"))
}

/// A byte field shown in an error message (non-printable bytes escaped).
fn show(f: &[u8]) -> String {
    f.iter()
        .flat_map(|&b| std::ascii::escape_default(b))
        .map(char::from)
        .collect()
}
