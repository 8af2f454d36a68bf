//! β / ᾱ tables and the forward (noising) process shared by DDPM and DDIM.

use alloc::vec;
use alloc::vec::Vec;

use burn::prelude::*;

use crate::diffusion::config::{BetaSchedule, DiffusionConfig};
use crate::math;

/// diffusers' cap on β, which keeps the last cosine step finite.
const MAX_BETA: f64 = 0.999;

/// Glide's cosine `ᾱ(t)` at a fraction `t ∈ [0, 1]` of the schedule, in f64 like Python's `math`.
fn cosine_alpha_bar(t: f64) -> f64 {
    let c = math::cos((t + 0.008) / 1.008 * core::f64::consts::PI / 2.0);
    c * c
}

/// `betas_for_alpha_bar(n)` of diffusers: `βᵢ = min(1 − ᾱ((i+1)/n) / ᾱ(i/n), 0.999)` computed in
/// f64, then stored as f32.
pub fn squaredcos_cap_v2_betas(num_train_timesteps: usize) -> Vec<f32> {
    let n = num_train_timesteps as f64;
    (0..num_train_timesteps)
        .map(|i| {
            let t1 = i as f64 / n;
            let t2 = (i + 1) as f64 / n;
            (1.0 - cosine_alpha_bar(t2) / cosine_alpha_bar(t1)).min(MAX_BETA) as f32
        })
        .collect()
}

/// `torch.linspace(start, end, n, dtype=float32)`: torch computes the step in the output dtype
/// and fills the two halves from each end.
fn linear_betas(start: f64, end: f64, n: usize) -> Vec<f32> {
    if n == 1 {
        return vec![start as f32];
    }
    let (start, end) = (start as f32, end as f32);
    let step = (end - start) / (n - 1) as f32;
    let half = n / 2;
    (0..n)
        .map(|i| {
            if i < half {
                start + step * i as f32
            } else {
                end - step * (n - 1 - i) as f32
            }
        })
        .collect()
}

/// "leading" spacing: `arange(n) * (T // n)`, reversed, plus `steps_offset` (0 in LeRobot).
pub fn leading_timesteps(num_train_timesteps: usize, num_inference_steps: usize) -> Vec<usize> {
    let ratio = num_train_timesteps / num_inference_steps.max(1);
    (0..num_inference_steps).rev().map(|i| i * ratio).collect()
}

/// The β schedule and its cumulative products, all f32 as in diffusers.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseSchedule {
    /// βₜ.
    pub betas: Vec<f32>,
    /// αₜ = 1 − βₜ.
    pub alphas: Vec<f32>,
    /// ᾱₜ = ∏_{s ≤ t} α_s, accumulated in f32 in order (`torch.cumprod` on f32).
    pub alphas_cumprod: Vec<f32>,
}

impl NoiseSchedule {
    /// The schedule from explicit β values.
    pub fn from_betas(betas: Vec<f32>) -> Self {
        let alphas: Vec<f32> = betas.iter().map(|b| 1.0 - b).collect();
        let alphas_cumprod = alphas
            .iter()
            .scan(1.0_f32, |acc, &a| {
                *acc *= a;
                Some(*acc)
            })
            .collect();
        Self {
            betas,
            alphas,
            alphas_cumprod,
        }
    }

    /// The schedule `config` asks for.
    pub fn from_config(config: &DiffusionConfig) -> Self {
        let n = config.num_train_timesteps;
        let betas = match config.beta_schedule {
            BetaSchedule::SquaredcosCapV2 => squaredcos_cap_v2_betas(n),
            BetaSchedule::Linear => linear_betas(config.beta_start, config.beta_end, n),
        };
        Self::from_betas(betas)
    }

    /// Number of training timesteps.
    pub fn len(&self) -> usize {
        self.betas.len()
    }

    /// Whether the schedule is empty (never for a validated config).
    pub fn is_empty(&self) -> bool {
        self.betas.is_empty()
    }

    /// The forward process `√ᾱₜ·x₀ + √(1−ᾱₜ)·ε` with one timestep per batch item
    /// (`add_noise` of diffusers). `timesteps.len()` must equal the batch size and every
    /// timestep must be `< len()`.
    pub fn add_noise(
        &self,
        original: Tensor<3>,
        noise: Tensor<3>,
        timesteps: &[usize],
    ) -> Tensor<3> {
        let device = original.device();
        let batch = timesteps.len();
        let coefficient = |f: &dyn Fn(f32) -> f32| {
            let values: Vec<f32> = timesteps
                .iter()
                .map(|&t| f(self.alphas_cumprod[t]))
                .collect();
            Tensor::<1>::from_data(TensorData::new(values, [batch]), &device).reshape([batch, 1, 1])
        };
        let signal = coefficient(&math::sqrtf);
        let spread = coefficient(&|a| math::sqrtf(1.0 - a));
        original * signal + noise * spread
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leading_spacing_matches_diffusers() {
        // 100 // 16 = 6: diffusers gives [90, 84, ..., 6, 0].
        let ts = leading_timesteps(100, 16);
        assert_eq!(ts.len(), 16);
        assert_eq!(ts[0], 90);
        assert_eq!(ts[15], 0);
        assert!(ts.windows(2).all(|w| w[0] - w[1] == 6));
        assert_eq!(leading_timesteps(50, 16)[0], 45);
    }

    #[test]
    fn cosine_betas_are_capped_and_increasing() {
        let betas = squaredcos_cap_v2_betas(100);
        assert_eq!(betas.len(), 100);
        assert!((betas[99] - 0.999).abs() < 1e-7, "last β is capped");
        assert!(betas.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn linear_betas_hit_both_ends() {
        let betas = linear_betas(1e-4, 0.02, 100);
        assert_eq!(betas[0], 1e-4_f32);
        assert_eq!(betas[99], 0.02_f32);
    }
}
