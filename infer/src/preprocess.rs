//! Images into the network's input, exactly as `zm-train` feeds them (`train/src/data/image.rs`):
//! resized to the trained size with the triangle filter, RGB/255, then ImageNet mean/std (or
//! what the checkpoint says), written CHW.
//!
//! **Size rule** ([`ResizeRule`]): an image of the trained size is used as is. By default one of
//! another size is resized when its aspect ratio is within 2 % of the trained one (a camera at
//! another resolution), and refused otherwise: stretching a 4:3 frame into the 16:9 training
//! frame would hand the network a geometry it never saw. [`ResizeRule::Exact`] refuses every
//! other size, [`ResizeRule::Stretch`] resizes any size.
//!
//! **Colour rule**: a grayscale image has no place in an RGB policy. Files decoded as luma are
//! refused ([`load_rgb`]), and so is an `RgbImage` whose every pixel has R = G = B (a
//! grayscale frame copied into three channels), unless the caller allows it.

use std::path::Path;

use image::imageops::FilterType;
use image::{DynamicImage, RgbImage};
use serde::{Deserialize, Serialize};
use zm_model::resnet::{IMAGENET_MEAN, IMAGENET_STD};

use crate::error::InferError;

/// What to do with an image that is not of the trained size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResizeRule {
    /// Refuse any other size.
    Exact,
    /// Resize when `|aspect / trained aspect − 1| ≤ tolerance`, refuse otherwise.
    KeepAspect {
        /// Relative aspect-ratio tolerance (0.02 by default).
        tolerance: f64,
    },
    /// Resize any size to the trained one.
    Stretch,
}

impl Default for ResizeRule {
    fn default() -> Self {
        Self::KeepAspect { tolerance: 0.02 }
    }
}

/// How pixel values in `[0, 1]` are normalized before the network.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageNormalization {
    /// `(x − ImageNet mean) / ImageNet std` per channel (every project checkpoint, ACT and DP).
    ImageNet,
    /// `(x − mean) / std` with the checkpoint's own per-channel statistics.
    MeanStd {
        /// Per-channel means.
        mean: [f32; 3],
        /// Per-channel standard deviations.
        std: [f32; 3],
    },
    /// RGB/255 only.
    Unit,
}

impl ImageNormalization {
    fn mean_std(&self) -> ([f32; 3], [f32; 3]) {
        match *self {
            Self::ImageNet => (IMAGENET_MEAN, IMAGENET_STD),
            Self::MeanStd { mean, std } => (mean, std),
            Self::Unit => ([0.0; 3], [1.0; 3]),
        }
    }
}

/// Image preprocessing of one policy: target size, rules and a per-channel lookup table of the
/// 256 normalized values (one table read per sample instead of a divide).
#[derive(Clone)]
pub struct ImagePrep {
    width: u32,
    height: u32,
    rule: ResizeRule,
    allow_gray: bool,
    table: [[f32; 256]; 3],
}

impl std::fmt::Debug for ImagePrep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImagePrep")
            .field("size", &(self.width, self.height))
            .field("rule", &self.rule)
            .field("allow_gray", &self.allow_gray)
            .finish_non_exhaustive()
    }
}

impl ImagePrep {
    /// Preprocessing to `width × height` with `normalization`.
    pub fn new(
        width: u32,
        height: u32,
        normalization: ImageNormalization,
        rule: ResizeRule,
        allow_gray: bool,
    ) -> Self {
        let (mean, std) = normalization.mean_std();
        let table =
            std::array::from_fn(|c| std::array::from_fn(|v| (v as f32 / 255.0 - mean[c]) / std[c]));
        Self {
            width,
            height,
            rule,
            allow_gray,
            table,
        }
    }

    /// `(width, height)` the network takes.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Check `image` against the rules and append it to `out` as `[3, H, W]` normalized values.
    pub fn write_chw(
        &self,
        name: &str,
        image: &RgbImage,
        out: &mut Vec<f32>,
    ) -> Result<(), InferError> {
        if !self.allow_gray && is_gray(image) {
            return Err(image_err(
                name,
                "grayscale (R = G = B at every pixel); the policy needs colour images",
            ));
        }
        let resized;
        let image = if image.dimensions() == (self.width, self.height) {
            image
        } else {
            self.check_resizable(name, image)?;
            resized = image::imageops::resize(image, self.width, self.height, FilterType::Triangle);
            &resized
        };
        let plane = (self.width * self.height) as usize;
        let start = out.len();
        out.resize(start + 3 * plane, 0.0);
        let (r, rest) = out[start..].split_at_mut(plane);
        let (g, b) = rest.split_at_mut(plane);
        for (i, p) in image.pixels().enumerate() {
            r[i] = self.table[0][usize::from(p.0[0])];
            g[i] = self.table[1][usize::from(p.0[1])];
            b[i] = self.table[2][usize::from(p.0[2])];
        }
        Ok(())
    }

