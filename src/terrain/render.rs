//! Shaded-relief rendering of a DEM to PNG or SVG, for people to look at.
//!
//! Each post gets a **hypsometric colour** from a ramp scaled to the DEM's min/max
//! (dark green low → light green → tan → brown → grey → white high), multiplied by a
//! **Lambertian hillshade**: sun at azimuth 315° (north-west), altitude 45°, surface
//! normals from central differences in metres ([`Dem::spacing_m`]; one-sided next to
//! edges and voids), without vertical exaggeration. The shade factor is
//! `AMBIENT + (1 − AMBIENT)·cos(i)/sin(45°)` (capped at [`MAX_SHADE`]), so flat ground
//! shows the ramp colour itself, slopes facing the sun are brighter and slopes facing
//! away darker, never black. Voids are drawn in [`VOID_RGB`] (magenta).
//!
//! The image has square pixels in metres: a pixel covers
//! `p = max(min(dx, dy), max(cols·dx, rows·dy) / MAX_SIDE_PX)` metres, so the image
//! is `round(cols·dx/p) × round(rows·dy/p)` pixels ([`image_size`]): one pixel per post
//! for a projected DEM with square posts and at most [`MAX_SIDE_PX`] posts a side,
//! box-averaged down for bigger DEMs, and stretched along the coarser axis for
//! geographic DEMs whose posts are not square in metres. A pixel whose block holds a
//! void is drawn as a void: a void spoils its neighbourhood, as it does in
//! [`Dem::height_at`].
//!
//! Output by extension: `.png` (RGB8) or `.svg` (SVG 1.1 with the relief embedded as a
//! base64 PNG, a title and a colour-bar legend with the min/max heights; its text needs
//! no fonts installed to be valid). The PNG is a figure ([`figure`]): the relief,
//! magnified by a whole factor so that its long side is at least [`MIN_FIGURE_SIDE_PX`]
//! (nearest neighbour: one post stays a visible block), a height colour bar with
//! labels, a scale bar, and a void swatch when there are voids; [`figure_layout`] says
//! where the relief sits in it. Files are written atomically.

use crate::error::{Error, Result};
use crate::fsio::{lowercase_extension, write_atomic};
use crate::terrain::{Dem, DemStats};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// The shortest long side of the relief in a PNG figure (px): small DEMs are magnified
/// by a whole factor to reach it.
pub const MIN_FIGURE_SIDE_PX: u32 = 640;
/// Width of the figure's right panel (colour bar and its labels), px.
const PANEL_W: u32 = 170;
/// Margins of the figure around the relief, px.
const FIG_MARGIN: u32 = 16;
/// Height of the figure's strip under the relief (scale bar), px.
const FIG_BOTTOM: u32 = 56;
/// Text scale: the 8×8 font drawn at 2× (16 px tall).
const TEXT_SCALE: u32 = 2;

/// The colour of voids.
pub const VOID_RGB: [u8; 3] = [255, 0, 255];
/// The longest side of a rendered image, in pixels.
pub const MAX_SIDE_PX: u32 = 2048;
/// Share of the ramp colour a slope turned fully away from the sun keeps.
pub const AMBIENT: f64 = 0.3;
/// Cap on the shade factor (slopes facing the sun).
pub const MAX_SHADE: f64 = 1.3;
const SUN_AZIMUTH_DEG: f64 = 315.0;
const SUN_ALTITUDE_DEG: f64 = 45.0;

/// The hypsometric ramp: (fraction of the height range, sRGB).
const RAMP: [(f64, [u8; 3]); 7] = [
    (0.00, [38, 98, 62]),
    (0.18, [92, 150, 84]),
    (0.38, [186, 190, 112]),
    (0.58, [176, 136, 84]),
    (0.76, [128, 98, 76]),
    (0.90, [170, 166, 160]),
    (1.00, [250, 250, 250]),
];

/// Ramp colour at `t` in [0, 1] (clamped).
pub fn ramp_rgb(t: f64) -> [u8; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    for w in RAMP.windows(2) {
        let ((t0, c0), (t1, c1)) = (w[0], w[1]);
        if t <= t1 {
            let f = (t - t0) / (t1 - t0);
            return std::array::from_fn(|i| {
                (c0[i] as f64 + (c1[i] as f64 - c0[i] as f64) * f).round() as u8
            });
        }
    }
    RAMP[RAMP.len() - 1].1
}

