//! Esri ASCII grid (`.asc`) reader and writer.
//!
//! # Reading
//!
//! A header of `key value` lines, keys case-insensitive and in any order:
//! `ncols`, `nrows`, `xllcorner` | `xllcenter`, `yllcorner` | `yllcenter`, `cellsize`
//! (or both `dx` and `dy`), and optionally `NODATA_value`. Then `nrows × ncols`
//! numbers, separated by any whitespace (line breaks anywhere), the northern row first.
//! Values equal to `NODATA_value` become NaN (`NODATA_value nan` makes `nan` tokens
//! voids; otherwise NaN and infinite values are errors).
//!
//! Registration: `xllcorner`/`yllcorner` is the lower-left corner of the lower-left
//! *cell*, whose centre is half a cell further in; `xllcenter`/`yllcenter` is that
//! centre. Values are converted to posts at the cell centres:
//! `x0 = xll_centre`, `y0 = yll_centre + (nrows − 1)·dy`.
//!
//! The CRS is not stored in the grid. A sibling `.prj` (same stem) is looked at only to
//! recognise a geographic WGS84 one (`GEOGCS[…WGS…]` without `PROJCS`, as [`write()`]
//! produces for geographic DEMs): then the DEM is [`Crs::Geographic`] in degrees.
//! Otherwise it is `Crs::Projected { epsg: None, description: PROJECTED_DESCRIPTION }`
//! (`"Esri ASCII grid (CRS not stored; a .prj beside it is not read)"`; with
//! [`UNRECOGNISED_PRJ_DESCRIPTION`] when a `.prj` exists but is not a WGS84 `GEOGCS`),
//! in the file's own map units.
//!
//! Errors name the file and the 1-based line: a missing key ([`FormatKind::Missing`]),
//! a non-numeric token ([`FormatKind::NotNumeric`]), too few values
//! ([`FormatKind::Truncated`]), too many values or NaN/infinite values
//! ([`FormatKind::BadValue`]), a file that does not start with a header key
//! ([`FormatKind::Header`]).
//!
//! # Writing
//!
//! [`write()`] uses the `xllcorner`/`yllcorner` form (post − ½ spacing), `cellsize` when
//! `dx == dy` and `dx`/`dy` lines otherwise, and `NODATA_value -9999` (voids written as
//! `-9999`; if a real height is exactly −9999, the first of −99999, −999999, … that no
//! height equals is used instead). Heights are written with Rust's shortest
//! round-trip formatting of `f32`, so they read back bit-for-bit; the georeference
//! reads back to within an ulp or two of the f64 arithmetic (corner ↔ centre).
//! One line per row. The file is written atomically ([`super::write_atomic`]).
//!
//! Geographic DEMs are written too, with coordinates and spacings in **degrees**; a
//! `.prj` with the WGS84 `GEOGCS` is written beside the grid so that [`read()`] gets
//! them back as geographic. Projected DEMs get no `.prj` (the CRS is not known well
//! enough to write one); an existing `.prj` beside the target is left alone.
use crate::error::{Error, FormatKind, Location, Result};
use crate::terrain::{Crs, Dem};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The CRS description of an `.asc` grid without a recognised `.prj`.
pub const PROJECTED_DESCRIPTION: &str =
    "Esri ASCII grid (CRS not stored; a .prj beside it is not read)";

/// The CRS description of an `.asc` grid whose `.prj` is not a WGS84 `GEOGCS`.
pub const UNRECOGNISED_PRJ_DESCRIPTION: &str =
    "Esri ASCII grid (CRS not stored; the .prj beside it is not interpreted, only a WGS84 GEOGCS is)";

/// The `.prj` written beside geographic grids (Esri WKT of WGS84).
pub const WGS84_PRJ: &str = "GEOGCS[\"GCS_WGS_1984\",DATUM[\"D_WGS_1984\",SPHEROID[\"WGS_1984\",6378137.0,298.257223563]],PRIMEM[\"Greenwich\",0.0],UNIT[\"Degree\",0.0174532925199433]]";

/// Reads an Esri ASCII grid (and recognises a geographic WGS84 `.prj` beside it).
pub fn read(path: &Path) -> Result<Dem> {
    let bytes = super::read_bytes(path)?;
    let crs = sibling_prj_crs(path);
    parse(&bytes, path, crs)
}

