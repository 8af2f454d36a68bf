//! Anti-aliased drawing primitives on `RgbImage`: thick segments, arrows, discs and a colour
//! map. Coverage is the distance from the pixel centre to the shape, so lines of any width and
//! direction look alike; everything is clipped to the image.

use image::{Rgb, RgbImage};

/// A point in pixel coordinates (x right, y down).
pub type Px = (f64, f64);

/// Blend `color` into pixel `(x, y)` with `alpha ∈ [0, 1]`.
fn blend(img: &mut RgbImage, x: i64, y: i64, color: Rgb<u8>, alpha: f64) {
    let (w, h) = img.dimensions();
    if alpha <= 0.0 || x < 0 || y < 0 || x >= i64::from(w) || y >= i64::from(h) {
        return;
    }
    let a = alpha.min(1.0);
    let p = img.get_pixel_mut(x as u32, y as u32);
    for c in 0..3 {
        let v = f64::from(p.0[c]) * (1.0 - a) + f64::from(color.0[c]) * a;
        p.0[c] = v.round().clamp(0.0, 255.0) as u8;
    }
}

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: Px, a: Px, b: Px) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (cx, cy) = (a.0 + t * dx, a.1 + t * dy);
    ((p.0 - cx).powi(2) + (p.1 - cy).powi(2)).sqrt()
}

/// Whether a point is usable (finite and not absurdly far outside the image).
fn usable(p: Px, img: &RgbImage) -> bool {
    let limit = 4.0 * f64::from(img.width().max(img.height()));
    p.0.is_finite() && p.1.is_finite() && p.0.abs() < limit && p.1.abs() < limit
}

/// A segment of `width` pixels with round caps.
pub fn line(img: &mut RgbImage, a: Px, b: Px, width: f64, color: Rgb<u8>) {
    if !usable(a, img) || !usable(b, img) {
        return;
    }
    let r = width / 2.0;
    let (x0, x1) = (
        (a.0.min(b.0) - r - 1.0).floor(),
        (a.0.max(b.0) + r + 1.0).ceil(),
    );
    let (y0, y1) = (
        (a.1.min(b.1) - r - 1.0).floor(),
        (a.1.max(b.1) + r + 1.0).ceil(),
    );
    let (w, h) = (f64::from(img.width()), f64::from(img.height()));
    for y in (y0.max(0.0) as i64)..=(y1.min(h - 1.0) as i64) {
        for x in (x0.max(0.0) as i64)..=(x1.min(w - 1.0) as i64) {
            let d = segment_distance((x as f64 + 0.5, y as f64 + 0.5), a, b);
            blend(img, x, y, color, r + 0.5 - d);
        }
    }
}

/// A filled disc.
pub fn disc(img: &mut RgbImage, centre: Px, radius: f64, color: Rgb<u8>) {
    line(img, centre, centre, 2.0 * radius, color);
}

/// An arrow from `a` to `b` with a head of `head` pixels.
pub fn arrow(img: &mut RgbImage, a: Px, b: Px, width: f64, head: f64, color: Rgb<u8>) {
    line(img, a, b, width, color);
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = (dx * dx + dy * dy).sqrt();
    if len < 1e-6 {
        return;
    }
    let head = head.min(0.6 * len);
    let (ux, uy) = (dx / len, dy / len);
    for side in [-1.0, 1.0] {
        // 30° either side of the shaft.
        let (c, s) = (0.866_f64, 0.5 * side);
        let (hx, hy) = (-(ux * c - uy * s), -(uy * c + ux * s));
        line(img, b, (b.0 + head * hx, b.1 + head * hy), width, color);
    }
}

/// A perceptually ordered colour map for `t ∈ [0, 1]` (viridis, piecewise linear through five
/// of its stops): dark purple early, yellow late.
pub fn time_color(t: f64) -> Rgb<u8> {
    const STOPS: [[f64; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f64;
    let c = |k: usize| (STOPS[i][k] * (1.0 - f) + STOPS[i + 1][k] * f).round() as u8;
    Rgb([c(0), c(1), c(2)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_cover_their_pixels_and_clip() {
        let mut img = RgbImage::new(20, 10);
        line(&mut img, (2.0, 5.0), (18.0, 5.0), 3.0, Rgb([255, 0, 0]));
        assert_eq!(img.get_pixel(10, 4).0, [255, 0, 0]);
        assert_eq!(img.get_pixel(10, 0).0, [0, 0, 0]);
        // Far outside: no panic, nothing drawn.
        line(&mut img, (-1e9, 0.0), (1e9, 0.0), 3.0, Rgb([0, 255, 0]));
        line(&mut img, (f64::NAN, 0.0), (5.0, 5.0), 3.0, Rgb([0, 255, 0]));
        assert_eq!(img.get_pixel(10, 0).0, [0, 0, 0]);
        line(&mut img, (-5.0, 1.5), (25.0, 1.5), 1.0, Rgb([0, 0, 255]));
        assert_eq!(img.get_pixel(0, 1).0[2], 255);
    }

    #[test]
    fn colour_map_runs_from_dark_to_bright() {
        let lum = |c: Rgb<u8>| c.0.iter().map(|&v| u32::from(v)).sum::<u32>();
        assert!(lum(time_color(0.0)) < lum(time_color(0.5)));
        assert!(lum(time_color(0.5)) < lum(time_color(1.0)));
        assert_eq!(time_color(2.0), time_color(1.0));
    }
}
