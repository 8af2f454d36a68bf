//! Configuration of the Diffusion Policy network, with LeRobot 0.4.4's field names.
//!
//! `DiffusionConfig::default()` is the ZeroMimic (paper / official code) setting. The
//! `lerobot_reference()` and `small()` presets are what `../shared/ref/torch_ref.py` builds (full
//! size and `--small`), which is what the parity fixtures check against.

use alloc::vec;
use alloc::vec::Vec;

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Which reverse-diffusion sampler `conditional_sample` runs. Training is the same for both
/// (DDPM forward noising), as in LeRobot, where the scheduler object only changes `step`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum NoiseSchedulerKind {
    /// Stochastic DDPM ancestral sampling (`variance_type = "fixed_small"`).
    #[serde(rename = "DDPM")]
    Ddpm,
    /// Deterministic DDIM (η = 0).
    #[serde(rename = "DDIM")]
    Ddim,
}

/// What the U-Net predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PredictionType {
    /// The noise that was added (the standard choice, and LeRobot's default).
    Epsilon,
    /// The clean action trajectory itself.
    Sample,
}

/// The β schedule. Only the two LeRobot uses in practice are implemented.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BetaSchedule {
    /// Glide's cosine schedule, `ᾱ(t) = cos((t + 0.008) / 1.008 · π/2)²`, β capped at 0.999.
    SquaredcosCapV2,
    /// Evenly spaced β in `[beta_start, beta_end]` (f32 `linspace`, like torch).
    Linear,
}

/// Diffusion Policy hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DiffusionConfig {
    /// Size of the robot-state vector (`observation.state`). ZeroMimic: the 6-D wrist pose.
    pub state_dim: usize,
    /// Size of one action. ZeroMimic: a 6-D relative pose.
    pub action_dim: usize,
    /// Number of camera views (`observation.images.*`). ZeroMimic: current + goal image.
    pub num_cameras: usize,
    /// `(C, H, W)` of every camera image as the network receives it (before any crop).
    pub image_shape: [usize; 3],
    /// Observation history length. ZeroMimic and the official code use 1.
    pub n_obs_steps: usize,
    /// Length of the predicted action trajectory; a multiple of `2^len(down_dims)`.
    pub horizon: usize,
    /// How many of the predicted actions are executed (the ZeroMimic chunk of 10).
    pub n_action_steps: usize,
    /// Optional `(H, W)` crop: a center crop in eval, random in training when `crop_is_random`.
    pub crop_shape: Option<[usize; 2]>,
    /// Random crop during training (only with `crop_shape`).
    pub crop_is_random: bool,
    /// ResNet-18 with GroupNorm(C/16) instead of BatchNorm (required: LeRobot forbids
    /// GroupNorm with pretrained weights, and BatchNorm DP is not supported here).
    pub use_group_norm: bool,
    /// SpatialSoftmax keypoints; the image feature is `2 · num_keypoints` wide.
    pub spatial_softmax_num_keypoints: usize,
    /// One ResNet per camera (the paper's setting) instead of one shared by all (LeRobot default).
    pub use_separate_rgb_encoder_per_camera: bool,
    /// U-Net channel widths per resolution level.
    pub down_dims: Vec<usize>,
    /// U-Net temporal kernel size.
    pub kernel_size: usize,
    /// GroupNorm groups in the U-Net's residual blocks.
    pub n_groups: usize,
    /// Width of the diffusion-step embedding.
    pub diffusion_step_embed_dim: usize,
    /// FiLM modulates scale as well as bias.
    pub use_film_scale_modulation: bool,
    /// Sampler used at inference.
    pub noise_scheduler_type: NoiseSchedulerKind,
    /// Number of forward-diffusion steps the network is trained on.
    pub num_train_timesteps: usize,
    /// β schedule.
    pub beta_schedule: BetaSchedule,
    /// First β of the linear schedule (unused by `squaredcos_cap_v2`).
    pub beta_start: f64,
    /// Last β of the linear schedule (unused by `squaredcos_cap_v2`).
    pub beta_end: f64,
    /// What the U-Net predicts.
    pub prediction_type: PredictionType,
    /// Clip the predicted clean sample at each denoising step.
    pub clip_sample: bool,
    /// Clip range `[-r, r]`; actions must be normalized to fit it (DP uses min-max to [-1, 1]).
    pub clip_sample_range: f64,
    /// Denoising steps at inference; `None` means `num_train_timesteps` (LeRobot's rule).
    pub num_inference_steps: Option<usize>,
    /// Zero the loss on copy-padded actions past the episode end. LeRobot's (and the original
    /// code's) default is `false`.
    pub do_mask_loss_for_padding: bool,
}

