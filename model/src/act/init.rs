//! Weight initialization matching PyTorch / LeRobot, for training ACT from scratch.
//!
//! burn's `LinearConfig` applies one initializer to weight and bias; PyTorch keeps its default
//! bias init (`U(±1/√fan_in)`) when only the weight is re-initialized, so the weight is replaced
//! after construction here.

use crate::math;
use burn::module::Param;
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::tensor::Device;

/// How a transformer weight matrix is initialized.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WeightInit {
    /// `nn.Linear`'s default: Kaiming-uniform with `a = √5`, i.e. `U(±1/√fan_in)`.
    TorchDefault,
    /// `nn.init.xavier_uniform_` (gain 1), which LeRobot applies to every ≥ 2-D parameter of the
    /// main transformer encoder and decoder (not to the CVAE encoder).
    Xavier,
    /// Xavier-uniform with the given gain.
    XavierGain(f64),
}

impl WeightInit {
    /// The same scheme with a gain (only Xavier takes one).
    pub fn with_gain(self, gain: f64) -> Self {
        match self {
            Self::Xavier | Self::XavierGain(_) => Self::XavierGain(gain),
            Self::TorchDefault => Self::TorchDefault,
        }
    }

    /// The burn initializer.
    pub fn initializer(self) -> Initializer {
        match self {
            Self::TorchDefault => Initializer::KaimingUniform {
                gain: 1.0 / math::sqrt(3.0),
                fan_out_only: false,
            },
            Self::Xavier => Initializer::XavierUniform { gain: 1.0 },
            Self::XavierGain(gain) => Initializer::XavierUniform { gain },
        }
    }
}

/// A `d_in → d_out` linear layer with PyTorch's default bias and `weight` drawn from `weight`.
pub fn linear(d_in: usize, d_out: usize, weight: Initializer, device: &Device) -> Linear {
    let mut layer = LinearConfig::new(d_in, d_out).init(device);
    layer.weight = weight.init_with([d_in, d_out], Some(d_in), Some(d_out), device);
    layer
}

/// The same layer with its bias set to zero (as `nn.MultiheadAttention` does).
pub fn zero_bias(mut layer: Linear) -> Linear {
    layer.bias = layer.bias.map(|b| Param::from_tensor(b.val().zeros_like()));
    layer
}
