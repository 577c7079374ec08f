//! DTED level 0/1/2 reader (MIL-PRF-89020B; byte layout in `../shared/data/FORMATS.md`).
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
//!   longer → [`FormatKind::WrongSize`]). `n_lon` may differ from `n_lat` (above 50° the
//!   longitude interval grows). Partial cells with missing columns are not supported
//!   (they read as truncated).
//! - One data record per longitude line, west to east: sentinel `0xAA`, block count,
//!   longitude count (must equal the column index), latitude count (must be 0),
//!   `n_lat` big-endian **signed-magnitude** heights south → north, and a 32-bit
//!   checksum (the byte sum of the record before it), which is always verified
//!   ([`FormatKind::Checksum`], naming the column and the record's byte offset).
//! - Void −32767 becomes NaN.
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

/// Length of the UHL record.
const UHL_LEN: usize = 80;
/// Length of the DSI record.
const DSI_LEN: usize = 648;
/// Length of the ACC record.
const ACC_LEN: usize = 2700;
/// Bytes of UHL + DSI + ACC.
const HEADERS_LEN: usize = UHL_LEN + DSI_LEN + ACC_LEN;
/// Sentinel byte of a data record.
const RECORD_SENTINEL: u8 = 0xAA;
/// The void (null) value.
const VOID: i32 = -32767;

/// Reads a DTED file.
pub fn read(path: &Path) -> Result<Dem> {
    let bytes = super::read_bytes(path)?;
    parse(&bytes, path)
}