impl Default for DiffusionConfig {
    /// The ZeroMimic setting (paper and official code, see REFERENCE.md "Official code settings
    /// (Diffusion Policy)"): one observation step, a separate ResNet-18/GroupNorm per image,
    /// DDIM with **50** training steps (LeRobot's default would be DDPM with 100), squaredcos,
    /// clipped epsilon prediction, 16 inference steps. The horizon is 16 (a multiple of the
    /// U-Net's 2³ down-sampling) of which the first 10 (the ZeroMimic chunk) are executed.
    fn default() -> Self {
        Self {
            state_dim: 6,
            action_dim: 6,
            num_cameras: 2,
            image_shape: [3, 256, 456],
            n_obs_steps: 1,
            horizon: 16,
            n_action_steps: 10,
            crop_shape: None,
            crop_is_random: true,
            use_group_norm: true,
            spatial_softmax_num_keypoints: 32,
            use_separate_rgb_encoder_per_camera: true,
            down_dims: vec![512, 1024, 2048],
            kernel_size: 5,
            n_groups: 8,
            diffusion_step_embed_dim: 128,
            use_film_scale_modulation: true,
            noise_scheduler_type: NoiseSchedulerKind::Ddim,
            num_train_timesteps: 50,
            beta_schedule: BetaSchedule::SquaredcosCapV2,
            beta_start: 0.0001,
            beta_end: 0.02,
            prediction_type: PredictionType::Epsilon,
            clip_sample: true,
            clip_sample_range: 1.0,
            num_inference_steps: Some(16),
            do_mask_loss_for_padding: false,
        }
    }
}

/// A configuration that cannot build a network.
#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    /// A size that must be positive is zero.
    #[error("`{0}` must be positive")]
    Zero(&'static str),
    /// The U-Net halves the horizon `len(down_dims) - 1` times and LeRobot checks a multiple of
    /// `2^len(down_dims)`; we keep LeRobot's stricter rule so its configs behave the same.
    #[error("horizon {horizon} is not a multiple of 2^len(down_dims) = {factor}")]
    HorizonNotDivisible { horizon: usize, factor: usize },
    /// More actions executed than predicted after the current step.
    #[error("n_action_steps {n_action_steps} > horizon - n_obs_steps + 1 = {max}")]
    TooManyActionSteps { n_action_steps: usize, max: usize },
    /// More denoising steps than trained steps.
    #[error("num_inference_steps {inference} > num_train_timesteps {train}")]
    TooManyInferenceSteps { inference: usize, train: usize },
    /// GroupNorm needs channels divisible by the group count.
    #[error("U-Net width {channels} is not divisible by n_groups {groups}")]
    GroupsDoNotDivide { channels: usize, groups: usize },
    /// The sinusoidal step embedding needs an even width of at least 4.
    #[error("diffusion_step_embed_dim {0} must be even and at least 4")]
    BadStepEmbedding(usize),
    /// Only the GroupNorm ResNet variant is implemented.
    #[error("use_group_norm = false (BatchNorm ResNet) is not supported for Diffusion Policy")]
    BatchNormUnsupported,
    /// Crop larger than the image.
    #[error("crop {crop:?} does not fit in the {image:?} image")]
    CropTooLarge { crop: [usize; 2], image: [usize; 2] },
    /// The image is too small for the ResNet trunk to keep a feature map.
    #[error("image {0:?} must have 3 channels and be at least 32×32")]
    BadImageShape([usize; 3]),
}

impl DiffusionConfig {
    /// The ZeroMimic setting (same as `default()`).
    pub fn zeromimic() -> Self {
        Self::default()
    }

    /// What `torch_ref.py diffusion` builds: LeRobot's defaults (shared encoder, 100 training
    /// steps, 263 M parameters) with `n_obs_steps=1, horizon=16, n_action_steps=10`, DDIM, 16
    /// inference steps, GroupNorm, no crop, ZeroMimic's two 256×456 cameras and 6-D state/action.
    pub fn lerobot_reference() -> Self {
        Self {
            use_separate_rgb_encoder_per_camera: false,
            num_train_timesteps: 100,
            ..Self::default()
        }
    }

    /// `torch_ref.py diffusion --small`: `lerobot_reference()` with `down_dims = (32, 64, 128)`
    /// and a 32-wide step embedding.
    pub fn small() -> Self {
        Self {
            down_dims: vec![32, 64, 128],
            diffusion_step_embed_dim: 32,
            ..Self::lerobot_reference()
        }
    }

    /// Denoising steps actually run: `num_inference_steps`, else `num_train_timesteps`.
    pub fn inference_steps(&self) -> usize {
        self.num_inference_steps.unwrap_or(self.num_train_timesteps)
    }

    /// Width of one image feature (SpatialSoftmax x, y per keypoint).
    pub fn image_feature_dim(&self) -> usize {
        2 * self.spatial_softmax_num_keypoints
    }

    /// Width of the global conditioning vector: `[state, image features per camera]` per
    /// observation step, flattened over the steps.
    pub fn global_cond_dim(&self) -> usize {
        (self.state_dim + self.num_cameras * self.image_feature_dim()) * self.n_obs_steps
    }

    /// `(H, W)` the ResNet sees: the crop if any, else the image.
    pub fn encoder_input_hw(&self) -> [usize; 2] {
        self.crop_shape
            .unwrap_or([self.image_shape[1], self.image_shape[2]])
    }

