//! Camera frames as luminance images, and their Gaussian pyramids.
//!
//! # Luminance
//!
//! [`load_luminance`] reads PNG, JPEG or TIFF (8 or 16 bits per sample, grey, grey +
//! alpha, RGB or RGBA) with the `image` crate and converts to one `f32` channel in
//! `[0, 1]`: grey values are divided by their full scale (255 or 65535), colour
//! becomes `0.2126 R + 0.7152 G + 0.0722 B` (Rec. 709 weights on the stored, gamma-
//! encoded values; alpha is ignored). Float TIFFs are taken as they are, clamped to
//! `[0, 1]`.
//!
//! A JPEG without its end-of-image marker near the end is refused as truncated (the
//! decoder would fill the missing rows with grey); other formats' decoders report
//! truncation themselves.
//!
//! # Size limit
//!
//! A frame may have at most [`MAX_FRAME_PIXELS`] pixels (8192 × 8192), checked from
//! the header before anything is decoded ([`image_size`] and [`decode_luminance`]):
//! a frame holds its `f32` luminance and pyramid (about 6 bytes per pixel), a pair two
//! of them while the next decodes (up to 16 bytes per pixel for 16-bit colour), so a
//! pair at the limit takes about 2 GB. A small file that claims or inflates to more
//! (an "image bomb": a 400 KB PNG of 20000 × 20000 grey) is a one-line error naming the
//! file and the limit, never an allocation failure; the `image` crate's own limit on
//! one allocation (512 MiB) stays in force too.
//!
//! # Pixel coordinates
//!
//! As in [`super::camera`]: pixel `(i, j)` (column, row) has its centre at
//! `(i + ½, j + ½)`; [`Gray::sample`] takes continuous coordinates in that convention
//! and interpolates bilinearly between pixel centres (clamped at the borders).
//! [`Gray::sample_block`] samples a whole block at whole-pixel offsets with one set of
//! weights ([`bilinear_at`]), reading the image's rows in place when the block lies
//! inside and a border-replicated copy otherwise ([`Gray::block`]); its rows are
//! elementwise loops ([`lerp_rows`]) that vectorise.
//!
//! # Pyramid
//!
//! Level `l + 1` of a [`Pyramid`] is level `l` smoothed by the binomial kernel
//! `[1 3 3 1]/8` in each direction, centred between pixels `2i` and `2i + 1`, and
//! decimated by 2 (`⌊w/2⌋ × ⌊h/2⌋`, borders replicated). Pixel-corner coordinates then
//! halve exactly: a point `p` (px) of level 0 is at `p / 2^l` on level `l`.

use crate::error::{Error, FormatKind, Location, Result};
use std::path::Path;

/// A one-channel `f32` image, row-major (`data[y · width + x]`).
#[derive(Debug, Clone, PartialEq)]
pub struct Gray {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// Values, row-major, `width · height` of them.
    pub data: Vec<f32>,
}

impl Gray {
    /// A `width × height` image filled with `v`.
    pub fn filled(width: usize, height: usize, v: f32) -> Gray {
        Gray {
            width,
            height,
            data: vec![v; width * height],
        }
    }

    /// The value of pixel `(x, y)` (column, row), clamped to the image.
    #[inline]
    pub fn at(&self, x: isize, y: isize) -> f32 {
        let xi = x.clamp(0, self.width as isize - 1) as usize;
        let yi = y.clamp(0, self.height as isize - 1) as usize;
        self.data[yi * self.width + xi]
    }

