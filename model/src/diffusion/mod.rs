//! Diffusion Policy (Chi et al. 2023) exactly as LeRobot 0.4.4 builds it: per-camera ResNet-18
//! (GroupNorm) + SpatialSoftmax image features and the state form the global conditioning of a
//! FiLM-conditioned 1-D U-Net that denoises a `horizon × action_dim` trajectory; DDPM noising
//! for training, DDIM (or DDPM) sampling for inference; plus the EMA of weights of the original
//! code.
//!
//! Inputs are normalized outside the network, as in LeRobot 0.4 (its processor pipeline): images
//! with [`imagenet_normalize_stacked`] (or dataset statistics), state and actions min-max.

pub mod config;
pub mod conv_block;
#[cfg(feature = "std")]
pub mod ema;
pub mod loss;
pub mod noise;
pub mod policy;
pub mod resblock;
pub mod rgb_encoder;
pub mod scheduler;
pub mod spatial_softmax;
pub mod step_embedding;
pub mod temporal_conv;
pub mod unet;

pub use config::{BetaSchedule, ConfigError, DiffusionConfig, NoiseSchedulerKind, PredictionType};
#[cfg(feature = "std")]
pub use ema::{Ema, EmaConfig, EmaError};
pub use policy::{DiffusionObservation, DiffusionPolicy, DiffusionTrainBatch, TrainNoise};
pub use rgb_encoder::{Crop, RgbEncoder, imagenet_normalize_stacked};
pub use scheduler::{Ddim, Ddpm, NoiseSchedule, Sampler};
pub use unet::ConditionalUnet1d;