    /// Checks every constraint the network and schedulers rely on.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            ("state_dim", self.state_dim),
            ("action_dim", self.action_dim),
            ("num_cameras", self.num_cameras),
            ("n_obs_steps", self.n_obs_steps),
            ("horizon", self.horizon),
            ("n_action_steps", self.n_action_steps),
            (
                "spatial_softmax_num_keypoints",
                self.spatial_softmax_num_keypoints,
            ),
            ("down_dims", self.down_dims.len()),
            ("kernel_size", self.kernel_size),
            ("n_groups", self.n_groups),
            ("num_train_timesteps", self.num_train_timesteps),
            ("num_inference_steps", self.inference_steps()),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(ConfigError::Zero(name));
        }
        // The sinusoidal embedding divides by `half_dim - 1` and is `2 · half_dim` wide.
        if self.diffusion_step_embed_dim < 4 || !self.diffusion_step_embed_dim.is_multiple_of(2) {
            return Err(ConfigError::BadStepEmbedding(self.diffusion_step_embed_dim));
        }
        if !self.use_group_norm {
            return Err(ConfigError::BatchNormUnsupported);
        }
        let [c, h, w] = self.image_shape;
        if c != 3 || h < 32 || w < 32 {
            return Err(ConfigError::BadImageShape(self.image_shape));
        }
        if let Some(crop) = self.crop_shape {
            if crop[0] == 0 || crop[1] == 0 || crop[0] > h || crop[1] > w {
                return Err(ConfigError::CropTooLarge {
                    crop,
                    image: [h, w],
                });
            }
            if crop[0] < 32 || crop[1] < 32 {
                return Err(ConfigError::BadImageShape([c, crop[0], crop[1]]));
            }
        }
        // 2^len, saturated: a list of 64 or more levels is refused here, not a shift overflow.
        let factor = u32::try_from(self.down_dims.len())
            .ok()
            .and_then(|n| 1usize.checked_shl(n))
            .unwrap_or(usize::MAX);
        if !self.horizon.is_multiple_of(factor) {
            return Err(ConfigError::HorizonNotDivisible {
                horizon: self.horizon,
                factor,
            });
        }
        let max = self.horizon + 1 - self.n_obs_steps.min(self.horizon + 1);
        if self.n_action_steps > max {
            return Err(ConfigError::TooManyActionSteps {
                n_action_steps: self.n_action_steps,
                max,
            });
        }
        if self.inference_steps() > self.num_train_timesteps {
            return Err(ConfigError::TooManyInferenceSteps {
                inference: self.inference_steps(),
                train: self.num_train_timesteps,
            });
        }
        // The final conv block uses LeRobot's hard-coded 8 groups, the others `n_groups`.
        for &channels in &self.down_dims {
            for groups in [self.n_groups, FINAL_BLOCK_GROUPS] {
                if channels % groups != 0 {
                    return Err(ConfigError::GroupsDoNotDivide { channels, groups });
                }
            }
        }
        Ok(())
    }
}

/// LeRobot builds the U-Net's final `DiffusionConv1dBlock` without passing `n_groups`, so it
/// always has the default 8 groups whatever the config says.
pub const FINAL_BLOCK_GROUPS: usize = 8;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate() {
        for cfg in [
            DiffusionConfig::default(),
            DiffusionConfig::lerobot_reference(),
            DiffusionConfig::small(),
        ] {
            assert_eq!(cfg.validate(), Ok(()));
        }
        assert_eq!(DiffusionConfig::small().global_cond_dim(), 6 + 2 * 64);
    }

    #[test]
    fn rejects_bad_horizon_and_steps() {
        let cfg = DiffusionConfig {
            horizon: 12,
            ..DiffusionConfig::small()
        };
        assert!(matches!(
            cfg.validate(),
            Err(ConfigError::HorizonNotDivisible { .. })
        ));
        let cfg = DiffusionConfig {
            num_inference_steps: Some(200),
            ..DiffusionConfig::small()
        };
        assert!(matches!(
            cfg.validate(),
            Err(ConfigError::TooManyInferenceSteps { .. })
        ));
    }

    #[test]
    fn serde_round_trip_and_unknown_fields() {
        let cfg = DiffusionConfig::small();
        let text = serde_json::to_string(&cfg).unwrap();
        assert!(text.contains("\"noise_scheduler_type\":\"DDIM\""));
        assert!(text.contains("\"beta_schedule\":\"squaredcos_cap_v2\""));
        let back: DiffusionConfig = serde_json::from_str(&text).unwrap();
        assert_eq!(back, cfg);
        let partial: DiffusionConfig = serde_json::from_str(r#"{"horizon": 8}"#).unwrap();
        assert_eq!(partial.horizon, 8);
        assert_eq!(partial.num_train_timesteps, 50);
        assert!(serde_json::from_str::<DiffusionConfig>(r#"{"horizn": 8}"#).is_err());
    }
}
