//! A miniature of the ACT inference path on burn modules: ResNet basic block (conv, frozen-BN
//! affine, ReLU, residual), max-pool, 1×1 projection to tokens, one post-norm transformer
//! encoder layer with burn's fused attention, and the linear action head.

use alloc::vec;
use alloc::vec::Vec;

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::{Device, Tensor, TensorData};

/// Sizes of the miniature.
#[derive(Debug, Clone, Copy)]
pub struct MiniConfig {
    pub channels: usize,
    pub dim: usize,
    pub heads: usize,
    pub chunk: usize,
}

#[derive(Module, Debug)]
pub struct MiniAct {
    stem: Conv2d,
    pool: MaxPool2d,
    conv1: Conv2d,
    conv2: Conv2d,
    proj: Conv2d,
    q: Linear,
    k: Linear,
    v: Linear,
    out: Linear,
    norm1: LayerNorm,
    ff1: Linear,
    ff2: Linear,
    norm2: LayerNorm,
    head: Linear,
    #[module(skip)]
    config: MiniConfig,
}

impl MiniAct {
    pub fn new(config: MiniConfig, device: &Device) -> Self {
        let c = config.channels;
        let d = config.dim;
        let conv3 = || {
            Conv2dConfig::new([c, c], [3, 3])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .with_bias(false)
                .init(device)
        };
        let linear = |i, o| LinearConfig::new(i, o).init(device);
        Self {
            stem: Conv2dConfig::new([3, c], [7, 7])
                .with_stride([2, 2])
                .with_padding(PaddingConfig2d::Explicit(3, 3, 3, 3))
                .init(device),
            pool: MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(),
            conv1: conv3(),
            conv2: conv3(),
            proj: Conv2dConfig::new([c, d], [1, 1]).init(device),
            q: linear(d, d),
            k: linear(d, d),
            v: linear(d, d),
            out: linear(d, d),
            norm1: LayerNormConfig::new(d).init(device),
            ff1: linear(d, 2 * d),
            ff2: linear(2 * d, d),
            norm2: LayerNormConfig::new(d).init(device),
            head: linear(d, 6),
            config,
        }
    }

    /// Images `[B, 3, H, W]` → `[B, chunk, 6]` (the first `chunk` tokens read out).
    pub fn forward(
        &self,
        images: Tensor<4>,
        bn_scale: &Tensor<1>,
        bn_shift: &Tensor<1>,
    ) -> Tensor<3> {
        let c = self.config.channels;
        let affine = |x: Tensor<4>| {
            x * bn_scale.clone().reshape([1, c, 1, 1]) + bn_shift.clone().reshape([1, c, 1, 1])
        };
        let x = self.pool.forward(relu(affine(self.stem.forward(images))));
        let y = relu(affine(self.conv1.forward(x.clone())));
        let x = relu(affine(self.conv2.forward(y)) + x);
        let feats = self.proj.forward(x);
        let [b, d, h, w] = feats.dims();
        let tokens = feats.reshape([b, d, h * w]).swap_dims(1, 2);
        let heads = self.config.heads;
        let split = |t: Tensor<3>| t.reshape([b, h * w, heads, d / heads]).swap_dims(1, 2);
        let ctx = attention(
            split(self.q.forward(tokens.clone())),
            split(self.k.forward(tokens.clone())),
            split(self.v.forward(tokens.clone())),
            None,
            None,
            AttentionModuleOptions::default(),
        )
        .swap_dims(1, 2)
        .reshape([b, h * w, d]);
        let x = self.norm1.forward(tokens + self.out.forward(ctx));
        let x = self
            .norm2
            .forward(x.clone() + self.ff2.forward(relu(self.ff1.forward(x))));
        self.head.forward(x.narrow(1, 0, self.config.chunk))
    }
}

/// Run the miniature once on a deterministic image; returns the chunk, row-major.
pub fn run_once(device: &Device) -> Vec<f32> {
    let config = MiniConfig {
        channels: 8,
        dim: 16,
        heads: 2,
        chunk: 4,
    };
    let model = MiniAct::new(config, device);
    let (h, w) = (32, 48);
    let values: Vec<f32> = (0..3 * h * w)
        .map(|i| ((i * 37) % 255) as f32 / 255.0)
        .collect();
    let images = Tensor::<4>::from_data(TensorData::new(values, [1, 3, h, w]), device);
    let scale = Tensor::<1>::from_data(TensorData::new(vec![0.9f32; 8], [8]), device);
    let shift = Tensor::<1>::from_data(TensorData::new(vec![0.05f32; 8], [8]), device);
    model
        .forward(images, &scale, &shift)
        .into_data()
        .try_into_vec::<f32>()
        .unwrap_or_default()
}