    /// Bilinear interpolation at continuous pixel coordinates `(u, v)` (pixel centres
    /// at `i + ½`), borders replicated.
    #[inline]
    pub fn sample(&self, u: f32, v: f32) -> f32 {
        let x = u - 0.5;
        let y = v - 0.5;
        let x0 = x.floor();
        let y0 = y.floor();
        let ax = x - x0;
        let ay = y - y0;
        let (xi, yi) = (x0 as isize, y0 as isize);
        let w = self.width as isize;
        let h = self.height as isize;
        if xi >= 0 && yi >= 0 && xi + 1 < w && yi + 1 < h {
            let i = yi as usize * self.width + xi as usize;
            let d = &self.data;
            let top = d[i] + ax * (d[i + 1] - d[i]);
            let bot = d[i + self.width] + ax * (d[i + self.width + 1] - d[i + self.width]);
            return top + ay * (bot - top);
        }
        let top = self.at(xi, yi) + ax * (self.at(xi + 1, yi) - self.at(xi, yi));
        let bot = self.at(xi, yi + 1) + ax * (self.at(xi + 1, yi + 1) - self.at(xi, yi + 1));
        top + ay * (bot - top)
    }

    /// Bilinear samples of the `(2r+1)²` window centred on `(u, v)` (offsets by whole
    /// pixels, rows first) into `out` ([`Gray::sample_block`]; `raw` is scratch).
    pub fn sample_window(&self, u: f32, v: f32, r: usize, out: &mut Vec<f32>, raw: &mut Vec<f32>) {
        let n = 2 * r + 1;
        self.sample_block(u - r as f32, v - r as f32, n, n, out, raw);
    }

    /// Bilinear samples at `(u + i, v + j)`, `i < cols`, `j < rows`, into `out` (rows
    /// first): the same values as [`Gray::sample`] at each point up to rounding,
    /// computed with one set of weights (the fractional part is the same for the whole
    /// block). Borders replicated; `raw` is scratch for blocks that reach past them.
    #[inline(always)]
    pub fn sample_block(
        &self,
        u: f32,
        v: f32,
        cols: usize,
        rows: usize,
        out: &mut Vec<f32>,
        raw: &mut Vec<f32>,
    ) {
        out.resize(cols * rows, 0.0); // every value is written below
        let (x0, y0, w) = bilinear_at(u, v);
        let (src, row) = self.block(x0, y0, cols + 1, rows + 1, raw);
        lerp_rows(src, row, w, cols, out);
    }

