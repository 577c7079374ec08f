//! The debug image of one VO pair (`vtrn vo --debug`): the working-level frame 0 in
//! grey with the inlier tracks drawn (the frame-0 point a red 3 × 3 square, a green
//! line to the frame-1 point), and its file name.

use super::vo_csv::VoRow;
use crate::vision::image::Gray;
use crate::vision::pair::PairMotion;
use std::path::Path;

/// The PNG bytes of the working-level frame `img` (full resolution / `scale`) with
/// `m`'s inlier tracks drawn (module docs); the frame alone without a motion.
pub fn debug_png(img: &Gray, scale: f64, m: Option<&PairMotion>) -> Vec<u8> {
    let (w, h) = (img.width as u32, img.height as u32);
    let mut out = image::RgbImage::from_fn(w, h, |x, y| {
        let v = (img.data[(y * w + x) as usize].clamp(0.0, 1.0) * 255.0) as u8;
        image::Rgb([v, v, v])
    });
    let put = |x: i64, y: i64, c: [u8; 3], out: &mut image::RgbImage| {
        if x >= 0 && y >= 0 && (x as u32) < w && (y as u32) < h {
            out.put_pixel(x as u32, y as u32, image::Rgb(c));
        }
    };
    for (a, b) in m.map_or(&[][..], |m| &m.inliers) {
        let (x0, y0) = (a.x / scale, a.y / scale);
        let (x1, y1) = (b.x / scale, b.y / scale);
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
            put(x.floor() as i64, y.floor() as i64, [0, 255, 0], &mut out);
        }
        for dy in -1..=1 {
            for dx in -1..=1 {
                let (px, py) = (x0.floor() as i64 + dx, y0.floor() as i64 + dy);
                put(px, py, [255, 0, 0], &mut out);
            }
        }
    }
    let mut bytes = Vec::new();
    // Encoding an in-memory RGB8 buffer cannot fail except on allocation.
    let _ = out.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    );
    bytes
}

/// The debug image's name of pair `k` (`row`): `kkkk_<frame0 stem>_<frame1 stem>.png`.
pub fn debug_png_name(k: usize, row: &VoRow) -> String {
    let stem = |n: &str| {
        Path::new(n)
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned()
    };
    format!("{:04}_{}_{}.png", k, stem(&row.frame0), stem(&row.frame1))
}
