//! `DiffusionConv1dBlock`: Conv1d (same padding) → GroupNorm → Mish.

use burn::nn::activation::Mish;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{GroupNorm, GroupNormConfig, PaddingConfig1d};
use burn::prelude::*;

use super::temporal_conv::conv1d_forward;

/// Conv1d(k, padding k/2) → GroupNorm(groups, eps 1e-5) → Mish.
#[derive(Module, Debug)]
pub struct Conv1dBlock {
    /// `block.0`.
    pub conv: Conv1d,
    /// `block.1`.
    pub norm: GroupNorm,
    mish: Mish,
}

impl Conv1dBlock {
    /// A fresh block; `channels_out` must be divisible by `groups`.
    pub fn new(
        channels_in: usize,
        channels_out: usize,
        kernel_size: usize,
        groups: usize,
        device: &Device,
    ) -> Self {
        let pad = kernel_size / 2;
        Self {
            conv: Conv1dConfig::new(channels_in, channels_out, kernel_size)
                .with_padding(PaddingConfig1d::Explicit(pad, pad))
                .init(device),
            norm: GroupNormConfig::new(groups, channels_out).init(device),
            mish: Mish::new(),
        }
    }

    /// `[B, C_in, T] → [B, C_out, T]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.mish
            .forward(self.norm.forward(conv1d_forward(&self.conv, x)))
    }
}
