//! `DiffusionConditionalResidualBlock1d`: two conv blocks with FiLM conditioning in between.

use burn::nn::activation::Mish;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;

use super::conv_block::Conv1dBlock;
use super::temporal_conv::conv1d_forward;

/// `out = conv2(FiLM(conv1(x), cond)) + residual(x)`, where FiLM is `scale · h + bias` (or
/// `h + bias` without scale modulation) and `[scale, bias] = Linear(Mish(cond))`.
#[derive(Module, Debug)]
pub struct ConditionalResidualBlock1d {
    /// `conv1`.
    pub conv1: Conv1dBlock,
    /// `cond_encoder.1` (after a Mish).
    pub cond_encoder: Linear,
    /// `conv2`.
    pub conv2: Conv1dBlock,
    /// `residual_conv`: a 1×1 conv when the width changes, else identity.
    pub residual_conv: Option<Conv1d>,
    mish: Mish,
    /// Output channels.
    pub channels_out: usize,
    /// Whether FiLM also scales.
    pub use_film_scale_modulation: bool,
}

/// Sizes of one residual block.
#[derive(Debug, Clone, Copy)]
pub struct ResBlockSpec {
    /// Input channels.
    pub channels_in: usize,
    /// Output channels.
    pub channels_out: usize,
    /// Width of the FiLM conditioning vector.
    pub cond_dim: usize,
    /// Temporal kernel size.
    pub kernel_size: usize,
    /// GroupNorm groups.
    pub n_groups: usize,
    /// FiLM scale as well as bias.
    pub use_film_scale_modulation: bool,
}

impl ConditionalResidualBlock1d {
    /// A freshly initialized block.
    pub fn new(spec: ResBlockSpec, device: &Device) -> Self {
        let ResBlockSpec {
            channels_in: cin,
            channels_out: cout,
            ..
        } = spec;
        let cond_channels = if spec.use_film_scale_modulation {
            cout * 2
        } else {
            cout
        };
        Self {
            conv1: Conv1dBlock::new(cin, cout, spec.kernel_size, spec.n_groups, device),
            cond_encoder: LinearConfig::new(spec.cond_dim, cond_channels).init(device),
            conv2: Conv1dBlock::new(cout, cout, spec.kernel_size, spec.n_groups, device),
            residual_conv: (cin != cout).then(|| Conv1dConfig::new(cin, cout, 1).init(device)),
            mish: Mish::new(),
            channels_out: cout,
            use_film_scale_modulation: spec.use_film_scale_modulation,
        }
    }

    /// `x: [B, C_in, T]`, `cond: [B, cond_dim]` → `[B, C_out, T]`.
    pub fn forward(&self, x: Tensor<3>, cond: Tensor<2>) -> Tensor<3> {
        let out = self.conv1.forward(x.clone());
        let embed: Tensor<3> = self
            .cond_encoder
            .forward(self.mish.forward(cond))
            .unsqueeze_dim(2);
        let out = if self.use_film_scale_modulation {
            let c = self.channels_out;
            let scale = embed.clone().narrow(1, 0, c);
            let bias = embed.narrow(1, c, c);
            scale * out + bias
        } else {
            out + embed
        };
        let out = self.conv2.forward(out);
        let residual = match &self.residual_conv {
            Some(conv) => conv1d_forward(conv, x),
            None => x,
        };
        out + residual
    }
}