    /// The `cols × rows` block of pixels whose top-left pixel is `(x0, y0)` (column,
    /// row; it may reach outside the image): the image's own rows when it lies inside,
    /// else a border-replicated copy in `raw`. Returns the slice that starts at the
    /// block's top-left pixel and the distance between its rows.
    #[inline(always)]
    pub fn block<'a>(
        &'a self,
        x0: isize,
        y0: isize,
        cols: usize,
        rows: usize,
        raw: &'a mut Vec<f32>,
    ) -> (&'a [f32], usize) {
        let (w, h) = (self.width as isize, self.height as isize);
        if x0 >= 0
            && y0 >= 0
            && x0.saturating_add(cols as isize) <= w
            && y0.saturating_add(rows as isize) <= h
        {
            return (
                &self.data[y0 as usize * self.width + x0 as usize..],
                self.width,
            );
        }
        self.copy_clamped(x0, y0, cols, rows, raw);
        (&raw[..], cols)
    }

    /// The `cols × rows` block of pixels whose top-left pixel is `(x0, y0)` (column,
    /// row; may lie outside the image) into `out`, rows first, borders replicated. An
    /// empty image gives zeros.
    pub fn copy_clamped(&self, x0: isize, y0: isize, cols: usize, rows: usize, out: &mut Vec<f32>) {
        out.clear();
        if self.data.is_empty() || self.width == 0 {
            out.resize(cols * rows, 0.0);
            return;
        }
        let (w, h) = (self.width as isize, (self.data.len() / self.width) as isize);
        for j in 0..rows as isize {
            let y = y0.saturating_add(j).clamp(0, h - 1) as usize;
            let line = &self.data[y * self.width..(y + 1) * self.width];
            let x1 = x0.saturating_add(cols as isize);
            if x0 >= 0 && x1 <= w {
                out.extend_from_slice(&line[x0 as usize..x1 as usize]);
            } else {
                out.extend(
                    (0..cols as isize).map(|i| line[x0.saturating_add(i).clamp(0, w - 1) as usize]),
                );
            }
        }
    }

    /// Mean and standard deviation of the values.
    pub fn mean_std(&self) -> (f64, f64) {
        let n = self.data.len().max(1) as f64;
        let mean = self.data.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = self
            .data
            .iter()
            .map(|&v| (v as f64 - mean).powi(2))
            .sum::<f64>()
            / n;
        (mean, var.sqrt())
    }

    /// Separable convolution with a symmetric odd kernel `k` (borders replicated).
    pub fn convolve_separable(&self, k: &[f32]) -> Gray {
        let r = (k.len() / 2) as isize;
        let (w, h) = (self.width, self.height);
        let mut tmp = vec![0f32; w * h];
        for y in 0..h {
            let row = &self.data[y * w..(y + 1) * w];
            let out = &mut tmp[y * w..(y + 1) * w];
            for (x, o) in out.iter_mut().enumerate() {
                let mut s = 0.0;
                for (j, &kv) in k.iter().enumerate() {
                    let xx = (x as isize + j as isize - r).clamp(0, w as isize - 1) as usize;
                    s += kv * row[xx];
                }
                *o = s;
            }
        }
        let mut out = vec![0f32; w * h];
        for y in 0..h {
            for (j, &kv) in k.iter().enumerate() {
                let yy = (y as isize + j as isize - r).clamp(0, h as isize - 1) as usize;
                let src = &tmp[yy * w..(yy + 1) * w];
                let dst = &mut out[y * w..(y + 1) * w];
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += kv * s;
                }
            }
        }
        Gray {
            width: w,
            height: h,
            data: out,
        }
    }

    /// The next pyramid level: binomial `[1 4 6 4 1]/16` smoothing and decimation by 2
    /// (`⌊w/2⌋ × ⌊h/2⌋`, at least 1 × 1). Output pixel `(x, y)` is centred on input
    /// position `(2x + 1, 2y + 1)` (pixel-corner coordinates), i.e. between the input
    /// pixels `2x, 2x + 1`.
    pub fn half(&self) -> Gray {
        let (w, h) = (self.width, self.height);
        let (w2, h2) = ((w / 2).max(1), (h / 2).max(1));
        // The kernel is applied centred between two input pixels: taps at offsets
        // −1.5 … 1.5 would be even-length; use [1 3 3 1]/8 (the binomial of order 3),
        // which is centred there exactly, in each direction.
        const K: [f32; 4] = [0.125, 0.375, 0.375, 0.125];
        let mut tmp = vec![0f32; w2 * h];
        for y in 0..h {
            let row = &self.data[y * w..(y + 1) * w];
            let dst = &mut tmp[y * w2..(y + 1) * w2];
            // Taps 2x − 1 … 2x + 2: inside the row for 1 ≤ x < ⌊(w − 1)/2⌋.
            let inner_end = ((w.max(1) - 1) / 2).clamp(1, w2);
            for x in (0..w2).filter(|&x| x == 0 || x >= inner_end) {
                let c = 2 * x as isize;
                let mut s = 0.0;
                for (j, &kv) in K.iter().enumerate() {
                    let xx = (c + j as isize - 1).clamp(0, w as isize - 1) as usize;
                    s += kv * row[xx];
                }
                dst[x] = s;
            }
            if inner_end > 1 {
                half_row(row, &mut dst[1..inner_end]);
            }
        }
        let mut out = vec![0f32; w2 * h2];
        for y in 0..h2 {
            let c = 2 * y as isize;
            let dst = &mut out[y * w2..(y + 1) * w2];
            for (j, &kv) in K.iter().enumerate() {
                let yy = (c + j as isize - 1).clamp(0, h as isize - 1) as usize;
                let src = &tmp[yy * w2..(yy + 1) * w2];
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += kv * s;
                }
            }
        }
        Gray {
            width: w2,
            height: h2,
            data: out,
        }
    }
}

