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
//! One line per row. The file is written atomically ([`crate::fsio::write_atomic`]).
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
    let bytes = crate::fsio::read_bytes(path)?;
    let crs = sibling_prj_crs(path);
    parse(&bytes, path, crs)
}

/// The UTF-8 byte-order mark some editors put first; skipped.
const UTF8_BOM: &[u8] = b"\xEF\xBB\xBF";
/// Valid `ncols`/`nrows`: whole numbers, at least 2 (a grid needs two posts along an
/// axis to have a spacing), at most 10⁹ (so that the value converts to `usize` and the
/// product is checked against [`MAX_VALUES`] without overflow).
const COUNT_RANGE: std::ops::RangeInclusive<f64> = 2.0..=1e9;
/// The most values `nrows × ncols` may announce (2³¹, 8 GiB of f32 heights): a bigger
/// header is refused before anything is allocated.
const MAX_VALUES: usize = 1 << 31;
/// Every value takes at least this many bytes (a digit and a separator), which bounds
/// the allocation by the file's size whatever the header says.
const MIN_VALUE_BYTES: usize = 2;

/// Parses Esri ASCII grid bytes with the given CRS; `path` only names the source.
pub fn parse(bytes: &[u8], path: &Path, crs: Crs) -> Result<Dem> {
    let parser = AscParser { path };
    // Tokens with their 1-based line numbers, lazily (a UTF-8 byte-order mark is skipped).
    let mut tokens = Tokens::new(bytes.strip_prefix(UTF8_BOM).unwrap_or(bytes));
    let (header, first_data) = parser.header(&mut tokens)?;
    let g = parser.geometry(&header)?;
    let heights = parser.values(&mut tokens, first_data, &g, bytes.len())?;
    let mut dem =
        Dem::new(g.nrows, g.ncols, heights, crs, g.x0, g.y0, g.dx, g.dy).map_err(|e| {
            parser.at(
                1,
                FormatKind::BadValue,
                format!("georeference (cellsize or dx/dy, xll/yll): {e}"),
            )
        })?;
    dem.format = "Esri ASCII grid".into();
    Ok(dem)
}

/// A token and its 1-based line.
type Token<'a> = (usize, &'a [u8]);

/// The header keys as read: each with its line and value.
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
    /// The line of the last header key (0 before any).
    last_line: usize,
}

impl Header {
    /// Where the value of a (lower-case) key goes; None for an unknown key.
    fn slot(&mut self, key: &str) -> Option<&mut Option<(usize, f64)>> {
        Some(match key {
            "ncols" => &mut self.ncols,
            "nrows" => &mut self.nrows,
            "xllcorner" => &mut self.xllcorner,
            "xllcenter" | "xllcentre" => &mut self.xllcenter,
            "yllcorner" => &mut self.yllcorner,
            "yllcenter" | "yllcentre" => &mut self.yllcenter,
            "cellsize" => &mut self.cellsize,
            "dx" => &mut self.dx,
            "dy" => &mut self.dy,
            "nodata_value" => &mut self.nodata,
            _ => return None,
        })
    }
}

/// The grid the header describes: counts, post centres and spacings, nodata.
struct Geometry {
    nrows: usize,
    ncols: usize,
    /// The north-west post's centre.
    x0: f64,
    y0: f64,
    dx: f64,
    dy: f64,
    nodata: Option<f32>,
    /// The line after the header (named by errors about what the header lacks).
    after: usize,
}

/// Whether a token starts a header line: a key (letters and `_`), not a number.
fn is_key(tok: &[u8]) -> bool {
    tok.first().is_some_and(u8::is_ascii_alphabetic)
        && std::str::from_utf8(tok).map_or(true, |t| t.parse::<f64>().is_err())
}

/// The parser of one Esri ASCII grid: header, geometry and values, its errors naming
/// the file and the line.
struct AscParser<'a> {
    path: &'a Path,
}

