//! The diffusion-step encoder: a sinusoid (sin and cos **concatenated**, not interleaved) then
//! Linear → Mish → Linear (`DiffusionSinusoidalPosEmb` + `diffusion_step_encoder` of LeRobot).

use crate::math;
use alloc::vec::Vec;

use burn::nn::activation::Mish;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;

/// `[sin(t·f₀), …, sin(t·f_{h−1}), cos(t·f₀), …]` with `fᵢ = exp(−i · ln(10⁴)/(h − 1))`,
/// `h = dim / 2`, for each timestep, row-major `[timesteps.len(), 2h]`.
///
/// torch computes `fᵢ` in f32 from the f32 product `i · (−ln(10⁴)/(h − 1))`, then `t · fᵢ` in
/// f32; this does the same. `dim` must be at least 4.
pub fn sinusoidal_step_embedding(timesteps: &[usize], dim: usize) -> Vec<f32> {
    let half = dim / 2;
    let scale = (math::ln(10_000.0) / (half as f64 - 1.0)) as f32;
    let freqs: Vec<f32> = (0..half).map(|i| math::expf(i as f32 * -scale)).collect();
    let mut out = Vec::with_capacity(timesteps.len() * 2 * half);
    for &t in timesteps {
        let args: Vec<f32> = freqs.iter().map(|f| t as f32 * f).collect();
        out.extend(args.iter().map(|&a| math::sinf(a)));
        out.extend(args.iter().map(|&a| math::cosf(a)));
    }
    out
}

/// Sinusoid → Linear(d, 4d) → Mish → Linear(4d, d).
#[derive(Module, Debug)]
pub struct StepEncoder {
    /// `diffusion_step_encoder.1`.
    pub linear1: Linear,
    /// `diffusion_step_encoder.3`.
    pub linear2: Linear,
    mish: Mish,
    /// Embedding width `d`.
    pub dim: usize,
}

impl StepEncoder {
    /// A freshly initialized encoder of width `dim` (PyTorch's default init distribution).
    pub fn new(dim: usize, device: &Device) -> Self {
        Self {
            linear1: LinearConfig::new(dim, dim * 4).init(device),
            linear2: LinearConfig::new(dim * 4, dim).init(device),
            mish: Mish::new(),
            dim,
        }
    }

    /// `[B, d]` embeddings of one timestep per batch item.
    pub fn forward(&self, timesteps: &[usize], device: &Device) -> Tensor<2> {
        let table = sinusoidal_step_embedding(timesteps, self.dim);
        let width = table.len() / timesteps.len().max(1);
        let emb = Tensor::<2>::from_data(TensorData::new(table, [timesteps.len(), width]), device);
        self.linear2
            .forward(self.mish.forward(self.linear1.forward(emb)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sin_then_cos_concatenated() {
        let e = sinusoidal_step_embedding(&[0, 3], 8);
        assert_eq!(e.len(), 16);
        // t = 0: sin = 0, cos = 1.
        assert_eq!(&e[..8], &[0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
        // t = 3, i = 0 → frequency 1; i = h-1 → 1e-4.
        assert!((e[8] - 3f32.sin()).abs() < 1e-6);
        assert!((e[12] - 3f32.cos()).abs() < 1e-6);
        assert!((e[11] - (3e-4f32).sin()).abs() < 1e-7);
    }
}