/// The bilinear set-up of the continuous position `(u, v)` (pixel centres at `i + ½`):
/// the column and row of the top-left of the four neighbouring pixels and their
/// weights `[w00, w10, w01, w11]` (top-left, top-right, bottom-left, bottom-right).
/// Coordinates beyond `isize` saturate; a non-finite one gives non-finite weights.
#[inline(always)]
pub fn bilinear_at(u: f32, v: f32) -> (isize, isize, [f32; 4]) {
    let (x, y) = (u - 0.5, v - 0.5);
    let (fx, fy) = (x.floor(), y.floor());
    let (ax, ay) = (x - fx, y - fy);
    (
        fx as isize,
        fy as isize,
        [
            (1.0 - ax) * (1.0 - ay),
            ax * (1.0 - ay),
            (1.0 - ax) * ay,
            ax * ay,
        ],
    )
}

crate::simd::avx2_dispatch! {
    /// Rows of bilinear samples:
    /// `out[j·cols + i] = w00 r0[i] + w10 r0[i+1] + w01 r1[i] + w11 r1[i+1]` with `r0 = src[j·row..]`, `r1 = src[(j+1)·row..]` (`src` holds
    /// `out.len() / cols + 1` rows of at least `cols + 1` pixels, `row` apart).
    /// Elementwise, so it vectorises.
    pub fn lerp_rows(src: &[f32], row: usize, w: [f32; 4], cols: usize, out: &mut [f32]) {
        for (j, o) in out.chunks_exact_mut(cols.max(1)).enumerate() {
            let r0 = &src[j * row..j * row + cols + 1];
            let r1 = &src[(j + 1) * row..(j + 1) * row + cols + 1];
            for i in 0..o.len() {
                o[i] = w[0] * r0[i] + w[1] * r0[i + 1] + w[2] * r1[i] + w[3] * r1[i + 1];
            }
        }
    }
}

crate::simd::avx2_dispatch! {
    /// `out[i] = ⅛ row[2x−1] + ⅜ row[2x] + ⅜ row[2x+1] + ⅛ row[2x+2]` for `x = i + 1`
    /// (the horizontal pass of [`Gray::half`] inside the row; summed in tap order).
    fn half_row(row: &[f32], out: &mut [f32]) {
        let n = out.len();
        let row = &row[1..2 * n + 3];
        for i in 0..n {
            let p = &row[2 * i..2 * i + 4];
            out[i] = 0.125 * p[0] + 0.375 * p[1] + 0.375 * p[2] + 0.125 * p[3];
        }
    }
}

/// A Gaussian image pyramid: `levels[0]` is the full-resolution image, each next level
/// half the size (see the module docs). A point `p` (px, level 0) lies at `p / 2^l` on
/// level `l` exactly: [`Gray::half`] centres output pixel `i` on input pixels `2i`,
/// `2i + 1`, so pixel-corner coordinates simply halve.
#[derive(Debug, Clone, PartialEq)]
pub struct Pyramid {
    /// Level 0 (full resolution) first.
    pub levels: Vec<Gray>,
}

impl Pyramid {
    /// Builds `n_levels ≥ 1` levels (fewer when the image becomes smaller than 8 px).
    pub fn new(base: Gray, n_levels: usize) -> Pyramid {
        let mut levels = vec![base];
        while levels.len() < n_levels.max(1) {
            let last = levels.last().expect("non-empty");
            if last.width < 16 || last.height < 16 {
                break;
            }
            let next = last.half();
            levels.push(next);
        }
        Pyramid { levels }
    }

    /// The scale factor `2^l` of level `l` (level-0 pixels per level-`l` pixel).
    pub fn scale(l: usize) -> f64 {
        (1u64 << l) as f64
    }
}

/// The pyramid level at which a `width × height` image has its longer side at most
/// `working_px`: the smallest `l` with `max(w, h) / 2^l ≤ working_px`.
pub fn working_level(width: usize, height: usize, working_px: usize) -> usize {
    let mut l = 0;
    let mut m = width.max(height);
    while m > working_px.max(16) {
        m /= 2;
        l += 1;
    }
    l
}

/// Most pixels a frame may have (8192²; see the module docs).
pub const MAX_FRAME_PIXELS: u64 = 1 << 26;