impl AscParser<'_> {
    fn at(&self, line: usize, kind: FormatKind, detail: String) -> Error {
        Error::format(self.path, Location::Line(line), kind, detail)
    }

    /// The header lines, up to the first token that is not a key (returned: the first
    /// value, if any).
    fn header<'a>(&self, tokens: &mut Tokens<'a>) -> Result<(Header, Option<Token<'a>>)> {
        let mut h = Header::default();
        let first_data = loop {
            let Some((line, tok)) = tokens.next() else {
                break None;
            };
            if !is_key(tok) {
                break Some((line, tok));
            }
            self.header_line(&mut h, tokens, line, tok)?;
        };
        if h.last_line == 0 {
            let line = first_data.as_ref().map_or(1, |(l, _)| *l);
            return Err(self.at(
                line,
                FormatKind::Header,
                "not an Esri ASCII grid: the file does not start with a header key (ncols, nrows, xllcorner, …)".into(),
            ));
        }
        Ok((h, first_data))
    }

    /// One `key value` line whose key `tok` is on `line`, stored into `h`.
    fn header_line(
        &self,
        h: &mut Header,
        tokens: &mut Tokens,
        line: usize,
        tok: &[u8],
    ) -> Result<()> {
        let key = String::from_utf8_lossy(tok).to_ascii_lowercase();
        let Some(slot) = h.slot(&key) else {
            return Err(self.at(
                line,
                FormatKind::Header,
                format!(
                    "unknown header key `{}`: expected ncols, nrows, xllcorner|xllcenter, yllcorner|yllcenter, cellsize (or dx, dy), NODATA_value",
                    show(tok)
                ),
            ));
        };
        if slot.is_some() {
            return Err(self.at(
                line,
                FormatKind::Header,
                format!("header key `{key}` given twice"),
            ));
        }
        *slot = Some((line, self.header_value(tokens, line, &key)?));
        h.last_line = line;
        if tokens.peek_line() == Some(line) {
            let (_, extra) = tokens.next().expect("peeked");
            return Err(self.at(
                line,
                FormatKind::Header,
                format!(
                    "header line `{key}` has an extra token `{}`: expected `key value`",
                    show(extra)
                ),
            ));
        }
        Ok(())
    }

    /// The value of header `key` (on `line`): a number on the same line, finite (or NaN
    /// for `NODATA_value`).
    fn header_value(&self, tokens: &mut Tokens, line: usize, key: &str) -> Result<f64> {
        let Some((vline, vtok)) = tokens.next() else {
            return Err(self.at(
                line,
                FormatKind::Missing,
                format!("header key `{key}` has no value"),
            ));
        };
        if vline != line {
            return Err(self.at(
                line,
                FormatKind::Missing,
                format!("header key `{key}` has no value on its line"),
            ));
        }
        let v = std::str::from_utf8(vtok)
            .ok()
            .and_then(|t| t.parse::<f64>().ok())
            .ok_or_else(|| {
                self.at(
                    line,
                    FormatKind::NotNumeric,
                    format!("header `{key}`: `{}` is not a number", show(vtok)),
                )
            })?;
        // `NODATA_value nan` (written by some tools) is allowed: NaN tokens are voids.
        let nan_nodata = key == "nodata_value" && v.is_nan();
        if !(v.is_finite() || nan_nodata) {
            return Err(self.at(
                line,
                FormatKind::BadValue,
                format!("header `{key}` = {v}: must be finite"),
            ));
        }
        Ok(v)
    }

    /// The error for a header key that is missing.
    fn missing(&self, after: usize, key: &str) -> Error {
        self.at(
            after,
            FormatKind::Missing,
            format!("header key `{key}` is missing (the header ends before this line)"),
        )
    }

    /// The grid from the header keys: each quantity given exactly one way, in range.
    fn geometry(&self, h: &Header) -> Result<Geometry> {
        let after = h.last_line + 1;
        let ncols = self.count(
            h.ncols.ok_or_else(|| self.missing(after, "ncols"))?,
            "ncols",
        )?;
        let nrows = self.count(
            h.nrows.ok_or_else(|| self.missing(after, "nrows"))?,
            "nrows",
        )?;
        let (dx, dy) = self.cell_size(h, after)?;
        let x0 = self.centre(h.xllcorner, h.xllcenter, "x", dx, after)?;
        let yll = self.centre(h.yllcorner, h.yllcenter, "y", dy, after)?;
        Ok(Geometry {
            nrows,
            ncols,
            x0,
            y0: yll + (nrows - 1) as f64 * dy,
            dx,
            dy,
            nodata: h.nodata.map(|(_, v)| v as f32),
            after,
        })
    }

    /// `ncols` or `nrows` (its line and value), checked against [`COUNT_RANGE`].
    fn count(&self, (line, x): (usize, f64), key: &str) -> Result<usize> {
        if x.fract() != 0.0 || !COUNT_RANGE.contains(&x) {
            return Err(self.at(
                line,
                FormatKind::BadValue,
                format!(
                    "`{key}` = {x}: must be an integer ≥ {}",
                    COUNT_RANGE.start()
                ),
            ));
        }
        Ok(x as usize)
    }

    /// (dx, dy) from `cellsize` or from both `dx` and `dy`, each > 0.
    fn cell_size(&self, h: &Header, after: usize) -> Result<(f64, f64)> {
        let (dx, dy) = match (h.cellsize, h.dx, h.dy) {
            (Some(c), None, None) => (c, c),
            (None, Some(x), Some(y)) => (x, y),
            (None, None, None) => return Err(self.missing(after, "cellsize")),
            (None, Some(_), None) => return Err(self.missing(after, "dy")),
            (None, None, Some(_)) => return Err(self.missing(after, "dx")),
            (Some((line, _)), _, _) => {
                return Err(self.at(
                    line,
                    FormatKind::Header,
                    "both `cellsize` and `dx`/`dy` given: use one".into(),
                ))
            }
        };
        for ((line, v), key) in [(dx, "cell width"), (dy, "cell height")] {
            if v <= 0.0 {
                return Err(self.at(
                    line,
                    FormatKind::BadValue,
                    format!("{key} {v}: must be > 0"),
                ));
            }
        }
        Ok((dx.1, dy.1))
    }

    /// The lower-left cell's centre along `axis` (`x` or `y`), from exactly one of
    /// `{axis}llcorner` (+ ½ cell `d`) and `{axis}llcenter`.
    fn centre(
        &self,
        corner: Option<(usize, f64)>,
        center: Option<(usize, f64)>,
        axis: &str,
        d: f64,
        after: usize,
    ) -> Result<f64> {
        match (corner, center) {
            (Some((_, c)), None) => Ok(c + 0.5 * d),
            (None, Some((_, c))) => Ok(c),
            (None, None) => {
                Err(self.missing(after, &format!("{axis}llcorner` or `{axis}llcenter")))
            }
            (Some(_), Some((line, _))) => Err(self.at(
                line,
                FormatKind::Header,
                format!("both `{axis}llcorner` and `{axis}llcenter` given: use one"),
            )),
        }
    }

    /// The `nrows × ncols` values, `first` and then the rest of `tokens`, northern row
    /// first; nodata values become NaN. `file_len` bounds the allocation.
    fn values(
        &self,
        tokens: &mut Tokens,
        first: Option<Token>,
        g: &Geometry,
        file_len: usize,
    ) -> Result<Vec<f32>> {
        let (nrows, ncols) = (g.nrows, g.ncols);
        let n = nrows
            .checked_mul(ncols)
            .filter(|&n| n <= MAX_VALUES)
            .ok_or_else(|| {
                self.at(
                    g.after,
                    FormatKind::BadValue,
                    format!("{nrows} × {ncols} values is too many"),
                )
            })?;
        // Don't trust the header for the allocation.
        let mut heights: Vec<f32> = Vec::with_capacity(n.min(file_len / MIN_VALUE_BYTES + 1));
        let mut last_line = g.after;
        let mut next = first;
        while let Some((line, tok)) = next {
            last_line = line;
            if heights.len() == n {
                return Err(self.at(
                    line,
                    FormatKind::BadValue,
                    format!(
                        "more values than nrows × ncols = {nrows} × {ncols} = {n}: `{}` is extra",
                        show(tok)
                    ),
                ));
            }
            heights.push(self.value((line, tok), heights.len(), g)?);
            next = tokens.next();
        }
        if heights.len() < n {
            return Err(self.at(
                last_line,
                FormatKind::Truncated,
                format!(
                    "the file ends after {} values; nrows × ncols = {nrows} × {ncols} = {n} expected",
                    heights.len()
                ),
            ));
        }
        Ok(heights)
    }

    /// Value number `k` (0-based): a number, NaN if it is the nodata value, else finite.
    fn value(&self, (line, tok): Token, k: usize, g: &Geometry) -> Result<f32> {
        let v = std::str::from_utf8(tok)
            .ok()
            .and_then(|t| t.parse::<f32>().ok())
            .ok_or_else(|| {
                self.at(
                    line,
                    FormatKind::NotNumeric,
                    format!(
                        "value {} (row {}, column {}): `{}` is not a number",
                        k + 1,
                        k / g.ncols,
                        k % g.ncols,
                        show(tok)
                    ),
                )
            })?;
        if g.nodata
            .is_some_and(|nd| nd == v || (nd.is_nan() && v.is_nan()))
        {
            Ok(f32::NAN)
        } else if !v.is_finite() {
            Err(self.at(
                line,
                FormatKind::BadValue,
                format!(
                    "value `{}` is not finite (or out of f32 range); voids must use NODATA_value",
                    show(tok)
                ),
            ))
        } else {
            Ok(v)
        }
    }
}

