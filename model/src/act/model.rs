//! The ACT network (LeRobot 0.4.4 `ACT`), batch-first.
//!
//! Encoder tokens, in order: the latent, the state (when there is one), then the pixels of each
//! camera's layer4 feature map in turn (h, w row-major). The 1-D tokens take learned positions
//! (`encoder_1d_feature_pos_embed`), the pixels the fixed 2-D sinusoid. All cameras go through
//! one shared backbone. The decoder starts from zeros with learned query positions
//! (`decoder_pos_embed`), and a linear head maps its output to actions.

use alloc::vec;
use alloc::vec::Vec;

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Embedding, EmbeddingConfig, Linear, LinearConfig};
use burn::tensor::{Bool, Device, Tensor};

use super::config::{ActConfig, ActConfigError};
use super::cvae::{CvaeEncoder, LatentParams};
use super::init::WeightInit;
use super::position::sinusoid_2d_tensor;
use super::transformer::{Decoder, DecoderContext, Encoder};
use crate::resnet::{RESNET18_OUT_CHANNELS, ResNet18, ResNetConfig};

/// One batch of observations in the network's (normalized) space.
#[derive(Debug, Clone)]
pub struct ActObservation {
    /// Robot state `[B, state_dim]`; `None` exactly when the config has `state_dim == 0`.
    pub state: Option<Tensor<2>>,
    /// Images `[B, n_cameras, 3, H, W]`, already ImageNet-normalized
    /// (see [`crate::resnet::imagenet_normalize`]). Camera order is the token order.
    pub images: Tensor<5>,
}

/// An observation that does not fit the network.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ActInputError {
    /// Images not `[B, n_cameras, 3, H, W]`.
    #[error("images of shape {shape:?}, expected [B, {n_cameras}, 3, H, W]")]
    Images {
        /// Given shape.
        shape: [usize; 5],
        /// Cameras the network takes.
        n_cameras: usize,
    },
    /// State missing, unexpected, or not `[B, state_dim]`.
    #[error("state of shape {shape:?}, expected [{batch}, {state_dim}] (none when state_dim is 0)")]
    State {
        /// Given shape (`None`: no state given).
        shape: Option<Vec<usize>>,
        /// Batch size of the images.
        batch: usize,
        /// State size the network takes.
        state_dim: usize,
    },
}

/// What a training forward pass returns.
#[derive(Debug, Clone)]
pub struct ActOutput {
    /// Predicted actions `[B, chunk, action_dim]`.
    pub actions: Tensor<3>,
    /// The CVAE's latent distribution (`None` without a CVAE).
    pub latent: Option<LatentParams>,
}

/// The ACT network.
#[derive(Module, Debug)]
pub struct Act {
    /// Shared ResNet-18 trunk for every camera.
    pub backbone: ResNet18,
    /// Transformer encoder.
    pub encoder: Encoder,
    /// Transformer decoder.
    pub decoder: Decoder,
    /// State → d, absent without a state input.
    pub encoder_robot_state_input_proj: Option<Linear>,
    /// Latent → d.
    pub encoder_latent_input_proj: Linear,
    /// 1×1 convolution from 512 backbone channels to d.
    pub encoder_img_feat_input_proj: Conv2d,
    /// Learned positions of the 1-D tokens (latent, state).
    pub encoder_1d_feature_pos_embed: Embedding,
    /// Learned decoder query positions, one per chunk step.
    pub decoder_pos_embed: Embedding,
    /// d → action.
    pub action_head: Linear,
    /// The CVAE encoder (training only), absent when `use_vae` is off.
    pub vae: Option<CvaeEncoder>,
    /// The sizes this network was built with.
    #[module(skip)]
    pub config: ActConfig,
}

impl Act {
    /// A freshly initialized network (random transformer, torchvision-initialized backbone).
    pub fn new(config: &ActConfig, device: &Device) -> Result<Self, ActConfigError> {
        config.validate()?;
        let d = config.dim_model;
        let linear = |i, o| LinearConfig::new(i, o).init(device);
        Ok(Self {
            backbone: ResNetConfig::new(config.backbone_norm).init(device),
            encoder: Encoder::new(config, config.n_encoder_layers, WeightInit::Xavier, device),
            decoder: Decoder::new(config, device),
            encoder_robot_state_input_proj: config.has_state().then(|| linear(config.state_dim, d)),
            encoder_latent_input_proj: linear(config.latent_dim, d),
            encoder_img_feat_input_proj: Conv2dConfig::new([RESNET18_OUT_CHANNELS, d], [1, 1])
                .init(device),
            encoder_1d_feature_pos_embed: EmbeddingConfig::new(config.n_1d_tokens(), d)
                .init(device),
            decoder_pos_embed: EmbeddingConfig::new(config.chunk_size, d).init(device),
            action_head: linear(d, config.action_dim),
            vae: config.use_vae.then(|| CvaeEncoder::new(config, device)),
            config: config.clone(),
        })
    }

    /// The sizes of this network.
    pub fn config(&self) -> &ActConfig {
        &self.config
    }