/// Refuses a frame of `w × h` px beyond [`MAX_FRAME_PIXELS`], naming `path`.
fn check_pixels(path: &Path, w: u32, h: u32) -> Result<()> {
    let n = w as u64 * h as u64;
    if n <= MAX_FRAME_PIXELS {
        return Ok(());
    }
    Err(Error::format(
        path,
        Location::Whole,
        FormatKind::WrongSize,
        format!(
            "the image is {w} × {h} px ({n} pixels), more than the {MAX_FRAME_PIXELS} (8192 × 8192) a frame may have (a pair at the limit takes about 2 GB): downscale the frames"
        ),
    ))
}

fn image_error(path: &Path, e: image::ImageError) -> Error {
    use image::ImageError as E;
    let kind = match &e {
        E::Unsupported(_) => FormatKind::Unsupported,
        E::Decoding(_) => FormatKind::Truncated,
        E::Limits(_) => FormatKind::WrongSize,
        _ => FormatKind::BadValue,
    };
    let detail = match &e {
        E::Decoding(_) => format!("cannot decode the image (truncated or corrupt?): {e}"),
        _ => format!("cannot read the image: {e}"),
    };
    // Some decoders' messages span lines: an error is one line.
    let detail = detail.split_whitespace().collect::<Vec<_>>().join(" ");
    Error::format(path, Location::Whole, kind, detail)
}

/// An error unless the reader recognised the image format.
fn require_format(f: Option<image::ImageFormat>, path: &Path) -> Result<()> {
    match f {
        Some(_) => Ok(()),
        None => Err(Error::format(
            path,
            Location::Whole,
            FormatKind::Unsupported,
            "not a PNG, JPEG or TIFF image",
        )),
    }
}

/// The pixel size `(width, height)` of an image file, read from its header only.
pub fn image_size(path: &Path) -> Result<(usize, usize)> {
    crate::fsio::check_regular_input(path)?;
    let r = image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?;
    require_format(r.format(), path)?;
    let (w, h) = r.into_dimensions().map_err(|e| image_error(path, e))?;
    check_pixels(path, w, h)?;
    Ok((w as usize, h as usize))
}

/// Reads an image file as luminance in `[0, 1]` (see the module docs). Errors name
/// the file: unreadable, not an image, an unsupported variant, corrupt or truncated
/// data.
pub fn load_luminance(path: &Path) -> Result<Gray> {
    let bytes = crate::fsio::read_bytes(path)?;
    decode_luminance(&bytes, path)
}

/// [`load_luminance`] of bytes already read (`path` names the source in errors).
pub fn decode_luminance(bytes: &[u8], path: &Path) -> Result<Gray> {
    let reader = || {
        image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| Error::io(path, e))
    };
    let r = reader()?;
    require_format(r.format(), path)?;
    // The header's size first: nothing is decoded beyond the limit.
    let (w, h) = r.into_dimensions().map_err(|e| image_error(path, e))?;
    check_pixels(path, w, h)?;
    let r = reader()?;
    if r.format() == Some(image::ImageFormat::Jpeg) && !jpeg_has_end(bytes) {
        return Err(Error::format(
            path,
            Location::Byte(bytes.len() as u64),
            FormatKind::Truncated,
            "the JPEG ends before its end-of-image marker (truncated file)",
        ));
    }
    let img = r.decode().map_err(|e| image_error(path, e))?;
    Ok(to_luminance(&img))
}

/// Whether JPEG bytes end with the end-of-image marker `FF D9` (within the last 4 KiB,
/// which leaves room for padding or trailers). The JPEG decoder fills a truncated scan
/// with grey instead of failing; in entropy-coded data `FF` is always followed by `00`
/// or a restart marker, so a file cut anywhere in its scan has no `FF D9` near its end.
fn jpeg_has_end(bytes: &[u8]) -> bool {
    let tail = &bytes[bytes.len().saturating_sub(4096)..];
    tail.windows(2).any(|w| w == [0xFF, 0xD9])
}