/// Pixel size (width, height) of the image [`render`] writes for `dem`.
pub fn image_size(dem: &Dem) -> (u32, u32) {
    let (dx, dy) = dem.spacing_m();
    let (wm, hm) = (dem.cols() as f64 * dx, dem.rows() as f64 * dy);
    let p = pixel_m(dem);
    let side = |m: f64| ((m / p).round() as u32).clamp(1, MAX_SIDE_PX);
    (side(wm), side(hm))
}

/// The shaded-relief image of `dem` (see the module documentation), row 0 north.
pub fn shaded_relief(dem: &Dem) -> image::RgbImage {
    let (w, h) = image_size(dem);
    let (rows, cols) = (dem.rows(), dem.cols());
    let shade = Hillshade::new(dem);
    let (wu, hu) = (w as usize, h as usize);
    let mut buf = vec![0u8; wu * hu * 3];
    buf.par_chunks_mut(wu * 3)
        .enumerate()
        .for_each(|(py, line)| {
            let (r0, r1) = post_block(py, hu, rows);
            for px in 0..wu {
                let (c0, c1) = post_block(px, wu, cols);
                let rgb = shade.block_rgb(r0, r1, c0, c1);
                line[px * 3..px * 3 + 3].copy_from_slice(&rgb);
            }
        });
    image::RgbImage::from_raw(w, h, buf).expect("buffer sized to the image")
}

/// Post range [lo, hi) of output pixel `i` of `n` over `m` posts (at least one post).
fn post_block(i: usize, n: usize, m: usize) -> (usize, usize) {
    let a = (i * m / n).min(m - 1);
    let b = ((i + 1) * m / n).clamp(a + 1, m);
    (a, b)
}

/// The hypsometric colour and Lambertian shading of a DEM's posts.
struct Hillshade<'a> {
    dem: &'a Dem,
    /// Lowest height and the height range (m) the ramp spans.
    lo: f64,
    span: f64,
    /// Post spacing east and north (m).
    dx: f64,
    dy: f64,
    /// Unit vector towards the sun: x east, y north, z up.
    sun: [f64; 3],
}

impl<'a> Hillshade<'a> {
    fn new(dem: &'a Dem) -> Self {
        let stats = dem.stats();
        let (lo, hi) = (stats.min_m, stats.max_m);
        let (dx, dy) = dem.spacing_m();
        let az = SUN_AZIMUTH_DEG.to_radians();
        let alt = SUN_ALTITUDE_DEG.to_radians();
        Hillshade {
            dem,
            lo,
            span: hi - lo,
            dx,
            dy,
            sun: [az.sin() * alt.cos(), az.cos() * alt.cos(), alt.sin()],
        }
    }

    /// The mean shaded colour of the posts rows `r0..r1` × columns `c0..c1`, or
    /// [`VOID_RGB`] when any of them is a void.
    fn block_rgb(&self, r0: usize, r1: usize, c0: usize, c1: usize) -> [u8; 3] {
        let mut acc = [0.0f64; 3];
        for r in r0..r1 {
            for c in c0..c1 {
                match self.post_rgb(r, c) {
                    Some(v) => (0..3).for_each(|k| acc[k] += v[k]),
                    None => return VOID_RGB,
                }
            }
        }
        let n = ((r1 - r0) * (c1 - c0)) as f64;
        std::array::from_fn(|k| (acc[k] / n).round().clamp(0.0, 255.0) as u8)
    }

