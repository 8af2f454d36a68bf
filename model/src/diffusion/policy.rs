//! `DiffusionModel` of LeRobot: image encoders + conditional U-Net + noise scheduler, with the
//! global conditioning, the sampler loop and the training loss.

use alloc::vec;
use alloc::vec::Vec;

use burn::prelude::*;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::config::{ConfigError, DiffusionConfig, PredictionType};
use super::loss::noise_prediction_loss;
use super::noise::{standard_normal, uniform_timesteps};
use super::rgb_encoder::{Crop, RgbEncoder};
use super::scheduler::{NoiseSchedule, Sampler};
use super::unet::ConditionalUnet1d;

/// What the policy observes, already normalized (state min-max / z-scored, images
/// ImageNet-normalized) and with the observation-history axis.
#[derive(Debug, Clone)]
pub struct DiffusionObservation {
    /// `[B, n_obs_steps, state_dim]`.
    pub state: Tensor<3>,
    /// `[B, n_obs_steps, num_cameras, 3, H, W]`, cameras in config order (ZeroMimic: current,
    /// goal), as LeRobot's stacked `observation.images`.
    pub images: Tensor<6>,
}

/// One training batch.
#[derive(Debug, Clone)]
pub struct DiffusionTrainBatch {
    /// The observation.
    pub observation: DiffusionObservation,
    /// `[B, horizon, action_dim]` normalized actions (DP: min-max to `[-1, 1]`).
    pub action: Tensor<3>,
    /// `[B, horizon]`, true for copy-padded actions past the episode end.
    pub action_is_pad: Option<Tensor<2, Bool>>,
}

/// The randomness of one training step, injectable for tests and parity.
#[derive(Debug, Clone)]
pub struct TrainNoise {
    /// `[B, horizon, action_dim]` standard-normal ε.
    pub noise: Tensor<3>,
    /// One timestep per batch item in `[0, num_train_timesteps)`.
    pub timesteps: Vec<usize>,
    /// One crop per image encoder (ignored without `crop_shape`).
    pub crops: Vec<Crop>,
}

/// The Diffusion Policy network.
#[derive(Module, Debug)]
pub struct DiffusionPolicy {
    /// `diffusion.rgb_encoder` (one, shared) or `diffusion.rgb_encoder.{i}` (one per camera).
    pub rgb_encoders: Vec<RgbEncoder>,
    /// `diffusion.unet`.
    pub unet: ConditionalUnet1d,
    #[module(skip)]
    config: DiffusionConfig,
    #[module(skip)]
    schedule: NoiseSchedule,
    #[module(skip)]
    sampler: Sampler,
}