/// Parses Esri ASCII grid bytes with the given CRS; `path` only names the source.
pub fn parse(bytes: &[u8], path: &Path, crs: Crs) -> Result<Dem> {
    let at = |line: usize, kind: FormatKind, detail: String| {
        Error::format(path, Location::Line(line), kind, detail)
    };

    // Tokens with their 1-based line numbers, lazily (a UTF-8 byte-order mark is skipped).
    let mut tokens = Tokens::new(bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes));

    // ---- header ----
    let mut h = Header::default();
    let mut header_lines = 0usize;
    let first_data = loop {
        let Some((line, tok)) = tokens.next() else {
            break None;
        };
        // A header line starts with a key: letters (and `_`), not a number.
        let is_key = tok.first().is_some_and(u8::is_ascii_alphabetic)
            && std::str::from_utf8(tok).map_or(true, |t| t.parse::<f64>().is_err());
        if !is_key {
            break Some((line, tok));
        }
        let key = String::from_utf8_lossy(tok).to_ascii_lowercase();
        let slot = match key.as_str() {
            "ncols" => &mut h.ncols,
            "nrows" => &mut h.nrows,
            "xllcorner" => &mut h.xllcorner,
            "xllcenter" | "xllcentre" => &mut h.xllcenter,
            "yllcorner" => &mut h.yllcorner,
            "yllcenter" | "yllcentre" => &mut h.yllcenter,
            "cellsize" => &mut h.cellsize,
            "dx" => &mut h.dx,
            "dy" => &mut h.dy,
            "nodata_value" => &mut h.nodata,
            _ => {
                return Err(at(
                    line,
                    FormatKind::Header,
                    format!(
                        "unknown header key `{}`: expected ncols, nrows, xllcorner|xllcenter, yllcorner|yllcenter, cellsize (or dx, dy), NODATA_value",
                        show(tok)
                    ),
                ))
            }
        };
        if slot.is_some() {
            return Err(at(
                line,
                FormatKind::Header,
                format!("header key `{key}` given twice"),
            ));
        }
        let Some((vline, vtok)) = tokens.next() else {
            return Err(at(
                line,
                FormatKind::Missing,
                format!("header key `{key}` has no value"),
            ));
        };
        if vline != line {
            return Err(at(
                line,
                FormatKind::Missing,
                format!("header key `{key}` has no value on its line"),
            ));
        }
        let v = std::str::from_utf8(vtok)
            .ok()
            .and_then(|t| t.parse::<f64>().ok())
            .ok_or_else(|| {
                at(
                    line,
                    FormatKind::NotNumeric,
                    format!("header `{key}`: `{}` is not a number", show(vtok)),
                )
            })?;
        // `NODATA_value nan` (written by some tools) is allowed: NaN tokens are voids.
        let nan_nodata = key == "nodata_value" && v.is_nan();
        if !(v.is_finite() || nan_nodata) {
            return Err(at(
                line,
                FormatKind::BadValue,
                format!("header `{key}` = {v}: must be finite"),
            ));
        }
        *slot = Some((line, v));
        header_lines = line;
        if tokens.peek_line() == Some(line) {
            let (_, extra) = tokens.next().expect("peeked");
            return Err(at(
                line,
                FormatKind::Header,
                format!(
                    "header line `{key}` has an extra token `{}`: expected `key value`",
                    show(extra)
                ),
            ));
        }
    };
    if header_lines == 0 {
        let line = first_data.as_ref().map_or(1, |(l, _)| *l);
        return Err(at(
            line,
            FormatKind::Header,
            "not an Esri ASCII grid: the file does not start with a header key (ncols, nrows, xllcorner, …)".into(),
        ));
    }
    let after = header_lines + 1;
    let need = |v: Option<(usize, f64)>, key: &str| {
        v.ok_or_else(|| {
            at(
                after,
                FormatKind::Missing,
                format!("header key `{key}` is missing (the header ends before this line)"),
            )
        })
    };
    let count = |v: (usize, f64), key: &str| -> Result<usize> {
        let (line, x) = v;
        if x.fract() != 0.0 || !(2.0..=1e9).contains(&x) {
            return Err(at(
                line,
                FormatKind::BadValue,
                format!("`{key}` = {x}: must be an integer ≥ 2"),
            ));
        }
        Ok(x as usize)
    };
    let ncols = count(need(h.ncols, "ncols")?, "ncols")?;
    let nrows = count(need(h.nrows, "nrows")?, "nrows")?;
    let (dx, dy) = match (h.cellsize, h.dx, h.dy) {
        (Some(c), None, None) => (c, c),
        (None, Some(x), Some(y)) => (x, y),
        (None, None, None) => return Err(need(None, "cellsize").unwrap_err()),
        (None, Some(_), None) => return Err(need(None, "dy").unwrap_err()),
        (None, None, Some(_)) => return Err(need(None, "dx").unwrap_err()),
        (Some((line, _)), _, _) => {
            return Err(at(
                line,
                FormatKind::Header,
                "both `cellsize` and `dx`/`dy` given: use one".into(),
            ))
        }
    };
    for ((line, v), key) in [(dx, "cell width"), (dy, "cell height")] {
        if v <= 0.0 {
            return Err(at(
                line,
                FormatKind::BadValue,
                format!("{key} {v}: must be > 0"),
            ));
        }
    }
    let (dx, dy) = (dx.1, dy.1);
    let centre = |corner: Option<(usize, f64)>,
                  center: Option<(usize, f64)>,
                  axis: &str,
                  d: f64| match (corner, center) {
        (Some((_, c)), None) => Ok(c + 0.5 * d),
        (None, Some((_, c))) => Ok(c),
        (None, None) => {
            Err(need(None, &format!("{axis}llcorner` or `{axis}llcenter")).unwrap_err())
        }
        (Some(_), Some((line, _))) => Err(at(
            line,
            FormatKind::Header,
            format!("both `{axis}llcorner` and `{axis}llcenter` given: use one"),
        )),
    };
    let x0 = centre(h.xllcorner, h.xllcenter, "x", dx)?;
    let yll = centre(h.yllcorner, h.yllcenter, "y", dy)?;
    let y0 = yll + (nrows - 1) as f64 * dy;
    let nodata = h.nodata.map(|(_, v)| v as f32);

    // ---- values ----
    let n = nrows
        .checked_mul(ncols)
        .filter(|&n| n <= 1 << 31)
        .ok_or_else(|| {
            at(
                after,
                FormatKind::BadValue,
                format!("{nrows} × {ncols} values is too many"),
            )
        })?;
    // Every value takes at least 2 bytes (digit + separator): don't trust the header
    // for the allocation.
    let mut heights: Vec<f32> = Vec::with_capacity(n.min(bytes.len() / 2 + 1));
    let mut last_line = after;
    let mut next = first_data;
    while let Some((line, tok)) = next {
        last_line = line;
        if heights.len() == n {
            return Err(at(
                line,
                FormatKind::BadValue,
                format!(
                    "more values than nrows × ncols = {nrows} × {ncols} = {n}: `{}` is extra",
                    show(tok)
                ),
            ));
        }
        let v = std::str::from_utf8(tok)
            .ok()
            .and_then(|t| t.parse::<f32>().ok())
            .ok_or_else(|| {
                at(
                    line,
                    FormatKind::NotNumeric,
                    format!(
                        "value {} (row {}, column {}): `{}` is not a number",
                        heights.len() + 1,
                        heights.len() / ncols,
                        heights.len() % ncols,
                        show(tok)
                    ),
                )
            })?;
        if nodata.is_some_and(|nd| nd == v || (nd.is_nan() && v.is_nan())) {
            heights.push(f32::NAN);
        } else if !v.is_finite() {
            return Err(at(
                line,
                FormatKind::BadValue,
                format!(
                    "value `{}` is not finite (or out of f32 range); voids must use NODATA_value",
                    show(tok)
                ),
            ));
        } else {
            heights.push(v);
        }
        next = tokens.next();
    }
    if heights.len() < n {
        return Err(at(
            last_line,
            FormatKind::Truncated,
            format!(
                "the file ends after {} values; nrows × ncols = {nrows} × {ncols} = {n} expected",
                heights.len()
            ),
        ));
    }

    let mut dem = Dem::new(nrows, ncols, heights, crs, x0, y0, dx, dy)
        .map_err(|e| at(1, FormatKind::BadValue, format!("georeference: {e}")))?;
    dem.format = "Esri ASCII grid".into();
    Ok(dem)
}

