//! DDPM ancestral sampling, diffusers' `DDPMScheduler.step` with `variance_type = "fixed_small"`.

use crate::math;
use alloc::vec::Vec;

use burn::prelude::*;

use super::{NoiseSchedule, StepRule, leading_timesteps};

/// diffusers' `DDPMScheduler` after `set_timesteps(n)`.
#[derive(Debug, Clone)]
pub struct Ddpm {
    schedule: NoiseSchedule,
    rule: StepRule,
    timesteps: Vec<usize>,
}

/// The per-step scalars of formula (7) of Ho et al., in diffusers' f32 operation order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DdpmCoefficients {
    /// ᾱₜ.
    pub alpha_prod_t: f32,
    /// Weight of x̂₀ in the posterior mean.
    pub original_coeff: f32,
    /// Weight of xₜ in the posterior mean.
    pub current_coeff: f32,
    /// Posterior standard deviation (0 at t = 0).
    pub std_dev: f32,
}

impl Ddpm {
    /// A sampler over `num_inference_steps` "leading" timesteps (`1 ≤ n ≤ schedule.len()`).
    pub fn new(schedule: NoiseSchedule, rule: StepRule, num_inference_steps: usize) -> Self {
        let timesteps = leading_timesteps(schedule.len(), num_inference_steps.max(1));
        Self {
            schedule,
            rule,
            timesteps,
        }
    }

    /// Timesteps visited, noisiest first.
    pub fn timesteps(&self) -> &[usize] {
        &self.timesteps
    }

    /// The underlying schedule.
    pub fn schedule(&self) -> &NoiseSchedule {
        &self.schedule
    }

    /// The next timestep on the grid after `timestep` (`previous_timestep` of diffusers).
    fn previous(&self, timestep: usize) -> Option<usize> {
        let index = self.timesteps.iter().position(|&t| t == timestep);
        match index {
            Some(i) => self.timesteps.get(i + 1).copied(),
            None => timestep.checked_sub(1),
        }
    }

    /// The scalars of one step from `timestep`.
    pub fn coefficients(&self, timestep: usize) -> DdpmCoefficients {
        let acp = &self.schedule.alphas_cumprod;
        let alpha_prod_t = acp[timestep];
        let alpha_prod_prev = self.previous(timestep).map_or(1.0, |p| acp[p]);
        let beta_prod_t = 1.0 - alpha_prod_t;
        let beta_prod_prev = 1.0 - alpha_prod_prev;
        let current_alpha = alpha_prod_t / alpha_prod_prev;
        let current_beta = 1.0 - current_alpha;
        let variance = (beta_prod_prev / beta_prod_t * current_beta).max(1e-20);
        DdpmCoefficients {
            alpha_prod_t,
            original_coeff: math::sqrtf(alpha_prod_prev) * current_beta / beta_prod_t,
            current_coeff: math::sqrtf(current_alpha) * beta_prod_prev / beta_prod_t,
            std_dev: if timestep > 0 {
                math::sqrtf(variance)
            } else {
                0.0
            },
        }
    }

    /// `x_t → x_prev`: posterior mean plus `σₜ·z` with `z = variance_noise()` for `t > 0`.
    pub fn step(
        &self,
        model_output: Tensor<3>,
        timestep: usize,
        sample: Tensor<3>,
        variance_noise: &mut dyn FnMut() -> Tensor<3>,
    ) -> Tensor<3> {
        let c = self.coefficients(timestep);
        let (x0, _) = self
            .rule
            .split(model_output, sample.clone(), c.alpha_prod_t);
        let mean = x0.mul_scalar(c.original_coeff) + sample.mul_scalar(c.current_coeff);
        if timestep > 0 {
            mean + variance_noise().mul_scalar(c.std_dev)
        } else {
            mean
        }
    }
}
