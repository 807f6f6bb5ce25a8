//! Per-value conversions of the foreign import: a pose out of a state or action vector, PNG
//! bytes → RGB8, and RGB8 → a hire view `[depth (m), intensity (0..1)]` of `size × size`.

use super::{CameraKeys, PoseKeys};
use hire_core::{Image, Pose};
use nalgebra::{Quaternion, Translation3, UnitQuaternion, Vector3};

/// The pose at the indices `p` of the vector `v`.
pub(super) fn pose_of(v: &[f64], p: &PoseKeys) -> Pose {
    let t = Vector3::new(v[p.position], v[p.position + 1], v[p.position + 2]);
    let q = &v[p.quaternion..p.quaternion + 4];
    let (x, y, z, w) = if p.quaternion_order == "wxyz" {
        (q[1], q[2], q[3], q[0])
    } else {
        (q[0], q[1], q[2], q[3])
    };
    let uq = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    Pose::from_parts(Translation3::from(t), uq)
}

/// Decode PNG bytes into RGB8 `(width, height, pixels)`.
pub(super) fn decode_png(bytes: &[u8]) -> std::result::Result<(usize, usize, Vec<u8>), String> {
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut r = dec.read_info().map_err(|e| e.to_string())?;
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).map_err(|e| e.to_string())?;
    let (w, h) = (info.width as usize, info.height as usize);
    let c = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => return Err("indexed PNG after expansion".into()),
    };
    let mut out = Vec::with_capacity(w * h * 3);
    for px in buf[..w * h * c].chunks_exact(c) {
        match c {
            1 | 2 => out.extend_from_slice(&[px[0]; 3]),
            _ => out.extend_from_slice(&px[..3]),
        }
    }
    Ok((w, h, out))
}

/// RGB8 → a hire view `[depth (m), intensity (0..1)]`, box-resampled to `size × size`.
pub(super) fn to_view(name: &str, w: usize, h: usize, rgb: &[u8], cam: &CameraKeys) -> Image {
    let s = cam.size;
    let mut img = Image::zeros(name, s, s, 2);
    for y in 0..s {
        for x in 0..s {
            let (x0, x1) = (x * w / s, ((x + 1) * w / s).max(x * w / s + 1).min(w));
            let (y0, y1) = (y * h / s, ((y + 1) * h / s).max(y * h / s + 1).min(h));
            let (mut d, mut i, mut n) = (0.0f64, 0.0f64, 0.0f64);
            for yy in y0..y1 {
                for xx in x0..x1 {
                    let p = &rgb[(yy * w + xx) * 3..(yy * w + xx) * 3 + 3];
                    let (r, g, b) = (
                        p[0] as f64 / 255.0,
                        p[1] as f64 / 255.0,
                        p[2] as f64 / 255.0,
                    );
                    if cam.encoding == "hire" {
                        d += r * cam.depth_max_m;
                        i += g;
                    } else {
                        i += 0.299 * r + 0.587 * g + 0.114 * b;
                    }
                    n += 1.0;
                }
            }
            let k = (y * s + x) * 2;
            img.data[k] = (d / n.max(1.0)) as f32;
            img.data[k + 1] = (i / n.max(1.0)) as f32;
        }
    }
    img
}
