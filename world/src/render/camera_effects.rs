//! What a cheap head-mounted camera does to a rendered image: exposure, vignetting, sensor noise.

use image::RgbImage;

use super::texture::hash2;

/// Exposure, lens vignetting and per-pixel sensor noise (a hash of the pixel and `seed`, so it is
/// deterministic and cheap).
pub fn camera_effects(rgb: &mut RgbImage, exposure: f32, seed: u64) {
    let (w, h) = (rgb.width() as f32, rgb.height() as f32);
    let salt = (seed >> 1) as i64;
    for (x, y, pixel) in rgb.enumerate_pixels_mut() {
        let (dx, dy) = ((x as f32 + 0.5) / w - 0.5, (y as f32 + 0.5) / h - 0.5);
        let vignette = 1.0 - 0.35 * (dx * dx + dy * dy);
        let noise = 6.0 * (hash2(i64::from(x) ^ salt, i64::from(y)) - 0.5);
        for c in pixel.0.iter_mut() {
            let v = f32::from(*c) * exposure * vignette + noise;
            *c = v.clamp(0.0, 255.0) as u8;
        }
    }
}