    /// Shaded colour of post (`r`, `c`), None for a void: the gradient from central
    /// differences (one-sided next to an edge or a void).
    fn post_rgb(&self, r: usize, c: usize) -> Option<[f64; 3]> {
        let (dem, sun) = (self.dem, self.sun);
        let (rows, cols) = (dem.rows(), dem.cols());
        let h0 = dem.post(r, c) as f64;
        if h0.is_nan() {
            return None;
        }
        let at = |rr: usize, cc: usize| {
            let v = dem.post(rr, cc) as f64;
            (!v.is_nan()).then_some(v)
        };
        let diff = |a: Option<f64>, b: Option<f64>, step: f64| match (a, b) {
            (Some(a), Some(b)) => (a - b) / (2.0 * step),
            (Some(a), None) => (a - h0) / step,
            (None, Some(b)) => (h0 - b) / step,
            (None, None) => 0.0,
        };
        let east = if c + 1 < cols { at(r, c + 1) } else { None };
        let west = if c > 0 { at(r, c - 1) } else { None };
        let north = if r > 0 { at(r - 1, c) } else { None };
        let south = if r + 1 < rows { at(r + 1, c) } else { None };
        let gx = diff(east, west, self.dx);
        let gy = diff(north, south, self.dy);
        let norm = (gx * gx + gy * gy + 1.0).sqrt();
        let lambert = ((-gx * sun[0] - gy * sun[1] + sun[2]) / norm).max(0.0);
        let shade = (AMBIENT + (1.0 - AMBIENT) * lambert / sun[2]).min(MAX_SHADE);
        let t = if self.span > 0.0 {
            (h0 - self.lo) / self.span
        } else {
            0.5
        };
        let base = ramp_rgb(t);
        Some(std::array::from_fn(|i| base[i] as f64 * shade))
    }
}

/// Renders `dem` as a shaded-relief colour map to `path`: `.png` or `.svg` (case
/// insensitive); any other extension is [`Error::Invalid`].
pub fn render(dem: &Dem, path: &Path) -> Result<()> {
    let ext = lowercase_extension(path);
    if ext != "png" && ext != "svg" {
        return Err(Error::invalid(
            "render output",
            format!("{}: expected a .png or .svg extension", path.display()),
        ));
    }
    let img = shaded_relief(dem);
    let bytes = if ext == "png" {
        encode_png(&figure_of(dem, &img))?
    } else {
        svg_document(dem, &img, &encode_png(&img)?).into_bytes()
    };
    write_atomic(path, &bytes)
}

/// Where the relief sits in a PNG [`figure`]: relief pixel (x, y) of
/// [`shaded_relief`] covers figure pixels `x0 + scale·x ..` and `y0 + scale·y ..`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FigureLayout {
    /// Magnification of the relief (≥ 1).
    pub scale: u32,
    /// Figure column of the relief's left edge.
    pub x0: u32,
    /// Figure row of the relief's top edge.
    pub y0: u32,
    /// Figure width and height (px).
    pub width: u32,
    pub height: u32,
}

/// The layout of `dem`'s PNG figure.
pub fn figure_layout(dem: &Dem) -> FigureLayout {
    let (w, h) = image_size(dem);
    let scale = MIN_FIGURE_SIDE_PX.div_ceil(w.max(h)).max(1);
    FigureLayout {
        scale,
        x0: FIG_MARGIN,
        y0: FIG_MARGIN,
        width: FIG_MARGIN + w * scale + PANEL_W,
        height: (FIG_MARGIN + h * scale + FIG_BOTTOM).max(FIG_MARGIN + 360),
    }
}

/// The PNG figure of `dem`: magnified relief, colour bar, scale bar (see the module
/// documentation).
pub fn figure(dem: &Dem) -> image::RgbImage {
    figure_of(dem, &shaded_relief(dem))
}

