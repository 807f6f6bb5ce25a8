//! Views ↔ PNG: a hire [`Image`] (depth and intensity, or gray, or RGB, as f32 0..1) → RGB8
//! pixels → PNG bytes, for the `observation.images.<view>` columns.

use super::super::{InteropError, Result};
use hire_core::Image;

/// The RGB8 view of an image: R = depth / `depth_max`, G = B = intensity for 2-channel images;
/// gray for 1 channel; the first three channels (0..1) otherwise.
pub fn image_rgb8(img: &Image, depth_max: f64) -> Vec<u8> {
    let q = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    let n = img.width * img.height;
    let c = img.channels.max(1);
    let mut out = Vec::with_capacity(n * 3);
    for i in 0..n {
        let px = |k: usize| img.data.get(i * c + k).copied().unwrap_or(0.0) as f64;
        let rgb = match c {
            1 => [q(px(0)); 3],
            2 => {
                let g = q(px(1));
                [q(px(0) / depth_max.max(1e-9)), g, g]
            }
            _ => [q(px(0)), q(px(1)), q(px(2))],
        };
        out.extend_from_slice(&rgb);
    }
    out
}

/// Encode RGB8 pixels as PNG.
pub fn png_rgb8(width: usize, height: usize, rgb: &[u8]) -> Result<Vec<u8>> {
    let mut buf = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut buf, width as u32, height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let err = |e: png::EncodingError| InteropError::Layout {
            path: "png".into(),
            message: e.to_string(),
        };
        let mut w = enc.write_header().map_err(err)?;
        w.write_image_data(rgb).map_err(err)?;
    }
    Ok(buf)
}
