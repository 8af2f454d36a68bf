//! RGB ↔ YUV 4:2:0 in limited-range BT.601, the colour space both codecs are written in and that
//! FFmpeg assumes for standard-definition video.

use image::RgbImage;
use openh264::formats::{RgbSliceU8, YUVBuffer, YUVSource};

/// Full-range luma from limited range (16…235).
const Y_GAIN: f32 = 255.0 / 219.0;
/// Chroma to R, G and B: the BT.601 matrix (Kr = 0.299, Kb = 0.114) scaled from 16…240.
const V_TO_R: f32 = 255.0 / 224.0 * 1.402;
const V_TO_G: f32 = -255.0 / 224.0 * 1.402 * 0.299 / 0.587;
const U_TO_G: f32 = -255.0 / 224.0 * 1.772 * 0.114 / 0.587;
const U_TO_B: f32 = 255.0 / 224.0 * 1.772;

/// One frame in planar YUV 4:2:0, each plane packed (stride = width).
#[derive(Debug, Clone, PartialEq)]
pub struct Yuv420 {
    pub width: usize,
    pub height: usize,
    pub y: Vec<u8>,
    pub u: Vec<u8>,
    pub v: Vec<u8>,
}

impl Yuv420 {
    /// `image` in limited-range BT.601; each chroma sample is the mean of its 2×2 block. Both
    /// sides must be even (4:2:0 has no half chroma sample).
    pub fn from_rgb(image: &RgbImage) -> Self {
        let (width, height) = (image.width() as usize, image.height() as usize);
        let buffer = Self::buffer(image);
        Self {
            width,
            height,
            y: buffer.y().to_vec(),
            u: buffer.u().to_vec(),
            v: buffer.v().to_vec(),
        }
    }

    /// The same conversion into OpenH264's packed buffer, which its encoder reads directly.
    pub fn buffer(image: &RgbImage) -> YUVBuffer {
        let size = (image.width() as usize, image.height() as usize);
        YUVBuffer::from_rgb8_source(RgbSliceU8::new(image.as_raw(), size))
    }
}

/// Planes as a decoder hands them out: each with its own row stride.
pub struct Planes<'a> {
    pub width: usize,
    pub height: usize,
    pub y: (&'a [u8], usize),
    pub u: (&'a [u8], usize),
    pub v: (&'a [u8], usize),
}

impl Planes<'_> {
    /// Whether every plane holds its rows at its stride (checked before [`Self::to_rgb`] reads them).
    pub fn fits(&self) -> bool {
        let (cw, ch) = (self.width.div_ceil(2), self.height.div_ceil(2));
        let fits = |(data, stride): (&[u8], usize), w: usize, h: usize| {
            stride >= w
                && h.checked_mul(stride)
                    .is_some_and(|n| n <= data.len() + stride - w)
        };
        self.width > 0
            && self.height > 0
            && fits(self.y, self.width, self.height)
            && fits(self.u, cw, ch)
            && fits(self.v, cw, ch)
    }

    /// The frame in RGB, rounded to the nearest value. Call only when [`Self::fits`].
    pub fn to_rgb(&self) -> RgbImage {
        let mut out = vec![0u8; self.width * self.height * 3];
        for (row, line) in out.chunks_exact_mut(self.width * 3).enumerate() {
            let y_row = &self.y.0[row * self.y.1..][..self.width];
            let u_row = &self.u.0[(row / 2) * self.u.1..];
            let v_row = &self.v.0[(row / 2) * self.v.1..];
            for (x, px) in line.chunks_exact_mut(3).enumerate() {
                let luma = Y_GAIN * (f32::from(y_row[x]) - 16.0);
                let u = f32::from(u_row[x / 2]) - 128.0;
                let v = f32::from(v_row[x / 2]) - 128.0;
                px[0] = to_u8(V_TO_R.mul_add(v, luma));
                px[1] = to_u8(V_TO_G.mul_add(v, U_TO_G.mul_add(u, luma)));
                px[2] = to_u8(U_TO_B.mul_add(u, luma));
            }
        }
        RgbImage::from_raw(self.width as u32, self.height as u32, out)
            .expect("the buffer holds width × height pixels")
    }
}

fn to_u8(value: f32) -> u8 {
    value.round().clamp(0.0, 255.0) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planes(f: &Yuv420) -> Planes<'_> {
        Planes {
            width: f.width,
            height: f.height,
            y: (&f.y, f.width),
            u: (&f.u, f.width / 2),
            v: (&f.v, f.width / 2),
        }
    }

    #[test]
    fn limited_range_end_points_are_black_and_white() {
        for (luma, rgb) in [(16u8, [0u8; 3]), (235, [255; 3])] {
            let f = Yuv420 {
                width: 2,
                height: 2,
                y: vec![luma; 4],
                u: vec![128],
                v: vec![128],
            };
            assert_eq!(planes(&f).to_rgb().as_raw(), &rgb.repeat(4));
        }
    }

    #[test]
    fn a_smooth_image_survives_the_round_trip() {
        // 4:2:0 averages chroma over 2×2 blocks, so an image whose colour is flat comes back
        // within the 8-bit quantisation of the two conversions: here a grey ramp beside a
        // uniform orange.
        let image = RgbImage::from_fn(16, 8, |x, y| {
            if x < 8 {
                let v = (x * 24 + y * 3) as u8 + 20;
                image::Rgb([v, v, v])
            } else {
                image::Rgb([200, 90, 40])
            }
        });
        let f = Yuv420::from_rgb(&image);
        assert!(planes(&f).fits());
        let back = planes(&f).to_rgb();
        let worst = image
            .as_raw()
            .iter()
            .zip(back.as_raw())
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        assert!(worst <= 2, "worst channel error {worst}");
    }

    #[test]
    fn short_planes_do_not_fit() {
        let f = Yuv420 {
            width: 4,
            height: 4,
            y: vec![0; 15],
            u: vec![0; 4],
            v: vec![0; 4],
        };
        assert!(!planes(&f).fits());
    }
}