fn figure_of(dem: &Dem, relief: &image::RgbImage) -> image::RgbImage {
    let l = figure_layout(dem);
    let mut fig = image::RgbImage::from_pixel(l.width, l.height, image::Rgb([255, 255, 255]));
    for (x, y, p) in relief.enumerate_pixels() {
        for dy in 0..l.scale {
            for dx in 0..l.scale {
                fig.put_pixel(l.x0 + x * l.scale + dx, l.y0 + y * l.scale + dy, *p);
            }
        }
    }
    let (rw, rh) = (relief.width() * l.scale, relief.height() * l.scale);
    let black = image::Rgb([0, 0, 0]);
    // Colour bar: max at the top, min at the bottom, labelled in metres.
    let stats = dem.stats();
    let (bx, by, bw, bh) = (l.x0 + rw + 16, l.y0 + 24, 20, rh.clamp(120, 480));
    for y in 0..bh {
        let t = 1.0 - y as f64 / (bh - 1).max(1) as f64;
        let c = ramp_rgb(t);
        for x in 0..bw {
            fig.put_pixel(bx + x, by + y, image::Rgb(c));
        }
    }
    outline(&mut fig, bx - 1, by - 1, bw + 2, bh + 2, black);
    draw_text(&mut fig, bx, l.y0, "height m", black);
    let label = |v: f64| height_label(v, "");
    let lx = bx + bw + 6;
    draw_text(&mut fig, lx, by, &label(stats.max_m), black);
    let mid = 0.5 * (stats.min_m + stats.max_m);
    draw_text(&mut fig, lx, by + bh / 2 - 8, &label(mid), black);
    draw_text(&mut fig, lx, by + bh - 16, &label(stats.min_m), black);
    if stats.void_fraction > 0.0 {
        let vy = by + bh + 12;
        for y in 0..16 {
            for x in 0..bw {
                fig.put_pixel(bx + x, vy + y, image::Rgb(VOID_RGB));
            }
        }
        outline(&mut fig, bx - 1, vy - 1, bw + 2, 18, black);
        draw_text(&mut fig, lx, vy, "void", black);
    }
    // Scale bar: a round length near a quarter of the relief's width.
    let px_m = pixel_m(dem) / l.scale as f64;
    let target = 0.25 * rw as f64 * px_m;
    if target.is_finite() && target > 0.0 {
        let p10 = 10f64.powf(target.log10().floor());
        let len_m = [5.0, 2.0, 1.0]
            .iter()
            .map(|f| f * p10)
            .find(|&v| v <= target)
            .unwrap_or(p10);
        let len_px = (len_m / px_m).round().max(1.0) as u32;
        let (sx, sy) = (l.x0, l.y0 + rh + 14);
        for x in 0..len_px.min(l.width - sx) {
            for y in 0..4 {
                fig.put_pixel(sx + x, sy + y, black);
            }
        }
        for y in 0..10 {
            fig.put_pixel(sx, sy - 3 + y, black);
            fig.put_pixel((sx + len_px).min(l.width - 1), sy - 3 + y, black);
        }
        let text = if len_m >= 1000.0 {
            format!("{} km", len_m / 1000.0)
        } else {
            format!("{len_m} m")
        };
        draw_text(&mut fig, sx + len_px + 10, sy - 6, &text, black);
    }
    fig
}

/// A height label: whole metres followed by `unit`, or "n/a" when not finite.
fn height_label(v: f64, unit: &str) -> String {
    if v.is_finite() {
        format!("{v:.0}{unit}")
    } else {
        "n/a".into()
    }
}

/// Metres per pixel of [`shaded_relief`]'s image (see the module documentation).
fn pixel_m(dem: &Dem) -> f64 {
    let (dx, dy) = dem.spacing_m();
    let (wm, hm) = (dem.cols() as f64 * dx, dem.rows() as f64 * dy);
    dx.min(dy).max(wm.max(hm) / MAX_SIDE_PX as f64)
}

/// A 1-px rectangle outline.
fn outline(img: &mut image::RgbImage, x: u32, y: u32, w: u32, h: u32, c: image::Rgb<u8>) {
    for i in 0..w {
        img.put_pixel(x + i, y, c);
        img.put_pixel(x + i, y + h - 1, c);
    }
    for j in 0..h {
        img.put_pixel(x, y + j, c);
        img.put_pixel(x + w - 1, y + j, c);
    }
}

/// ASCII text in the 8×8 bitmap font at [`TEXT_SCALE`], top-left at (x, y); clipped at
/// the image's edges.
pub(crate) fn draw_text(img: &mut image::RgbImage, x: u32, y: u32, text: &str, c: image::Rgb<u8>) {
    use font8x8::UnicodeFonts;
    let s = TEXT_SCALE;
    for (k, ch) in text.chars().enumerate() {
        let Some(glyph) = font8x8::BASIC_FONTS.get(ch) else {
            continue;
        };
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8u32 {
                if bits & (1 << col) == 0 {
                    continue;
                }
                for dy in 0..s {
                    for dx in 0..s {
                        let px = x + (k as u32 * 8 + col) * s + dx;
                        let py = y + row as u32 * s + dy;
                        if px < img.width() && py < img.height() {
                            img.put_pixel(px, py, c);
                        }
                    }
                }
            }
        }
    }
}

