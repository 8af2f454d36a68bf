//! The torchvision ResNet-18 trunk: `conv1 7×7/2 → norm → ReLU → max-pool 3×3/2 → layer1..4`,
//! returning the layer4 feature map `[B, 512, ⌈H/32⌉, ⌈W/32⌉]` (no average pool, no `fc`).
//!
//! Field names follow torchvision (`conv1`, `bn1`, `layer1.0.conv1`, `layer2.0.downsample`, ...)
//! so checkpoint keys map one to one. The norm layer is chosen by [`NormKind`]:
//! [`NormKind::FrozenBatchNorm`] for ACT (torchvision's `FrozenBatchNorm2d`: fixed statistics,
//! folded into one per-channel affine at forward time), [`NormKind::GroupNorm`] for Diffusion
//! Policy (`C/16` groups, as LeRobot's `use_group_norm`).
//!
//! Images go in already normalized; see [`imagenet_normalize`] for the ImageNet mean/std step.

use alloc::vec;
use alloc::vec::Vec;

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{GroupNorm, GroupNormConfig, Initializer, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::ops;
use crate::ops::conv::ConvAffine;

/// Epsilon of every norm in the trunk (torchvision and LeRobot both use 1e-5).
pub const NORM_EPS: f64 = 1e-5;

/// ImageNet per-channel mean (RGB), as torchvision's pretrained weights expect.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet per-channel standard deviation (RGB).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Channels out of layer4, i.e. of [`ResNet18::forward`].
pub const RESNET18_OUT_CHANNELS: usize = 512;

/// `(x - mean) / std` per RGB channel on `[B, 3, H, W]` images in `[0, 1]`.
///
/// The official ZeroMimic policy does this inside the network; LeRobot 0.4 does it in its
/// processor pipeline, outside the network. Our networks follow LeRobot (so the raw network can
/// be compared with the peer), and callers apply this step explicitly before the forward pass.
pub fn imagenet_normalize(images: Tensor<4>) -> Tensor<4> {
    let device = images.device();
    let per_channel =
        |v: [f32; 3]| Tensor::<4>::from_data(TensorData::new(v.to_vec(), [1, 3, 1, 1]), &device);
    (images - per_channel(IMAGENET_MEAN)) / per_channel(IMAGENET_STD)
}

/// Which normalization layer follows each convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum NormKind {
    /// torchvision `FrozenBatchNorm2d`: fixed weight, bias, running mean and variance (ACT).
    #[default]
    FrozenBatchNorm,
    /// `GroupNorm(C / 16, C)` with affine weight and bias (Diffusion Policy).
    GroupNorm,
}

/// How to build a [`ResNet18`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct ResNetConfig {
    /// The norm after each convolution.
    #[serde(default)]
    pub norm: NormKind,
}

impl ResNetConfig {
    /// A trunk with the given norm.
    pub fn new(norm: NormKind) -> Self {
        Self { norm }
    }

    /// Build the trunk with torchvision's initialization (Kaiming-normal fan-out convolutions,
    /// unit norm scales, zero shifts; frozen statistics mean 0, variance 1).
    pub fn init(&self, device: &Device) -> ResNet18 {
        let stage = |c_in, c_out, stride| {
            vec![
                BasicBlock::new(c_in, c_out, stride, self.norm, device),
                BasicBlock::new(c_out, c_out, 1, self.norm, device),
            ]
        };
        ResNet18 {
            conv1: conv(3, 64, 7, 2, 3, device),
            bn1: Norm2d::new(self.norm, 64, device),
            maxpool: MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(),
            layer1: stage(64, 64, 1),
            layer2: stage(64, 128, 2),
            layer3: stage(128, 256, 2),
            layer4: stage(256, 512, 2),
        }
    }
}

/// A bias-free convolution with torchvision's ResNet initialization.
fn conv(
    c_in: usize,
    c_out: usize,
    kernel: usize,
    stride: usize,
    pad: usize,
    device: &Device,
) -> Conv2d {
    Conv2dConfig::new([c_in, c_out], [kernel, kernel])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
        .with_bias(false)
        .with_initializer(Initializer::KaimingNormal {
            gain: core::f64::consts::SQRT_2,
            fan_out_only: true,
        })
        .init(device)
}

/// The ResNet-18 trunk up to layer4.
#[derive(Module, Debug)]
pub struct ResNet18 {
    /// 7×7 stride-2 stem convolution, 3 → 64.
    pub conv1: Conv2d,
    /// Norm after the stem.
    pub bn1: Norm2d,
    /// 3×3 stride-2 max-pool, padding 1.
    pub maxpool: MaxPool2d,
    /// Two blocks at 64 channels, stride 1.
    pub layer1: Vec<BasicBlock>,
    /// Two blocks at 128 channels, the first with stride 2.
    pub layer2: Vec<BasicBlock>,
    /// Two blocks at 256 channels, the first with stride 2.
    pub layer3: Vec<BasicBlock>,
    /// Two blocks at 512 channels, the first with stride 2.
    pub layer4: Vec<BasicBlock>,
}