/// Luminance of a decoded image (see the module docs).
pub fn to_luminance(img: &image::DynamicImage) -> Gray {
    use image::DynamicImage as D;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data: Vec<f32> = match img {
        D::ImageLuma8(b) => b.as_raw().iter().map(|&v| v as f32 / 255.0).collect(),
        D::ImageLuma16(b) => b.as_raw().iter().map(|&v| v as f32 / 65535.0).collect(),
        D::ImageLumaA8(b) => b.pixels().map(|p| p.0[0] as f32 / 255.0).collect(),
        D::ImageLumaA16(b) => b.pixels().map(|p| p.0[0] as f32 / 65535.0).collect(),
        D::ImageRgb8(b) => b
            .pixels()
            .map(|p| rec709(p.0[0] as f32, p.0[1] as f32, p.0[2] as f32) / 255.0)
            .collect(),
        D::ImageRgba8(b) => b
            .pixels()
            .map(|p| rec709(p.0[0] as f32, p.0[1] as f32, p.0[2] as f32) / 255.0)
            .collect(),
        D::ImageRgb16(b) => b
            .pixels()
            .map(|p| rec709(p.0[0] as f32, p.0[1] as f32, p.0[2] as f32) / 65535.0)
            .collect(),
        D::ImageRgba16(b) => b
            .pixels()
            .map(|p| rec709(p.0[0] as f32, p.0[1] as f32, p.0[2] as f32) / 65535.0)
            .collect(),
        other => {
            let f = other.to_rgb32f();
            f.pixels()
                .map(|p| rec709(p.0[0], p.0[1], p.0[2]).clamp(0.0, 1.0))
                .collect()
        }
    };
    Gray {
        width: w,
        height: h,
        data,
    }
}

#[inline]
fn rec709(r: f32, g: f32, b: f32) -> f32 {
    0.2126 * r + 0.7152 * g + 0.0722 * b
}

/// A smooth, seeded test texture in `[0.1, 0.9]` at continuous coordinates `(x, y)`
/// (px): value noise on 16-px and 5-px lattices with smoothstep interpolation, the same
/// on every machine. For tests and benchmarks of the front end: a frame whose pixel
/// `(i, j)` is `test_texture(i + ½ + dx, j + ½ + dy)` shows the texture moved by
/// `(−dx, −dy)`.
pub fn test_texture(x: f64, y: f64) -> f64 {
    let hash = |i: i64, j: i64, s: u64| -> f64 {
        let mut h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ s;
        h ^= h >> 31;
        h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h ^= h >> 29;
        (h % 10_000) as f64 / 10_000.0
    };
    let octave = |cell: f64, s: u64| {
        let (u, v) = (x / cell, y / cell);
        let (i, j) = (u.floor() as i64, v.floor() as i64);
        let (a, b) = (u - i as f64, v - j as f64);
        let (a, b) = (a * a * (3.0 - 2.0 * a), b * b * (3.0 - 2.0 * b));
        let top = hash(i, j, s) * (1.0 - a) + hash(i + 1, j, s) * a;
        let bot = hash(i, j + 1, s) * (1.0 - a) + hash(i + 1, j + 1, s) * a;
        top * (1.0 - b) + bot * b
    };
    0.1 + 0.8 * (0.6 * octave(16.0, 1) + 0.4 * octave(5.0, 2))
}

