//! The image input: an RGB frame at the checkpoint's training size, ImageNet-normalized into
//! the network's CHW layout exactly as zm-infer does (no resizing here: a bare-metal camera
//! pipeline delivers the size it is configured for, and a mismatch is refused).

use alloc::vec::Vec;

use zm_model::checkpoint::ImageSize;
use zm_model::resnet::{IMAGENET_MEAN, IMAGENET_STD};

use crate::BareError;

/// An RGB image borrowed from the caller: `height × width` pixels, row-major, 3 bytes each.
#[derive(Debug, Clone, Copy)]
pub struct RgbFrame<'a> {
    /// The pixels, `R G B` per pixel, rows top to bottom.
    pub rgb: &'a [u8],
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

impl RgbFrame<'_> {
    /// Append the frame's three normalized planes, `(v / 255 − mean_c) / std_c`, to `out`.
    pub(crate) fn write_chw(
        &self,
        name: &'static str,
        size: ImageSize,
        out: &mut Vec<f32>,
    ) -> Result<(), BareError> {
        let plane = size.width * size.height;
        if (self.width, self.height) != (size.width, size.height) || self.rgb.len() != 3 * plane {
            return Err(BareError::Image {
                name,
                width: self.width,
                height: self.height,
                bytes: self.rgb.len(),
                want_width: size.width,
                want_height: size.height,
            });
        }
        for c in 0..3 {
            let (mean, std) = (IMAGENET_MEAN[c], IMAGENET_STD[c]);
            out.extend(
                self.rgb
                    .chunks_exact(3)
                    .map(|p| (f32::from(p[c]) / 255.0 - mean) / std),
            );
        }
        Ok(())
    }
}