/// The `NODATA_value`s the writer tries, in order: the customary −9999 first, then
/// values further out; the first that no height equals is used.
const NODATA_CANDIDATES: [f32; 5] = [-9999.0, -99999.0, -999999.0, -9999999.0, f32::MIN];

/// Writes an Esri ASCII grid (see the module docs), plus a WGS84 `.prj` for geographic
/// DEMs.
pub fn write(dem: &Dem, path: &Path) -> Result<()> {
    let (x0, y0, dx, dy) = dem.native_geometry();
    let (rows, cols) = (dem.rows(), dem.cols());
    let heights = dem.heights();
    let nodata = NODATA_CANDIDATES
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
    crate::fsio::write_atomic(path, s.as_bytes())?;
    if dem.is_geographic() {
        crate::fsio::write_atomic(&prj_path(path), WGS84_PRJ.as_bytes())?;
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

/// The most bytes of a token an error message shows (a longer one is cut, with `…`).
const SHOW_MAX: usize = 40;

/// A token shown in an error message: escaped, at most [`SHOW_MAX`] bytes of it.
fn show(tok: &[u8]) -> String {
    let s: String = tok
        .iter()
        .take(SHOW_MAX)
        .flat_map(|&b| std::ascii::escape_default(b))
        .map(char::from)
        .collect();
    if tok.len() > SHOW_MAX {
        format!("{s}…")
    } else {
        s
    }
}
