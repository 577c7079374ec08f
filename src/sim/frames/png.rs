//! 8-bit grey PNG encoding of rendered frames.

use crate::vision::image::Gray;

/// A frame as an 8-bit grey PNG (the values are multiples of 1/255, as
/// [`super::Renderer::render`] makes them, so reading it back gives the same frame).
pub fn encode_png(img: &Gray) -> Vec<u8> {
    let buf = image::GrayImage::from_fn(img.width as u32, img.height as u32, |x, y| {
        let v = img.data[y as usize * img.width + x as usize];
        image::Luma([(v * 255.0).round().clamp(0.0, 255.0) as u8])
    });
    let mut bytes = Vec::new();
    // Encoding an in-memory buffer fails only on allocation.
    let _ = buf.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    );
    bytes
}
