//! The `vtrn vo --debug` picture of one pair of frames: frame 0 at the working
//! resolution (grey), each inlier correspondence as a red 3 × 3 px dot at its frame-0
//! position and a green line to where it lies in frame 1 (the lines show the image
//! motion), and under the frame a legend strip: what the marks mean, the two frames, the
//! association method, the inlier, match and feature counts and the pair's status.

use crate::terrain::render::draw_text;
use crate::vision::image::Gray;
use nalgebra::Vector2;

/// Frame-0 positions of the inliers.
const DOT: [u8; 3] = [255, 0, 0];
/// Lines to the frame-1 positions.
const LINE: [u8; 3] = [0, 255, 0];
/// Height of one legend line (the 8 × 8 font at scale 2, with spacing), px.
const LINE_PX: u32 = 22;

/// What the legend of one pair says.
pub struct PairLegend<'a> {
    pub frame0: &'a str,
    pub frame1: &'a str,
    /// `lk` or `descriptor` (see `vtrn vo --help`).
    pub method: &'a str,
    pub features: usize,
    pub matches: usize,
    pub inliers: usize,
    /// `ok` or why the pair gave no displacement.
    pub status: &'a str,
}

/// The PNG of one pair: `img` (frame 0 at the working level, `scale` full-resolution px
/// per working px) with `inliers` (full-resolution px, frame 0 → frame 1) drawn, and the
/// legend strip below it.
pub fn pair_png(
    img: &Gray,
    scale: f64,
    inliers: &[(Vector2<f64>, Vector2<f64>)],
    legend: &PairLegend,
) -> Vec<u8> {
    let (w, h) = (img.width as u32, img.height as u32);
    let strip = 4 * LINE_PX + 8;
    let mut out = image::RgbImage::from_fn(w, h + strip, |x, y| {
        if y >= h {
            return image::Rgb([24, 24, 24]);
        }
        let v = (img.data[(y * w + x) as usize].clamp(0.0, 1.0) * 255.0) as u8;
        image::Rgb([v, v, v])
    });
    let put = |x: i64, y: i64, c: [u8; 3], out: &mut image::RgbImage| {
        if x >= 0 && y >= 0 && (x as u32) < w && (y as u32) < h {
            out.put_pixel(x as u32, y as u32, image::Rgb(c));
        }
    };
    for (a, b) in inliers {
        let (x0, y0) = (a.x / scale, a.y / scale);
        let (x1, y1) = (b.x / scale, b.y / scale);
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
            put(x.floor() as i64, y.floor() as i64, LINE, &mut out);
        }
        for dy in -1..=1 {
            for dx in -1..=1 {
                put(
                    x0.floor() as i64 + dx,
                    y0.floor() as i64 + dy,
                    DOT,
                    &mut out,
                );
            }
        }
    }
    draw_legend(&mut out, h + 6, legend);
    let mut bytes = Vec::new();
    // Encoding an in-memory RGB8 buffer cannot fail except on allocation.
    let _ = out.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    );
    bytes
}

/// The legend's four lines from row `y` (each at most 38 characters, 616 px, so that
/// they fit a 640 px frame): the marks (with swatches), the frames, the method and
/// counts, the features and status.
fn draw_legend(out: &mut image::RgbImage, y: u32, l: &PairLegend) {
    let white = image::Rgb([235, 235, 235]);
    let swatch = |out: &mut image::RgbImage, x: u32, c: [u8; 3], len: u32, thick: u32| {
        for i in 0..len {
            for j in 0..thick {
                if x + i < out.width() && y + 6 + j < out.height() {
                    out.put_pixel(x + i, y + 6 + j, image::Rgb(c));
                }
            }
        }
    };
    swatch(out, 8, DOT, 6, 6);
    draw_text(out, 20, y, "inlier (frame 0)", white);
    swatch(out, 290, LINE, 24, 2);
    draw_text(out, 322, y, "motion to frame 1", white);
    let lines = [
        format!("{} -> {}", l.frame0, l.frame1),
        format!(
            "{}: {} inliers of {} matches",
            l.method, l.inliers, l.matches
        ),
        format!("{} features; {}", l.features, l.status),
    ];
    for (k, text) in lines.iter().enumerate() {
        draw_text(out, 8, y + (k as u32 + 1) * LINE_PX, text, white);
    }
}