/// Writes an Esri ASCII grid (see the module docs), plus a WGS84 `.prj` for geographic
/// DEMs.
pub fn write(dem: &Dem, path: &Path) -> Result<()> {
    let (x0, y0, dx, dy) = dem.native_geometry();
    let (rows, cols) = (dem.rows(), dem.cols());
    let heights = dem.heights();
    let nodata = [-9999.0f32, -99999.0, -999999.0, -9999999.0, f32::MIN]
        .into_iter()
        .find(|nd| !heights.contains(nd))
        .ok_or_else(|| {
            Error::invalid(
                "DEM heights",
                format!(
                    "{}: every candidate NODATA_value occurs as a height",
                    path.display()
                ),
            )
        })?;
    let xll = x0 - 0.5 * dx;
    let yll = y0 - (rows - 1) as f64 * dy - 0.5 * dy;
    let mut s = String::with_capacity(heights.len() * 8 + 200);
    let _ = writeln!(s, "ncols {cols}");
    let _ = writeln!(s, "nrows {rows}");
    let _ = writeln!(s, "xllcorner {xll}");
    let _ = writeln!(s, "yllcorner {yll}");
    if dx == dy {
        let _ = writeln!(s, "cellsize {dx}");
    } else {
        let _ = writeln!(s, "dx {dx}");
        let _ = writeln!(s, "dy {dy}");
    }
    let _ = writeln!(s, "NODATA_value {nodata}");
    for row in heights.chunks_exact(cols) {
        for (i, &h) in row.iter().enumerate() {
            if i > 0 {
                s.push(' ');
            }
            let v = if h.is_nan() { nodata } else { h };
            let _ = write!(s, "{v}");
        }
        s.push('\n');
    }
    super::write_atomic(path, s.as_bytes())?;
    if dem.is_geographic() {
        super::write_atomic(&prj_path(path), WGS84_PRJ.as_bytes())?;
    }
    Ok(())
}