fn encode_png(img: &image::RgbImage) -> Result<Vec<u8>> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| Error::invalid("PNG encoding", e.to_string()))?;
    Ok(out)
}

/// Long side of the relief in the SVG document (px).
const SVG_DISPLAY: f64 = 800.0;
/// Left and bottom margin of the SVG document (px).
const SVG_MARGIN: f64 = 20.0;
/// Height of the SVG document's title strip above the relief (px).
const SVG_TOP: f64 = 64.0;
/// Width of the SVG colour bar (px).
const SVG_BAR_W: f64 = 18.0;
/// Width of the SVG document's right panel (colour bar and labels), px.
const SVG_RIGHT: f64 = 120.0;

/// A standalone SVG 1.1 document: title, the PNG scaled to 800 px on its long side,
/// a colour bar with the min/max heights and, when there are voids, a void swatch.
fn svg_document(dem: &Dem, img: &image::RgbImage, png: &[u8]) -> String {
    let (iw, ih) = (img.width() as f64, img.height() as f64);
    let scale = SVG_DISPLAY / iw.max(ih);
    let (dw, dh) = (iw * scale, ih * scale);
    let stats = dem.stats();
    let mut s = String::with_capacity(png.len() * 4 / 3 + 4096);
    svg_head(&mut s, dem, &stats, dw, dh);
    let rendering = if scale >= 2.0 {
        " image-rendering=\"optimizeSpeed\""
    } else {
        ""
    };
    let _ = write!(
        s,
        "<image x=\"{SVG_MARGIN}\" y=\"{SVG_TOP}\" width=\"{dw:.1}\" height=\"{dh:.1}\" preserveAspectRatio=\"none\"{rendering} xlink:href=\"data:image/png;base64,"
    );
    base64_into(png, &mut s);
    s.push_str("\"/>\n");
    let _ = writeln!(
        s,
        "<rect x=\"{SVG_MARGIN}\" y=\"{SVG_TOP}\" width=\"{dw:.1}\" height=\"{dh:.1}\" fill=\"none\" stroke=\"#333\" stroke-width=\"1\"/>"
    );
    svg_colour_bar(&mut s, &stats, dw, dh);
    s.push_str("</svg>\n");
    s
}

/// The SVG prologue, the opening `<svg>` sized for a `dw × dh` relief, the white
/// background and the two title lines (the DEM's format; its size, spacing and
/// statistics).
fn svg_head(s: &mut String, dem: &Dem, stats: &DemStats, dw: f64, dh: f64) {
    let total_w = SVG_MARGIN + dw + SVG_RIGHT;
    let total_h = SVG_TOP + dh + SVG_MARGIN + 20.0;
    let (dx, dy) = dem.spacing_m();
    s.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\" standalone=\"no\"?>\n");
    s.push_str("<!DOCTYPE svg PUBLIC \"-//W3C//DTD SVG 1.1//EN\" \"http://www.w3.org/Graphics/SVG/1.1/DTD/svg11.dtd\">\n");
    let _ = writeln!(
        s,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" xmlns:xlink=\"http://www.w3.org/1999/xlink\" version=\"1.1\" width=\"{total_w:.0}\" height=\"{total_h:.0}\" viewBox=\"0 0 {total_w:.0} {total_h:.0}\">"
    );
    let _ = writeln!(
        s,
        "<rect x=\"0\" y=\"0\" width=\"{total_w:.0}\" height=\"{total_h:.0}\" fill=\"white\"/>"
    );
    let _ = writeln!(
        s,
        "<text x=\"{SVG_MARGIN}\" y=\"28\" font-family=\"sans-serif\" font-size=\"18\" fill=\"black\">Shaded relief: {}</text>",
        xml_escape(&dem.format)
    );
    let _ = writeln!(
        s,
        "<text x=\"{SVG_MARGIN}\" y=\"50\" font-family=\"sans-serif\" font-size=\"13\" fill=\"#444\">{} × {} posts, {:.1} m × {:.1} m spacing, height std {} m, mean slope {}°, voids {:.2} %, sun 315°/45°</text>",
        dem.cols(),
        dem.rows(),
        dx,
        dy,
        Dem::stat_text(stats.std_m, 1),
        Dem::stat_text(stats.mean_slope_deg, 2),
        stats.void_fraction * 100.0
    );
}

