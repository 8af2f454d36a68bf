//! `DiffusionConditionalUnet1d`: a 1-D temporal U-Net over the action trajectory, FiLM-conditioned
//! on `[step embedding, global conditioning]` in every residual block.

use alloc::vec;
use alloc::vec::Vec;

use burn::nn::PaddingConfig1d;
use burn::nn::conv::{Conv1d, Conv1dConfig, ConvTranspose1d, ConvTranspose1dConfig};
use burn::prelude::*;

use super::config::{DiffusionConfig, FINAL_BLOCK_GROUPS};
use super::conv_block::Conv1dBlock;
use super::resblock::{ConditionalResidualBlock1d, ResBlockSpec};
use super::step_embedding::StepEncoder;
use super::temporal_conv::{conv_transpose1d_gemm, conv1d_forward};

/// One encoder level: two residual blocks, then a stride-2 conv except at the deepest level.
#[derive(Module, Debug)]
pub struct DownLevel {
    /// `down_modules.i.0`.
    pub block1: ConditionalResidualBlock1d,
    /// `down_modules.i.1`.
    pub block2: ConditionalResidualBlock1d,
    /// `down_modules.i.2`: Conv1d(c, c, 3, stride 2, padding 1), absent at the last level.
    pub downsample: Option<Conv1d>,
}

/// One decoder level: two residual blocks over `[x, skip]`, then ConvTranspose1d(c, c, 4, 2, 1).
///
/// LeRobot's `is_last` test for the decoder compares against `len(in_out) - 1` while the decoder
/// has only `len(in_out) - 1` levels, so every decoder level up-samples.
#[derive(Module, Debug)]
pub struct UpLevel {
    /// `up_modules.i.0`.
    pub block1: ConditionalResidualBlock1d,
    /// `up_modules.i.1`.
    pub block2: ConditionalResidualBlock1d,
    /// `up_modules.i.2`.
    pub upsample: ConvTranspose1d,
}

/// The conditional U-Net.
#[derive(Module, Debug)]
pub struct ConditionalUnet1d {
    /// `diffusion_step_encoder`.
    pub step_encoder: StepEncoder,
    /// `down_modules`.
    pub down: Vec<DownLevel>,
    /// `mid_modules`.
    pub mid: Vec<ConditionalResidualBlock1d>,
    /// `up_modules`.
    pub up: Vec<UpLevel>,
    /// `final_conv.0` (always 8 groups, as in LeRobot).
    pub final_block: Conv1dBlock,
    /// `final_conv.1`: 1×1 conv back to the action width.
    pub final_conv: Conv1d,
}

impl ConditionalUnet1d {
    /// A freshly initialized U-Net for `config` (which must have passed `validate`), conditioned
    /// on a `global_cond_dim`-wide vector.
    pub fn new(config: &DiffusionConfig, global_cond_dim: usize, device: &Device) -> Self {
        let dims = &config.down_dims;
        let spec = |channels_in, channels_out| ResBlockSpec {
            channels_in,
            channels_out,
            cond_dim: config.diffusion_step_embed_dim + global_cond_dim,
            kernel_size: config.kernel_size,
            n_groups: config.n_groups,
            use_film_scale_modulation: config.use_film_scale_modulation,
        };
        let block = |cin, cout| ConditionalResidualBlock1d::new(spec(cin, cout), device);
        let widths_in = core::iter::once(config.action_dim).chain(dims.iter().copied());
        let in_out: Vec<(usize, usize)> = widths_in.zip(dims.iter().copied()).collect();

        let down = in_out
            .iter()
            .enumerate()
            .map(|(i, &(cin, cout))| DownLevel {
                block1: block(cin, cout),
                block2: block(cout, cout),
                downsample: (i + 1 < in_out.len()).then(|| {
                    Conv1dConfig::new(cout, cout, 3)
                        .with_stride(2)
                        .with_padding(PaddingConfig1d::Explicit(1, 1))
                        .init(device)
                }),
            })
            .collect();
        let deepest = dims[dims.len() - 1];
        let mid = vec![block(deepest, deepest), block(deepest, deepest)];
        let up = in_out[1..]
            .iter()
            .rev()
            .map(|&(cout, cin)| UpLevel {
                block1: block(cin * 2, cout),
                block2: block(cout, cout),
                upsample: ConvTranspose1dConfig::new([cout, cout], 4)
                    .with_stride(2)
                    .with_padding(1)
                    .init(device),
            })
            .collect();
        Self {
            step_encoder: StepEncoder::new(config.diffusion_step_embed_dim, device),
            down,
            mid,
            up,
            final_block: Conv1dBlock::new(
                dims[0],
                dims[0],
                config.kernel_size,
                FINAL_BLOCK_GROUPS,
                device,
            ),
            final_conv: Conv1dConfig::new(dims[0], config.action_dim, 1).init(device),
        }
    }

    /// The U-Net's prediction for the noisy trajectory `x: [B, T, action_dim]` at one diffusion
    /// timestep per batch item, conditioned on `global_cond: [B, global_cond_dim]`.
    pub fn forward(&self, x: Tensor<3>, timesteps: &[usize], global_cond: Tensor<2>) -> Tensor<3> {
        let device = x.device();
        let step = self.step_encoder.forward(timesteps, &device);
        let cond = Tensor::cat(vec![step, global_cond], 1);
        let mut x = x.swap_dims(1, 2);

        let mut skips = Vec::with_capacity(self.down.len());
        for level in &self.down {
            x = level.block1.forward(x, cond.clone());
            x = level.block2.forward(x, cond.clone());
            skips.push(x.clone());
            if let Some(down) = &level.downsample {
                x = conv1d_forward(down, x);
            }
        }
        for block in &self.mid {
            x = block.forward(x, cond.clone());
        }
        // Deepest skip first; the shallowest one is never used (LeRobot pops one per decoder
        // level and there is one level fewer than in the encoder).
        for (level, skip) in self.up.iter().zip(skips.into_iter().rev()) {
            x = Tensor::cat(vec![x, skip], 1);
            x = level.block1.forward(x, cond.clone());
            x = level.block2.forward(x, cond.clone());
            x = conv_transpose1d_gemm(&level.upsample, x);
        }
        let x = conv1d_forward(&self.final_conv, self.final_block.forward(x));
        x.swap_dims(1, 2)
    }
}