    /// Inference: the latent is zero (the CVAE is not used). `[B, chunk, action_dim]`.
    pub fn forward_inference(&self, obs: ActObservation) -> Tensor<3> {
        let b = obs.images.dims()[0];
        let latent = Tensor::zeros([b, self.config.latent_dim], &obs.images.device());
        self.forward_with_latent(obs, latent)
    }

    /// Training: encode `actions [B, chunk, action_dim]` (with `action_is_pad [B, chunk]`)
    /// through the CVAE, sample the latent with the caller's noise `eps [B, latent]`, decode.
    /// Without a CVAE the latent is zero and `eps` is unused.
    pub fn forward_train(
        &self,
        obs: ActObservation,
        actions: Tensor<3>,
        action_is_pad: Tensor<2, Bool>,
        eps: Tensor<2>,
    ) -> ActOutput {
        let Some(vae) = &self.vae else {
            return ActOutput {
                actions: self.forward_inference(obs),
                latent: None,
            };
        };
        let params = vae.forward(obs.state.clone(), actions, action_is_pad);
        let latent = params.sample(eps);
        ActOutput {
            actions: self.forward_with_latent(obs, latent),
            latent: Some(params),
        }
    }

    /// The transformer with a given latent `[B, latent]` → actions `[B, chunk, action_dim]`.
    pub fn forward_with_latent(&self, obs: ActObservation, latent: Tensor<2>) -> Tensor<3> {
        let b = latent.dims()[0];
        let (memory, pos) = self.encode(obs, latent);
        let d = self.config.dim_model;
        let chunk = self.config.chunk_size;
        let query_pos = self.decoder_pos_embed.weight.val().reshape([1, chunk, d]);
        let ctx = DecoderContext {
            memory: &memory,
            memory_pos: &pos,
            query_pos: &query_pos,
        };
        let queries = Tensor::zeros([b, chunk, d], &memory.device());
        self.action_head
            .forward(self.decoder.forward(queries, &ctx))
    }

    /// The transformer encoder's output `[B, L, d]` and the positions `[1, L, d]` of its
    /// tokens (latent, state, camera pixels).
    pub fn encode(&self, obs: ActObservation, latent: Tensor<2>) -> (Tensor<3>, Tensor<3>) {
        let (tokens, pos) = self.encoder_inputs(obs, latent);
        (self.encoder.forward(tokens, Some(&pos), None), pos)
    }

    /// Check an observation against this network's sizes before a forward pass (which, like
    /// burn's own modules, panics on a shape it cannot use).
    pub fn check_observation(&self, obs: &ActObservation) -> Result<(), ActInputError> {
        let c = &self.config;
        let [b, n_cam, ch, h, w] = obs.images.dims();
        if n_cam != c.n_cameras || ch != 3 || b == 0 || h == 0 || w == 0 {
            return Err(ActInputError::Images {
                shape: obs.images.dims(),
                n_cameras: c.n_cameras,
            });
        }
        match (&obs.state, c.state_dim) {
            (None, 0) => Ok(()),
            (Some(s), n) if s.dims() == [b, n] && n > 0 => Ok(()),
            (state, n) => Err(ActInputError::State {
                shape: state.as_ref().map(|s| s.dims().to_vec()),
                batch: b,
                state_dim: n,
            }),
        }
    }

    /// Encoder tokens `[B, L, d]` and their positions `[1, L, d]`.
    fn encoder_inputs(&self, obs: ActObservation, latent: Tensor<2>) -> (Tensor<3>, Tensor<3>) {
        let d = self.config.dim_model;
        let mut tokens = vec![
            self.encoder_latent_input_proj
                .forward(latent)
                .unsqueeze_dim(1),
        ];
        if let (Some(proj), Some(state)) = (&self.encoder_robot_state_input_proj, obs.state) {
            tokens.push(proj.forward(state).unsqueeze_dim(1));
        }
        let n_1d = tokens.len();
        let (pixels, pixel_pos) = self.camera_tokens(obs.images);
        tokens.push(pixels);
        let pos_1d = self
            .encoder_1d_feature_pos_embed
            .weight
            .val()
            .reshape([1, n_1d, d]);
        (
            Tensor::cat(tokens, 1),
            Tensor::cat(vec![pos_1d, pixel_pos], 1),
        )
    }

    /// Every camera through the shared backbone and the 1×1 projection: pixel tokens
    /// `[B, n_cam·h·w, d]` (camera-major) and their positions `[1, n_cam·h·w, d]`.
    fn camera_tokens(&self, images: Tensor<5>) -> (Tensor<3>, Tensor<3>) {
        let [b, n_cam, c, h_img, w_img] = images.dims();
        let d = self.config.dim_model;
        let feats = self
            .backbone
            .forward(images.reshape([b * n_cam, c, h_img, w_img]));
        let feats = crate::ops::conv::forward(&self.encoder_img_feat_input_proj, feats);
        let [_, _, h, w] = feats.dims();
        let tokens = feats
            .reshape([b, n_cam, d, h * w])
            .swap_dims(2, 3)
            .reshape([b, n_cam * h * w, d]);
        let pos = sinusoid_2d_tensor(h, w, d, &tokens.device()).repeat_dim(1, n_cam);
        (tokens, pos)
    }
}