/// The colour bar right of a `dw × dh` relief: the unshaded ramp with the max and min
/// heights and, when there are voids, a void swatch.
fn svg_colour_bar(s: &mut String, stats: &DemStats, dw: f64, dh: f64) {
    let fmt_h = |v: f64| height_label(v, " m");
    // Colour bar: the unshaded ramp, min at the bottom, max at the top.
    let bx = SVG_MARGIN + dw + 24.0;
    s.push_str("<defs><linearGradient id=\"ramp\" x1=\"0\" y1=\"1\" x2=\"0\" y2=\"0\">");
    for (t, c) in RAMP {
        let _ = write!(
            s,
            "<stop offset=\"{t:.2}\" stop-color=\"#{:02x}{:02x}{:02x}\"/>",
            c[0], c[1], c[2]
        );
    }
    s.push_str("</linearGradient></defs>\n");
    let _ = writeln!(
        s,
        "<rect x=\"{bx:.1}\" y=\"{SVG_TOP}\" width=\"{SVG_BAR_W}\" height=\"{dh:.1}\" fill=\"url(#ramp)\" stroke=\"#333\" stroke-width=\"1\"/>"
    );
    let lx = bx + SVG_BAR_W + 6.0;
    let _ = writeln!(
        s,
        "<text x=\"{lx:.1}\" y=\"{:.1}\" font-family=\"sans-serif\" font-size=\"13\" fill=\"black\">{}</text>",
        SVG_TOP + 12.0,
        fmt_h(stats.max_m)
    );
    let _ = writeln!(
        s,
        "<text x=\"{lx:.1}\" y=\"{:.1}\" font-family=\"sans-serif\" font-size=\"13\" fill=\"black\">{}</text>",
        SVG_TOP + dh,
        fmt_h(stats.min_m)
    );
    if stats.void_fraction > 0.0 {
        let vy = SVG_TOP + dh + 6.0;
        let _ = writeln!(
            s,
            "<rect x=\"{bx:.1}\" y=\"{vy:.1}\" width=\"{SVG_BAR_W}\" height=\"12\" fill=\"#{:02x}{:02x}{:02x}\" stroke=\"#333\" stroke-width=\"1\"/><text x=\"{lx:.1}\" y=\"{:.1}\" font-family=\"sans-serif\" font-size=\"13\" fill=\"black\">void</text>",
            VOID_RGB[0],
            VOID_RGB[1],
            VOID_RGB[2],
            vy + 11.0
        );
    }
}

/// Escapes text for XML character data and attribute values.
fn xml_escape(t: &str) -> String {
    let mut o = String::with_capacity(t.len());
    for ch in t.chars() {
        match ch {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            // Characters XML 1.0 forbids.
            c if (c as u32) < 0x20 && !matches!(c, '\t' | '\n' | '\r') => o.push('?'),
            c => o.push(c),
        }
    }
    o
}

/// Standard base64 (RFC 4648, with padding) of `data`, appended to `out`.
pub fn base64_into(data: &[u8], out: &mut String) {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    out.reserve(data.len().div_ceil(3) * 4);
    for chunk in data.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        let chars = [(n >> 18) & 63, (n >> 12) & 63, (n >> 6) & 63, n & 63];
        for (i, &c) in chars.iter().enumerate() {
            if i <= chunk.len() {
                out.push(ALPHABET[c as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_rfc4648_vectors() {
        for (input, want) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            let mut s = String::new();
            base64_into(input.as_bytes(), &mut s);
            assert_eq!(s, want, "{input}");
        }
    }

    #[test]
    fn ramp_ends_and_escape() {
        assert_eq!(ramp_rgb(0.0), RAMP[0].1);
        assert_eq!(ramp_rgb(1.0), [250, 250, 250]);
        assert_eq!(ramp_rgb(2.0), [250, 250, 250]);
        assert_eq!(ramp_rgb(f64::NAN), RAMP[0].1);
        assert_eq!(xml_escape("a<b&\"c\""), "a&lt;b&amp;&quot;c&quot;");
    }
}