    fn check_resizable(&self, name: &str, image: &RgbImage) -> Result<(), InferError> {
        let (w, h) = image.dimensions();
        if w == 0 || h == 0 {
            return Err(image_err(name, "empty image"));
        }
        let trained = f64::from(self.width) / f64::from(self.height);
        let aspect = f64::from(w) / f64::from(h);
        match self.rule {
            ResizeRule::Stretch => Ok(()),
            ResizeRule::KeepAspect { tolerance } if (aspect / trained - 1.0).abs() <= tolerance => {
                Ok(())
            }
            ResizeRule::Exact => Err(image_err(
                name,
                &format!(
                    "{w}×{h}, the policy takes exactly {}×{} (ResizeRule::Exact)",
                    self.width, self.height
                ),
            )),
            ResizeRule::KeepAspect { tolerance } => Err(image_err(
                name,
                &format!(
                    "{w}×{h} (aspect {aspect:.3}) does not have the trained {}×{} aspect \
                     {trained:.3} within {:.1} %; crop it first, or allow ResizeRule::Stretch",
                    self.width,
                    self.height,
                    tolerance * 100.0
                ),
            )),
        }
    }
}

fn is_gray(image: &RgbImage) -> bool {
    image.pixels().all(|p| p.0[0] == p.0[1] && p.0[1] == p.0[2])
}

fn image_err(name: &str, why: &str) -> InferError {
    InferError::Image {
        name: name.to_owned(),
        why: why.to_owned(),
    }
}

/// Decode an image file into 8-bit RGB (alpha dropped, 16-bit samples scaled), refusing luma
/// (grayscale) files.
pub fn load_rgb(path: &Path) -> Result<RgbImage, InferError> {
    let name = path.display().to_string();
    let decoded = image::ImageReader::open(path)
        .map_err(InferError::io(path))?
        .with_guessed_format()
        .map_err(InferError::io(path))?
        .decode()
        .map_err(|e| image_err(&name, &e.to_string()))?;
    match decoded {
        DynamicImage::ImageLuma8(_)
        | DynamicImage::ImageLumaA8(_)
        | DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA16(_) => Err(image_err(
            &name,
            "grayscale file; the policy needs colour images",
        )),
        other => Ok(other.to_rgb8()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    fn colourful(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            Rgb([(x * 7) as u8, (y * 5) as u8, ((x + y) * 3) as u8])
        })
    }

    #[test]
    fn writes_imagenet_normalized_chw() {
        let prep = ImagePrep::new(4, 2, ImageNormalization::ImageNet, ResizeRule::Exact, false);
        let img = colourful(4, 2);
        let mut out = Vec::new();
        prep.write_chw("current", &img, &mut out).unwrap();
        assert_eq!(out.len(), 3 * 8);
        let p = img.get_pixel(3, 1).0;
        for c in 0..3 {
            let want = (f32::from(p[c]) / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
            assert!((out[c * 8 + 7] - want).abs() < 1e-6);
        }
    }

    #[test]
    fn resize_rule_follows_the_aspect_ratio() {
        let prep = ImagePrep::new(
            456,
            256,
            ImageNormalization::Unit,
            ResizeRule::default(),
            false,
        );
        let mut out = Vec::new();
        // 912×512 has exactly the trained aspect: resized.
        prep.write_chw("current", &colourful(912, 512), &mut out)
            .unwrap();
        assert_eq!(out.len(), 3 * 456 * 256);
        // 640×480 (4:3) is refused by name.
        let err = prep
            .write_chw("goal", &colourful(640, 480), &mut out)
            .unwrap_err();
        assert!(
            err.to_string().contains("goal") && err.to_string().contains("aspect"),
            "{err}"
        );
        let exact = ImagePrep::new(456, 256, ImageNormalization::Unit, ResizeRule::Exact, false);
        assert!(
            exact
                .write_chw("current", &colourful(912, 512), &mut out)
                .is_err()
        );
        let stretch = ImagePrep::new(
            456,
            256,
            ImageNormalization::Unit,
            ResizeRule::Stretch,
            false,
        );
        assert!(
            stretch
                .write_chw("current", &colourful(640, 480), &mut out)
                .is_ok()
        );
    }

    #[test]
    fn grayscale_is_refused_unless_allowed() {
        let gray = RgbImage::from_fn(8, 4, |x, _| Rgb([x as u8 * 9; 3]));
        let prep = ImagePrep::new(8, 4, ImageNormalization::Unit, ResizeRule::Exact, false);
        let err = prep
            .write_chw("current", &gray, &mut Vec::new())
            .unwrap_err();
        assert!(err.to_string().contains("grayscale"), "{err}");
        let lenient = ImagePrep::new(8, 4, ImageNormalization::Unit, ResizeRule::Exact, true);
        assert!(lenient.write_chw("current", &gray, &mut Vec::new()).is_ok());
    }

    #[test]
    fn luma_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gray.png");
        image::GrayImage::from_pixel(8, 4, image::Luma([100]))
            .save(&path)
            .unwrap();
        let err = load_rgb(&path).unwrap_err();
        assert!(err.to_string().contains("grayscale"), "{err}");
        let rgb = dir.path().join("rgb.png");
        colourful(8, 4).save(&rgb).unwrap();
        assert_eq!(load_rgb(&rgb).unwrap().dimensions(), (8, 4));
    }
}
