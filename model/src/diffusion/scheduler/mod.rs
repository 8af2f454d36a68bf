//! Noise schedules and samplers, ported from diffusers 0.42 (`DDPMScheduler`, `DDIMScheduler`)
//! as LeRobot 0.4.4 configures them: "leading" timestep spacing, `steps_offset = 0`, DDPM
//! `variance_type = "fixed_small"`, DDIM `set_alpha_to_one = True` and η = 0.
//!
//! The per-step coefficients are host `f32` scalars computed with the same operation order as
//! diffusers' 0-d float32 tensors, so the only rounding differences left are in the tensor ops.

mod ddim;
mod ddpm;
mod schedule;

pub use ddim::Ddim;
pub use ddpm::Ddpm;
pub use schedule::{NoiseSchedule, leading_timesteps, squaredcos_cap_v2_betas};

use crate::math;
use burn::prelude::*;

use super::config::{DiffusionConfig, NoiseSchedulerKind, PredictionType};

/// What the sampler needs to turn a U-Net output into a clean-sample estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRule {
    /// What the U-Net predicts.
    pub prediction_type: PredictionType,
    /// Clip range of the predicted clean sample, `None` for no clipping.
    pub clip_range: Option<f32>,
}

impl StepRule {
    /// The rule the config asks for.
    pub fn from_config(config: &DiffusionConfig) -> Self {
        Self {
            prediction_type: config.prediction_type,
            clip_range: config
                .clip_sample
                .then_some(config.clip_sample_range as f32),
        }
    }

    /// `(x̂₀, ε̂)` from the model output at a step whose cumulative ᾱ is `alpha_prod_t`.
    pub(crate) fn split(
        &self,
        model_output: Tensor<3>,
        sample: Tensor<3>,
        alpha_prod_t: f32,
    ) -> (Tensor<3>, Tensor<3>) {
        let beta_prod_t = 1.0 - alpha_prod_t;
        let (x0, eps) = match self.prediction_type {
            PredictionType::Epsilon => {
                let x0 = (sample - model_output.clone().mul_scalar(math::sqrtf(beta_prod_t)))
                    .div_scalar(math::sqrtf(alpha_prod_t));
                (x0, model_output)
            }
            PredictionType::Sample => {
                let eps = (sample - model_output.clone().mul_scalar(math::sqrtf(alpha_prod_t)))
                    .div_scalar(math::sqrtf(beta_prod_t));
                (model_output, eps)
            }
        };
        let x0 = match self.clip_range {
            Some(r) => x0.clamp(-r, r),
            None => x0,
        };
        (x0, eps)
    }
}

/// The sampler `conditional_sample` runs, with its timesteps already set.
#[derive(Debug, Clone)]
pub enum Sampler {
    /// Stochastic DDPM.
    Ddpm(Ddpm),
    /// Deterministic DDIM.
    Ddim(Ddim),
}

impl Sampler {
    /// The sampler of `config`, set to `config.inference_steps()` steps.
    ///
    /// The config must have passed [`DiffusionConfig::validate`].
    pub fn from_config(config: &DiffusionConfig) -> Self {
        let schedule = NoiseSchedule::from_config(config);
        let rule = StepRule::from_config(config);
        let steps = config.inference_steps();
        match config.noise_scheduler_type {
            NoiseSchedulerKind::Ddpm => Self::Ddpm(Ddpm::new(schedule, rule, steps)),
            NoiseSchedulerKind::Ddim => Self::Ddim(Ddim::new(schedule, rule, steps)),
        }
    }

    /// Timesteps visited, from noisiest to cleanest.
    pub fn timesteps(&self) -> &[usize] {
        match self {
            Self::Ddpm(s) => s.timesteps(),
            Self::Ddim(s) => s.timesteps(),
        }
    }

    /// Whether `step` draws fresh noise (DDPM) or is deterministic (DDIM, η = 0).
    pub fn is_stochastic(&self) -> bool {
        matches!(self, Self::Ddpm(_))
    }

    /// One reverse step `x_t → x_{t-k}`. `variance_noise` is only called by DDPM (and only for
    /// `t > 0`) and must return standard-normal noise of the sample's shape.
    pub fn step(
        &self,
        model_output: Tensor<3>,
        timestep: usize,
        sample: Tensor<3>,
        variance_noise: &mut dyn FnMut() -> Tensor<3>,
    ) -> Tensor<3> {
        match self {
            Self::Ddpm(s) => s.step(model_output, timestep, sample, variance_noise),
            Self::Ddim(s) => s.step(model_output, timestep, sample),
        }
    }
}