/// Parses DTED bytes; `path` only names the source in errors.
pub fn parse(bytes: &[u8], path: &Path) -> Result<Dem> {
    let err = |off: usize, kind: FormatKind, detail: String| {
        Error::format(path, Location::Byte(off as u64), kind, detail)
    };

    // Optional 80-byte tape labels.
    let mut base = 0usize;
    while bytes.len() >= base + 80
        && (bytes[base..].starts_with(b"VOL") || bytes[base..].starts_with(b"HDR"))
    {
        base += 80;
    }
    if bytes.len() < base + HEADERS_LEN {
        return Err(err(
            bytes.len(),
            FormatKind::Truncated,
            format!(
                "file is {} bytes, too short for the DTED headers (UHL + DSI + ACC = {HEADERS_LEN} bytes{})",
                bytes.len(),
                if base > 0 { format!(" after {base} bytes of tape labels") } else { String::new() }
            ),
        ));
    }

    // ---- UHL ----
    let uhl = &bytes[base..base + UHL_LEN];
    if &uhl[0..3] != b"UHL" {
        return Err(err(
            base,
            FormatKind::Header,
            format!(
                "expected the UHL sentinel `UHL`, found `{}`",
                show(&uhl[0..3])
            ),
        ));
    }
    // Field helper: 1-based spec positions.
    let field = |rec_off: usize, pos: usize, len: usize| -> (&[u8], usize) {
        let start = rec_off + pos - 1;
        (&bytes[start..start + len], start)
    };
    let (lon_f, lon_off) = field(base, 5, 8);
    let (lat_f, lat_off) = field(base, 13, 8);
    let mut lon = parse_angle(lon_f, lon_off, "UHL origin longitude", path)?;
    let mut lat = parse_angle(lat_f, lat_off, "UHL origin latitude", path)?;
    // Early MIL-D-89020 products swapped the two fields: detect by hemisphere letter.
    if matches!(lon.1, b'N' | b'S') && matches!(lat.1, b'E' | b'W') {
        std::mem::swap(&mut lon, &mut lat);
    }
    let (lon_deg, lon_h) = lon;
    let (lat_deg, lat_h) = lat;
    if !matches!(lon_h, b'E' | b'W') || lon_deg > 180.0 {
        return Err(err(
            lon_off,
            FormatKind::BadValue,
            format!(
                "UHL origin longitude `{}`: expected DDDMMSS then E or W, at most 180°",
                show(lon_f)
            ),
        ));
    }
    if !matches!(lat_h, b'N' | b'S') || lat_deg > 90.0 {
        return Err(err(
            lat_off,
            FormatKind::BadValue,
            format!(
                "UHL origin latitude `{}`: expected DDDMMSS then N or S, at most 90°",
                show(lat_f)
            ),
        ));
    }
    let lon0 = if lon_h == b'W' { -lon_deg } else { lon_deg };
    let lat0 = if lat_h == b'S' { -lat_deg } else { lat_deg };

    let lon_int = parse_count(bytes, base, 21, 4, "UHL longitude interval (0.1″)", path)?;
    let lat_int = parse_count(bytes, base, 25, 4, "UHL latitude interval (0.1″)", path)?;
    let n_lon = parse_count(bytes, base, 48, 4, "UHL number of longitude lines", path)?;
    let n_lat = parse_count(bytes, base, 52, 4, "UHL number of latitude points", path)?;
    if lon_int == 0 || lat_int == 0 {
        return Err(err(
            base + 20,
            FormatKind::BadValue,
            format!("UHL intervals {lon_int} × {lat_int} (0.1″): must be > 0"),
        ));
    }
    if n_lon < 2 || n_lat < 2 {
        return Err(err(
            base + 47,
            FormatKind::BadValue,
            format!(
                "UHL counts {n_lon} longitude lines × {n_lat} latitude points: need at least 2 × 2"
            ),
        ));
    }

    // ---- DSI ----
    let dsi = base + UHL_LEN;
    if &bytes[dsi..dsi + 3] != b"DSI" {
        return Err(err(
            dsi,
            FormatKind::Header,
            format!(
                "expected the DSI sentinel `DSI`, found `{}`",
                show(&bytes[dsi..dsi + 3])
            ),
        ));
    }
    let (level, _) = field(dsi, 60, 5);
    let format = match level {
        b"DTED0" | b"DTED1" | b"DTED2" => String::from_utf8_lossy(level).into_owned(),
        _ => "DTED".to_string(),
    };
    let (vd, _) = field(dsi, 142, 3);
    let vertical_datum = match String::from_utf8_lossy(vd).trim() {
        "E96" => "EGM96".to_string(),
        "MSL" => "MSL".to_string(),
        "" => "unknown".to_string(),
        other => other.to_string(),
    };

    // ---- ACC ----
    let acc = dsi + DSI_LEN;
    if &bytes[acc..acc + 3] != b"ACC" {
        return Err(err(
            acc,
            FormatKind::Header,
            format!(
                "expected the ACC sentinel `ACC`, found `{}`",
                show(&bytes[acc..acc + 3])
            ),
        ));
    }

    // ---- size ----
    let data = acc + ACC_LEN;
    let rec_len = 12 + 2 * n_lat;
    let expected = data + n_lon * rec_len;
    if bytes.len() != expected {
        let layout = format!(
            "{}{HEADERS_LEN} header bytes + {n_lon} records × (12 + 2·{n_lat}) = {expected} bytes (UHL: {n_lon} longitude lines × {n_lat} latitude points)",
            if base > 0 { format!("{base} label bytes + ") } else { String::new() }
        );
        return Err(if bytes.len() < expected {
            let rec = (bytes.len() - data) / rec_len;
            err(
                bytes.len(),
                FormatKind::Truncated,
                format!(
                    "file is {} bytes and ends inside the data record of column {rec}; expected {layout}",
                    bytes.len()
                ),
            )
        } else {
            err(
                expected,
                FormatKind::WrongSize,
                format!(
                    "file is {} bytes, {} more than expected: {layout}",
                    bytes.len(),
                    bytes.len() - expected
                ),
            )
        });
    }

    // ---- data records ----
    let mut heights = vec![f32::NAN; n_lon * n_lat];
    for col in 0..n_lon {
        let off = data + col * rec_len;
        let rec = &bytes[off..off + rec_len];
        if rec[0] != RECORD_SENTINEL {
            return Err(err(
                off,
                FormatKind::Header,
                format!(
                    "data record of column {col}: expected the sentinel 0xAA, found 0x{:02X}",
                    rec[0]
                ),
            ));
        }
        let lon_count = u16::from_be_bytes([rec[4], rec[5]]) as usize;
        let lat_count = u16::from_be_bytes([rec[6], rec[7]]) as usize;
        if lon_count != col || lat_count != 0 {
            return Err(err(
                off + 4,
                FormatKind::BadValue,
                format!(
                    "data record of column {col}: longitude count {lon_count} and latitude count {lat_count}, expected {col} and 0 (files with missing columns are not supported)"
                ),
            ));
        }
        let body = 8 + 2 * n_lat;
        let computed = rec[..body]
            .iter()
            .fold(0u32, |s, &b| s.wrapping_add(b as u32));
        let stored = u32::from_be_bytes([rec[body], rec[body + 1], rec[body + 2], rec[body + 3]]);
        if computed != stored {
            return Err(err(
                off,
                FormatKind::Checksum,
                format!(
                    "data record of column {col} (checksum at byte {}): stored checksum {stored}, computed {computed}",
                    off + body
                ),
            ));
        }
        for j in 0..n_lat {
            let hi = rec[8 + 2 * j];
            let lo = rec[9 + 2 * j];
            let h = decode_height(hi, lo);
            let row = n_lat - 1 - j;
            heights[row * n_lon + col] = h;
        }
    }

    let dx = lon_int as f64 / 36000.0;
    let dy = lat_int as f64 / 36000.0;
    let y0 = lat0 + (n_lat - 1) as f64 * dy;
    if y0 > 90.0 + 1e-9 {
        return Err(err(
            lat_off,
            FormatKind::BadValue,
            format!(
                "UHL origin latitude {lat0}° + {} × {dy}° puts the northern posts at {y0}°, beyond 90°",
                n_lat - 1
            ),
        ));
    }
    let mut dem = Dem::new(n_lat, n_lon, heights, Crs::Geographic, lon0, y0, dx, dy)
        .map_err(|e| err(base, FormatKind::BadValue, format!("UHL georeference: {e}")))?;
    dem.format = format;
    dem.vertical_datum = vertical_datum;
    Ok(dem)
}

/// Decodes one signed-magnitude height (NaN for the void), with the two's-complement
/// workaround described in the module docs.
#[inline]
fn decode_height(hi: u8, lo: u8) -> f32 {
    let mag = (((hi & 0x7F) as i32) << 8) | lo as i32;
    let v = if hi & 0x80 != 0 { -mag } else { mag };
    if v == VOID {
        f32::NAN
    } else if v < -16000 {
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
    if m >= 60.0 || s >= 60.0 {
        return Err(Error::format(
            path,
            Location::Byte(off as u64),
            FormatKind::BadValue,
            format!("{what} `{}`: minutes and seconds must be below 60", show(f)),
        ));
    }
    Ok((d + m / 60.0 + s / 3600.0, f[7].to_ascii_uppercase()))
}

/// Parses a fixed-width unsigned decimal field (1-based spec position; blanks around the
/// digits allowed).
fn parse_count(
    bytes: &[u8],
    rec_off: usize,
    pos: usize,
    len: usize,
    what: &str,
    path: &Path,
) -> Result<usize> {
    let start = rec_off + pos - 1;
    let f = &bytes[start..start + len];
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