impl DiffusionPolicy {
    /// A freshly initialized network (PyTorch's default init distributions, torchvision's for the
    /// ResNet) on `device`.
    pub fn new(config: DiffusionConfig, device: &Device) -> Result<Self, ConfigError> {
        config.validate()?;
        let encoders = if config.use_separate_rgb_encoder_per_camera {
            config.num_cameras
        } else {
            1
        };
        let rgb_encoders = (0..encoders)
            .map(|_| {
                RgbEncoder::new(
                    config.encoder_input_hw(),
                    config.crop_shape,
                    config.spatial_softmax_num_keypoints,
                    device,
                )
            })
            .collect();
        let unet = ConditionalUnet1d::new(&config, config.global_cond_dim(), device);
        Ok(Self {
            rgb_encoders,
            unet,
            schedule: NoiseSchedule::from_config(&config),
            sampler: Sampler::from_config(&config),
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DiffusionConfig {
        &self.config
    }

    /// The training noise schedule.
    pub fn schedule(&self) -> &NoiseSchedule {
        &self.schedule
    }

    /// The inference sampler.
    pub fn sampler(&self) -> &Sampler {
        &self.sampler
    }

    /// Image features `[B, S, num_cameras · 2K]`, camera-major within each step (LeRobot's
    /// `"b s (n ...)"`). `crops` has one entry per encoder; missing entries mean center crop.
    pub fn encode_images(&self, images: Tensor<6>, crops: &[Crop]) -> Tensor<3> {
        let [b, s, n, c, h, w] = images.dims();
        let crop_of = |i: usize| crops.get(i).copied().unwrap_or(Crop::Center);
        match self.rgb_encoders.as_slice() {
            [shared] => {
                let flat = images.reshape([b * s * n, c, h, w]);
                let features = shared.forward(flat, crop_of(0));
                let f = features.dims()[1];
                features.reshape([b, s, n * f])
            }
            encoders => {
                let per_camera: Vec<Tensor<2>> = encoders
                    .iter()
                    .enumerate()
                    .map(|(i, encoder)| {
                        let camera = images.clone().narrow(2, i, 1).reshape([b * s, c, h, w]);
                        encoder.forward(camera, crop_of(i))
                    })
                    .collect();
                let features = Tensor::cat(per_camera, 1);
                let width = features.dims()[1];
                features.reshape([b, s, width])
            }
        }
    }

    /// `[state, image features]` per observation step, flattened to `[B, global_cond_dim]`.
    pub fn global_conditioning(
        &self,
        observation: &DiffusionObservation,
        crops: &[Crop],
    ) -> Tensor<2> {
        let [b, _, _] = observation.state.dims();
        let features = self.encode_images(observation.images.clone(), crops);
        let per_step = Tensor::cat(vec![observation.state.clone(), features], 2);
        per_step.reshape([b as i64, -1])
    }

    /// Run the sampler from the prior sample `noise: [B, horizon, action_dim]`. DDIM (η = 0) is
    /// a pure function of its inputs; DDPM draws its per-step noise from `rng`.
    pub fn conditional_sample_with_rng(
        &self,
        global_cond: Tensor<2>,
        noise: Tensor<3>,
        rng: &mut impl Rng,
    ) -> Tensor<3> {
        let device = noise.device();
        let shape = noise.dims();
        let batch = shape[0];
        let mut sample = noise;
        for &t in self.sampler.timesteps() {
            let output = self
                .unet
                .forward(sample.clone(), &vec![t; batch], global_cond.clone());
            let mut draw = || standard_normal(rng, shape, &device);
            sample = self.sampler.step(output, t, sample, &mut draw);
        }
        sample
    }

    /// LeRobot's `conditional_sample(batch_size, global_cond, noise=noise)`: denoise the injected
    /// prior sample. For DDPM the per-step noise comes from a ChaCha8 RNG seeded with 0.
    ///
    /// For inference call it on `policy.valid()` (no autodiff), or the 16 U-Net passes are
    /// recorded for a backward pass that never comes.
    pub fn conditional_sample(&self, global_cond: Tensor<2>, noise: Tensor<3>) -> Tensor<3> {
        self.conditional_sample_with_rng(global_cond, noise, &mut ChaCha8Rng::seed_from_u64(0))
    }

    /// Sampling with every random draw (prior sample and DDPM noise) from `ChaCha8(seed)`.
    pub fn conditional_sample_seeded(&self, global_cond: Tensor<2>, seed: u64) -> Tensor<3> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let batch = global_cond.dims()[0];
        let shape = [batch, self.config.horizon, self.config.action_dim];
        let noise = standard_normal(&mut rng, shape, &global_cond.device());
        self.conditional_sample_with_rng(global_cond, noise, &mut rng)
    }

    /// The executed part of a sampled trajectory: steps `n_obs_steps − 1 ..` of it, `n_action_steps`
    /// long (`generate_actions` of LeRobot), `[B, n_action_steps, action_dim]`.
    pub fn executed_actions(&self, trajectory: Tensor<3>) -> Tensor<3> {
        trajectory.narrow(1, self.config.n_obs_steps - 1, self.config.n_action_steps)
    }

    /// Observation → executed actions, from the injected prior sample (eval crops).
    pub fn generate_actions(
        &self,
        observation: &DiffusionObservation,
        noise: Tensor<3>,
    ) -> Tensor<3> {
        let cond = self.global_conditioning(observation, &[]);
        self.executed_actions(self.conditional_sample(cond, noise))
    }

    /// The training loss (`compute_loss` of LeRobot) with injected randomness: noise the actions
    /// to `timesteps`, predict, and take the (optionally padding-masked) MSE against ε (or the
    /// clean actions for `sample` prediction). Returns a one-element tensor.
    pub fn compute_loss_with(&self, batch: &DiffusionTrainBatch, draw: &TrainNoise) -> Tensor<1> {
        let cond = self.global_conditioning(&batch.observation, &draw.crops);
        let noisy =
            self.schedule
                .add_noise(batch.action.clone(), draw.noise.clone(), &draw.timesteps);
        let pred = self.unet.forward(noisy, &draw.timesteps, cond);
        let target = match self.config.prediction_type {
            PredictionType::Epsilon => draw.noise.clone(),
            PredictionType::Sample => batch.action.clone(),
        };
        noise_prediction_loss(
            pred,
            target,
            batch.action_is_pad.clone(),
            self.config.do_mask_loss_for_padding,
        )
    }

    /// Draw the randomness of one training step from `rng`: ε, uniform timesteps and (with a
    /// `crop_shape`) one random crop per encoder, or center crops when `crop_is_random` is off.
    pub fn draw_train_noise(&self, batch: &DiffusionTrainBatch, rng: &mut impl Rng) -> TrainNoise {
        let shape = batch.action.dims();
        let device = batch.action.device();
        let noise = standard_normal(rng, shape, &device);
        let timesteps = uniform_timesteps(rng, shape[0], self.config.num_train_timesteps);
        let [_, _, _, _, h, w] = batch.observation.images.dims();
        let crops = self
            .rgb_encoders
            .iter()
            .map(|_| match self.config.crop_shape {
                Some([ch, cw]) if self.config.crop_is_random => Crop::At {
                    top: rng.random_range(0..=h.saturating_sub(ch)),
                    left: rng.random_range(0..=w.saturating_sub(cw)),
                },
                _ => Crop::Center,
            })
            .collect();
        TrainNoise {
            noise,
            timesteps,
            crops,
        }
    }

    /// The training loss with its randomness drawn from `rng`.
    pub fn compute_loss(&self, batch: &DiffusionTrainBatch, rng: &mut impl Rng) -> Tensor<1> {
        let draw = self.draw_train_noise(batch, rng);
        self.compute_loss_with(batch, &draw)
    }
}