impl ResNet18 {
    /// `[B, 3, H, W]` normalized images → layer4 features `[B, 512, ⌈H/32⌉, ⌈W/32⌉]`.
    pub fn forward(&self, images: Tensor<4>) -> Tensor<4> {
        [&self.layer1, &self.layer2, &self.layer3, &self.layer4]
            .into_iter()
            .flatten()
            .fold(self.stem(images), |x, block| block.forward(x))
    }

    /// `maxpool(relu(bn1(conv1(images))))`: [`ops::stem`] with a frozen batch norm.
    pub fn stem(&self, images: Tensor<4>) -> Tensor<4> {
        match &self.bn1 {
            Norm2d::Frozen(bn) => ops::stem::forward(images, &bn.after(&self.conv1), &self.maxpool),
            Norm2d::Group(_) => self.stem_by_layers(images),
        }
    }

    /// The stem layer by layer, on any norm.
    pub fn stem_by_layers(&self, images: Tensor<4>) -> Tensor<4> {
        self.maxpool
            .forward(relu(self.bn1.after(&self.conv1, images)))
    }
}

/// torchvision's `BasicBlock`: two 3×3 convolutions with a residual connection.
#[derive(Module, Debug)]
pub struct BasicBlock {
    /// 3×3 convolution carrying the block's stride.
    pub conv1: Conv2d,
    /// Norm after `conv1`.
    pub bn1: Norm2d,
    /// 3×3 convolution, stride 1.
    pub conv2: Conv2d,
    /// Norm after `conv2`.
    pub bn2: Norm2d,
    /// 1×1 projection of the skip path when the shape changes.
    pub downsample: Option<Downsample>,
}

impl BasicBlock {
    /// A block from `c_in` to `c_out` channels whose first convolution has `stride`, with a
    /// 1×1 downsampling skip when the channels or the size change.
    pub fn new(c_in: usize, c_out: usize, stride: usize, norm: NormKind, device: &Device) -> Self {
        let downsample = (stride != 1 || c_in != c_out).then(|| Downsample {
            conv: conv(c_in, c_out, 1, stride, 0, device),
            norm: Norm2d::new(norm, c_out, device),
        });
        Self {
            conv1: conv(c_in, c_out, 3, stride, 1, device),
            bn1: Norm2d::new(norm, c_out, device),
            conv2: conv(c_out, c_out, 3, 1, 1, device),
            bn2: Norm2d::new(norm, c_out, device),
            downsample,
        }
    }

    /// `relu(bn2(conv2(relu(bn1(conv1(x))))) + skip(x))`: [`ops::basic_block`] with frozen
    /// batch norms.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match self.frozen_convs() {
            Some((conv1, conv2, down)) => {
                ops::basic_block::forward(x, (&conv1, &conv2, down.as_ref()))
            }
            None => self.forward_by_layers(x),
        }
    }

    /// The convolutions with their norms, when every norm of the block is frozen: `conv1`,
    /// `conv2` and the skip's (`None`: the identity).
    pub fn frozen_convs(&self) -> Option<(ConvAffine<'_>, ConvAffine<'_>, Option<ConvAffine<'_>>)> {
        fn frozen<'c>(conv: &'c Conv2d, norm: &Norm2d) -> Option<ConvAffine<'c>> {
            match norm {
                Norm2d::Frozen(bn) => Some(bn.after(conv)),
                Norm2d::Group(_) => None,
            }
        }
        let conv1 = frozen(&self.conv1, &self.bn1)?;
        let conv2 = frozen(&self.conv2, &self.bn2)?;
        let down = match &self.downsample {
            Some(d) => Some(frozen(&d.conv, &d.norm)?),
            None => None,
        };
        Some((conv1, conv2, down))
    }

    /// The block layer by layer, on any norm (what [`BasicBlock::forward`] does with group
    /// norms).
    pub fn forward_by_layers(&self, x: Tensor<4>) -> Tensor<4> {
        let skip = match &self.downsample {
            Some(down) => down.forward(x.clone()),
            None => x.clone(),
        };
        let y = relu(self.bn1.after(&self.conv1, x));
        let y = self.bn2.after(&self.conv2, y);
        relu(y + skip)
    }
}

/// The skip-path projection: torchvision's `downsample.0` (1×1 conv) and `downsample.1` (norm).
#[derive(Module, Debug)]
pub struct Downsample {
    /// 1×1 convolution with the block's stride.
    pub conv: Conv2d,
    /// Norm after it.
    pub norm: Norm2d,
}

impl Downsample {
    /// `norm(conv(x))`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.norm.after(&self.conv, x)
    }
}

/// The norm layer after a convolution.
#[derive(Module, Debug)]
pub enum Norm2d {
    /// Fixed statistics (ACT).
    Frozen(FrozenBatchNorm2d),
    /// Group normalization (Diffusion Policy).
    Group(GroupNorm),
}

impl Norm2d {
    fn new(kind: NormKind, channels: usize, device: &Device) -> Self {
        match kind {
            NormKind::FrozenBatchNorm => Self::Frozen(FrozenBatchNorm2d::new(channels, device)),
            NormKind::GroupNorm => Self::Group(
                GroupNormConfig::new(channels / 16, channels)
                    .with_epsilon(NORM_EPS)
                    .init(device),
            ),
        }
    }

