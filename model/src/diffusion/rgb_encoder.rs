//! `DiffusionRgbEncoder`: optional crop → ResNet-18 (GroupNorm) trunk → SpatialSoftmax →
//! flatten → Linear(2K, 2K) → ReLU.
//!
//! Images arrive already normalized (LeRobot 0.4 normalizes in its processor, outside the
//! network); apply [`crate::resnet::imagenet_normalize`] (or the dataset statistics) first.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

use super::spatial_softmax::SpatialSoftmax;
use crate::resnet::{NormKind, RESNET18_OUT_CHANNELS, ResNet18, ResNetConfig};

/// ImageNet mean/std normalization ([`crate::resnet::imagenet_normalize`]) of stacked
/// `[B, S, N, 3, H, W]` observation images in `[0, 1]`. LeRobot 0.4 applies its image
/// normalization in the processor, outside the network, so this is a separate explicit step.
pub fn imagenet_normalize_stacked(images: Tensor<6>) -> Tensor<6> {
    let dims = images.dims();
    let [b, s, n, c, h, w] = dims;
    crate::resnet::imagenet_normalize(images.reshape([b * s * n, c, h, w])).reshape(dims)
}

/// `(H, W)` of the ResNet-18 layer4 map for an `H × W` input: five stride-2 stages (stem conv,
/// max-pool, layer2..4), each `⌈x / 2⌉` with the trunk's paddings.
pub fn resnet18_feature_hw([h, w]: [usize; 2]) -> [usize; 2] {
    let halve5 = |x: usize| (0..5).fold(x, |x, _| x.div_ceil(2));
    [halve5(h), halve5(w)]
}

/// Where to crop, when the config has a `crop_shape`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Crop {
    /// torchvision `CenterCrop` (always used in eval).
    Center,
    /// A crop whose top-left corner is `(top, left)`; torchvision's `RandomCrop` draws
    /// `top ∈ [0, H − h]`, `left ∈ [0, W − w]` uniformly, one offset per call (per batch).
    At {
        /// First row.
        top: usize,
        /// First column.
        left: usize,
    },
}

/// Python's `round(x / 2)` for an integer `x` (round half to even), as torchvision's
/// `CenterCrop` offset `int(round((H − h) / 2.0))`.
fn center_offset(excess: usize) -> usize {
    let half = excess / 2;
    if excess % 2 == 1 && half % 2 == 1 {
        half + 1
    } else {
        half
    }
}

/// One image encoder.
#[derive(Module, Debug)]
pub struct RgbEncoder {
    /// `backbone.*`: torchvision ResNet-18 up to layer4, GroupNorm(C/16).
    pub backbone: ResNet18,
    /// `pool.*`.
    pub pool: SpatialSoftmax,
    /// `out`: Linear(2K, 2K).
    pub out: Linear,
    /// `(h, w)` crop, if any.
    pub crop_shape: Option<[usize; 2]>,
}

impl RgbEncoder {
    /// A fresh encoder for images whose `(H, W)` after the optional crop is `input_hw`.
    pub fn new(
        input_hw: [usize; 2],
        crop_shape: Option<[usize; 2]>,
        num_keypoints: usize,
        device: &Device,
    ) -> Self {
        let feature_hw = resnet18_feature_hw(input_hw);
        let feature_dim = 2 * num_keypoints;
        Self {
            backbone: ResNetConfig::new(NormKind::GroupNorm).init(device),
            pool: SpatialSoftmax::new(RESNET18_OUT_CHANNELS, feature_hw, num_keypoints, device),
            out: LinearConfig::new(feature_dim, feature_dim).init(device),
            crop_shape,
        }
    }

    /// Width of the output feature, `2K`.
    pub fn feature_dim(&self) -> usize {
        2 * self.pool.num_keypoints
    }

    /// Crop `[N, C, H, W]` images to `crop_shape` (no-op without one). Offsets past the image
    /// are clamped so the crop stays inside it.
    pub fn crop(&self, images: Tensor<4>, crop: Crop) -> Tensor<4> {
        let Some([ch, cw]) = self.crop_shape else {
            return images;
        };
        let [_, _, h, w] = images.dims();
        let (top, left) = match crop {
            Crop::Center => (
                center_offset(h.saturating_sub(ch)),
                center_offset(w.saturating_sub(cw)),
            ),
            Crop::At { top, left } => (
                top.min(h.saturating_sub(ch)),
                left.min(w.saturating_sub(cw)),
            ),
        };
        images.narrow(2, top, ch.min(h)).narrow(3, left, cw.min(w))
    }

    /// `[N, 3, H, W]` normalized images → `[N, 2K]` features.
    pub fn forward(&self, images: Tensor<4>, crop: Crop) -> Tensor<2> {
        let x = self.crop(images, crop);
        let keypoints = self.pool.forward(self.backbone.forward(x));
        let [n, k, two] = keypoints.dims();
        relu(self.out.forward(keypoints.reshape([n, k * two])))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn feature_map_of_the_epic_frame() {
        assert_eq!(resnet18_feature_hw([256, 456]), [8, 15]);
        assert_eq!(resnet18_feature_hw([84, 84]), [3, 3]);
    }

    #[test]
    fn stacked_normalization_is_per_channel() {
        let device = Device::flex();
        let mean = crate::resnet::IMAGENET_MEAN;
        let std = crate::resnet::IMAGENET_STD;
        // [1, 1, 2, 3, 1, 1]: camera 0 at the mean, camera 1 at mean + std.
        let values: Vec<f32> = mean
            .iter()
            .chain(&mean)
            .zip([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])
            .enumerate()
            .map(|(i, (m, k))| m + k * std[i % 3])
            .collect();
        let x = Tensor::<6>::from_data(TensorData::new(values, [1, 1, 2, 3, 1, 1]), &device);
        let out = imagenet_normalize_stacked(x)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for (o, want) in out.iter().zip([0.0, 0.0, 0.0, 1.0, 1.0, 1.0]) {
            assert!((o - want).abs() < 1e-6, "{out:?}");
        }
    }

    #[test]
    fn center_offset_rounds_half_to_even() {
        // Python: round(0.5) = 0, round(1.5) = 2, round(2.5) = 2, round(3.5) = 4.
        assert_eq!(
            [0, 1, 2, 3, 4, 5, 6, 7].map(center_offset),
            [0, 0, 1, 2, 2, 2, 3, 4]
        );
    }
}
