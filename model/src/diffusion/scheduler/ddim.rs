//! DDIM (η = 0): the deterministic sampler LeRobot uses with `noise_scheduler_type = "DDIM"`.

use crate::math;
use alloc::vec::Vec;

use burn::prelude::*;

use super::{NoiseSchedule, StepRule, leading_timesteps};

/// diffusers' `DDIMScheduler` after `set_timesteps(n)`, `set_alpha_to_one = True`, η = 0.
#[derive(Debug, Clone)]
pub struct Ddim {
    schedule: NoiseSchedule,
    rule: StepRule,
    timesteps: Vec<usize>,
    /// `T // n`: DDIM's previous timestep is always `t − stride`, even off the grid.
    stride: usize,
}

impl Ddim {
    /// A sampler over `num_inference_steps` "leading" timesteps (`1 ≤ n ≤ schedule.len()`).
    pub fn new(schedule: NoiseSchedule, rule: StepRule, num_inference_steps: usize) -> Self {
        let steps = num_inference_steps.max(1);
        let timesteps = leading_timesteps(schedule.len(), steps);
        let stride = schedule.len() / steps;
        Self {
            schedule,
            rule,
            timesteps,
            stride,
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

    /// ᾱ of the step after `timestep`; 1 past the end (`set_alpha_to_one`).
    fn alpha_prod_prev(&self, timestep: usize) -> f32 {
        timestep
            .checked_sub(self.stride)
            .map_or(1.0, |prev| self.schedule.alphas_cumprod[prev])
    }

    /// `x_t → x_{t−stride}`: `√ᾱ_prev · x̂₀ + √(1 − ᾱ_prev) · ε̂`.
    pub fn step(&self, model_output: Tensor<3>, timestep: usize, sample: Tensor<3>) -> Tensor<3> {
        let alpha_prod_t = self.schedule.alphas_cumprod[timestep];
        let alpha_prod_prev = self.alpha_prod_prev(timestep);
        let (x0, eps) = self.rule.split(model_output, sample, alpha_prod_t);
        // η = 0, so σₜ = 0 and the direction term is √(1 − ᾱ_prev − 0).
        let direction = eps.mul_scalar(math::sqrtf(1.0 - alpha_prod_prev));
        x0.mul_scalar(math::sqrtf(alpha_prod_prev)) + direction
    }
}