    /// Normalize `[B, C, H, W]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match self {
            Self::Frozen(bn) => bn.forward(x),
            Self::Group(gn) => gn.forward(x),
        }
    }

    /// `self(conv(x))`; a frozen batch norm is folded into the convolution.
    pub fn after(&self, conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
        match self {
            Self::Frozen(bn) => ops::conv::forward_affine(&bn.after(conv), x),
            Self::Group(gn) => gn.forward(ops::conv::forward(conv, x)),
        }
    }
}

/// torchvision's `FrozenBatchNorm2d`: batch norm whose statistics and affine never train.
///
/// All four tensors are stored as parameters (so checkpoints carry them) with gradients off.
#[derive(Module, Debug)]
pub struct FrozenBatchNorm2d {
    /// Per-channel scale γ.
    pub weight: Param<Tensor<1>>,
    /// Per-channel shift β.
    pub bias: Param<Tensor<1>>,
    /// Per-channel mean.
    pub running_mean: Param<Tensor<1>>,
    /// Per-channel variance.
    pub running_var: Param<Tensor<1>>,
}

impl FrozenBatchNorm2d {
    /// Identity statistics: weight 1, bias 0, mean 0, variance 1.
    pub fn new(channels: usize, device: &Device) -> Self {
        let fixed = |value: f32| {
            Param::from_tensor(Tensor::<1>::full([channels], value, device)).set_require_grad(false)
        };
        Self {
            weight: fixed(1.0),
            bias: fixed(0.0),
            running_mean: fixed(0.0),
            running_var: fixed(1.0),
        }
    }

    /// The folded per-channel affine `(scale, shift)` with `y = x·scale + shift`, exactly as
    /// torchvision computes it: `scale = w·rsqrt(var + eps)`, `shift = b − mean·scale`.
    pub fn folded(&self) -> (Tensor<1>, Tensor<1>) {
        let scale = self.weight.val() / (self.running_var.val() + NORM_EPS).sqrt();
        let shift = self.bias.val() - self.running_mean.val() * scale.clone();
        (scale, shift)
    }

    /// `conv` followed by this norm, as one convolution and affine.
    pub fn after<'c>(&self, conv: &'c Conv2d) -> ConvAffine<'c> {
        let (scale, shift) = self.folded();
        ConvAffine { conv, scale, shift }
    }

    /// Normalize `[B, C, H, W]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let (scale, shift) = self.folded();
        let [c] = scale.dims();
        x * scale.reshape([1, c, 1, 1]) + shift.reshape([1, c, 1, 1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_shape_is_a_32th_of_the_input() {
        let device = Device::flex();
        for norm in [NormKind::FrozenBatchNorm, NormKind::GroupNorm] {
            let net = ResNetConfig::new(norm).init(&device);
            let out = net.forward(Tensor::zeros([2, 3, 64, 72], &device));
            assert_eq!(out.dims(), [2, RESNET18_OUT_CHANNELS, 2, 3]);
        }
    }

    #[test]
    fn parameter_count_matches_torchvision() {
        // torchvision resnet18 has 11_689_512 parameters; the fc layer holds 513_000 of them and
        // BatchNorm's 9_600 running statistics are buffers, which FrozenBN stores here.
        let net = ResNetConfig::new(NormKind::FrozenBatchNorm).init(&Device::flex());
        assert_eq!(net.num_params(), 11_689_512 - 513_000 + 9_600);
        let gn = ResNetConfig::new(NormKind::GroupNorm).init(&Device::flex());
        assert_eq!(gn.num_params(), 11_689_512 - 513_000);
    }

    #[test]
    fn frozen_bn_applies_the_folded_affine() {
        let device = Device::flex();
        let mut bn = FrozenBatchNorm2d::new(2, &device);
        let param = |v: [f32; 2]| Param::from_tensor(Tensor::<1>::from_floats(v, &device));
        bn.weight = param([2.0, 0.5]);
        bn.bias = param([1.0, -1.0]);
        bn.running_mean = param([0.5, 0.0]);
        bn.running_var = param([3.0, 0.25]);
        let x = Tensor::<4>::from_floats([[[[1.0]], [[2.0]]]], &device);
        let y = bn.forward(x).into_data().try_into_vec::<f32>().unwrap();
        let want0 = (1.0 - 0.5) / (3.0f32 + 1e-5).sqrt() * 2.0 + 1.0;
        let want1 = 2.0 / (0.25f32 + 1e-5).sqrt() * 0.5 - 1.0;
        assert!(
            (y[0] - want0).abs() < 1e-6 && (y[1] - want1).abs() < 1e-6,
            "{y:?}"
        );
    }

    #[test]
    fn imagenet_normalize_maps_the_mean_to_zero() {
        let device = Device::flex();
        let mean = Tensor::<1>::from_floats(IMAGENET_MEAN, &device).reshape([1, 3, 1, 1]);
        let out = imagenet_normalize(mean.repeat_dim(2, 2));
        let max = out.abs().max().into_scalar::<f32>();
        assert!(max < 1e-6, "{max}");
    }
}