/// A `width × height` frame of [`test_texture`] offset by `(dx, dy)` px.
pub fn test_frame(width: usize, height: usize, dx: f64, dy: f64) -> Gray {
    let data = (0..height)
        .flat_map(|y| {
            (0..width).map(move |x| test_texture(x as f64 + 0.5 + dx, y as f64 + 0.5 + dy) as f32)
        })
        .collect();
    Gray {
        width,
        height,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_keeps_corner_coordinates() {
        // A linear ramp in x: the half image samples it at the centres 2i + 1.
        let w = 64;
        let mut g = Gray::filled(w, 8, 0.0);
        for y in 0..8 {
            for x in 0..w {
                g.data[y * w + x] = x as f32 + 0.5; // value = pixel-centre coordinate
            }
        }
        let h = g.half();
        assert_eq!((h.width, h.height), (32, 4));
        for x in 2..30 {
            // Output centre (x + ½) · 2 in level-0 corner coordinates.
            assert!((h.data[x] - (2.0 * x as f32 + 1.0)).abs() < 1e-5, "{x}");
        }
        // Bilinear sampling returns the coordinate of the ramp.
        assert!((g.sample(10.25, 3.0) - 10.25).abs() < 1e-5);
        // Every output pixel, borders included, against the direct clamped sums.
        for w in [1usize, 2, 3, 5, 37, 38] {
            let mut g = Gray::filled(w, 9, 0.0);
            for (i, v) in g.data.iter_mut().enumerate() {
                *v = ((i * 7919) % 101) as f32 / 101.0;
            }
            let h = g.half();
            let k = [0.125f32, 0.375, 0.375, 0.125];
            for y in 0..h.height {
                for x in 0..h.width {
                    let mut want = 0.0;
                    for (j, kj) in k.iter().enumerate() {
                        for (i, ki) in k.iter().enumerate() {
                            let xx = 2 * x as isize + i as isize - 1;
                            let yy = 2 * y as isize + j as isize - 1;
                            want += kj * ki * g.at(xx, yy);
                        }
                    }
                    assert!(
                        (h.data[y * h.width + x] - want).abs() < 1e-5,
                        "{w}: ({x}, {y})"
                    );
                }
            }
        }
        assert_eq!(working_level(4000, 2250, 1024), 2);
        assert_eq!(working_level(640, 480, 1024), 0);
    }

    #[test]
    fn truncated_jpeg_is_refused() {
        let g = test_frame(64, 48, 0.0, 0.0);
        let b: Vec<u8> = g.data.iter().map(|&v| (v * 255.0) as u8).collect();
        let img = image::GrayImage::from_raw(64, 48, b).unwrap();
        let mut bytes = Vec::new();
        img.write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Jpeg,
        )
        .unwrap();
        let p = Path::new("f.jpg");
        let ok = decode_luminance(&bytes, p).unwrap();
        assert_eq!((ok.width, ok.height), (64, 48));
        let e = decode_luminance(&bytes[..bytes.len() * 2 / 3], p).unwrap_err();
        assert_eq!(e.format_kind(), Some(FormatKind::Truncated));
        assert!(e.to_string().contains("f.jpg"), "{e}");
    }

    #[test]
    fn window_sampling_equals_point_sampling() {
        let g = test_frame(64, 48, 0.0, 0.0);
        let (mut w, mut raw) = (Vec::new(), Vec::new());
        for &(u, v) in &[(20.3f32, 17.8f32), (2.2, 3.9), (60.0, 45.5), (-9.0, 70.0)] {
            g.sample_window(u, v, 3, &mut w, &mut raw);
            let mut k = 0;
            for dy in -3..=3 {
                for dx in -3..=3 {
                    let want = g.sample(u + dx as f32, v + dy as f32);
                    assert!((w[k] - want).abs() < 1e-5, "({u}, {v}) + ({dx}, {dy})");
                    k += 1;
                }
            }
        }
    }

    #[test]
    fn luminance_of_grey_and_colour() {
        let img = image::DynamicImage::ImageRgb8(image::RgbImage::from_pixel(
            2,
            2,
            image::Rgb([255, 0, 0]),
        ));
        let g = to_luminance(&img);
        assert!((g.data[0] - 0.2126).abs() < 1e-6);
        let img = image::DynamicImage::ImageLuma16(image::ImageBuffer::from_pixel(
            2,
            1,
            image::Luma([65535u16]),
        ));
        assert_eq!(to_luminance(&img).data, vec![1.0, 1.0]);
        let e = decode_luminance(b"not an image", Path::new("x.png")).unwrap_err();
        assert!(e.to_string().contains("x.png"), "{e}");
    }
}