/// The `.prj` beside `path` (same stem).
fn prj_path(path: &Path) -> PathBuf {
    path.with_extension("prj")
}

/// The CRS implied by a sibling `.prj`: geographic for a WGS84 `GEOGCS` without
/// `PROJCS`, the default projected description otherwise (or when absent/unreadable).
fn sibling_prj_crs(path: &Path) -> Crs {
    let default = Crs::Projected {
        epsg: None,
        description: PROJECTED_DESCRIPTION.into(),
    };
    let candidates = [path.with_extension("prj"), path.with_extension("PRJ")];
    let Some(text) = candidates
        .iter()
        .find_map(|p| std::fs::read(p).ok())
        .map(|b| String::from_utf8_lossy(&b).to_ascii_uppercase())
    else {
        return default;
    };
    let t = text.trim_start();
    if t.starts_with("GEOGCS[") && !t.contains("PROJCS") && t.contains("WGS") {
        Crs::Geographic
    } else {
        Crs::Projected {
            epsg: None,
            description: UNRECOGNISED_PRJ_DESCRIPTION.into(),
        }
    }
}

#[derive(Default)]
struct Header {
    ncols: Option<(usize, f64)>,
    nrows: Option<(usize, f64)>,
    xllcorner: Option<(usize, f64)>,
    xllcenter: Option<(usize, f64)>,
    yllcorner: Option<(usize, f64)>,
    yllcenter: Option<(usize, f64)>,
    cellsize: Option<(usize, f64)>,
    dx: Option<(usize, f64)>,
    dy: Option<(usize, f64)>,
    nodata: Option<(usize, f64)>,
}

/// Whitespace-separated tokens with 1-based line numbers.
struct Tokens<'a> {
    bytes: &'a [u8],
    pos: usize,
    line: usize,
}

impl<'a> Tokens<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Tokens {
            bytes,
            pos: 0,
            line: 1,
        }
    }
    fn skip_space(&mut self) {
        while let Some(&b) = self.bytes.get(self.pos) {
            if b == b'\n' {
                self.line += 1;
            } else if !b.is_ascii_whitespace() {
                break;
            }
            self.pos += 1;
        }
    }
    /// The line of the next token, if any.
    fn peek_line(&mut self) -> Option<usize> {
        self.skip_space();
        (self.pos < self.bytes.len()).then_some(self.line)
    }
    fn next(&mut self) -> Option<(usize, &'a [u8])> {
        self.skip_space();
        let start = self.pos;
        while self.pos < self.bytes.len() && !self.bytes[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        (self.pos > start).then(|| (self.line, &self.bytes[start..self.pos]))
    }
}

/// A token shown in an error message: escaped, at most 40 characters.
fn show(tok: &[u8]) -> String {
    let s: String = tok
        .iter()
        .take(40)
        .flat_map(|&b| std::ascii::escape_default(b))
        .map(char::from)
        .collect();
    if tok.len() > 40 {
        format!("{s}…")
    } else {
        s
    }
}
