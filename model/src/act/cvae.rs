//! The CVAE encoder of ACT: a BERT-style transformer over `[cls, (state), a_1..a_T]` whose
//! `cls` output parameterizes the latent distribution, and the reparameterization.
//!
//! It runs only in training; at inference the latent is zero.

use alloc::vec;

use burn::module::Module;
use burn::nn::{Embedding, EmbeddingConfig, Linear, LinearConfig};
use burn::tensor::{Bool, Device, Tensor};

use super::config::ActConfig;
use super::init::WeightInit;
use super::position::sinusoid_1d_tensor;
use super::transformer::Encoder;

/// The latent distribution: mean and `log σ²` (LeRobot's `log_sigma_x2`), both `[B, latent]`.
#[derive(Debug, Clone)]
pub struct LatentParams {
    /// Mean μ.
    pub mu: Tensor<2>,
    /// `2·log σ` = `log σ²`.
    pub log_sigma_x2: Tensor<2>,
}

impl LatentParams {
    /// `z = μ + exp(log σ² / 2) · ε` with `ε ~ N(0, 1)` supplied by the caller, so training is
    /// reproducible and parity can inject the peer's noise.
    pub fn sample(&self, eps: Tensor<2>) -> Tensor<2> {
        self.mu.clone() + (self.log_sigma_x2.clone() / 2.0).exp() * eps
    }
}

/// The CVAE encoder (LeRobot `vae_encoder*` parameters).
#[derive(Module, Debug)]
pub struct CvaeEncoder {
    /// The transformer (LeRobot `vae_encoder`).
    pub encoder: Encoder,
    /// The learned `cls` token (`vae_encoder_cls_embed`).
    pub cls_embed: Embedding,
    /// State → d (`vae_encoder_robot_state_input_proj`), absent without a state input.
    pub robot_state_input_proj: Option<Linear>,
    /// Action → d (`vae_encoder_action_input_proj`).
    pub action_input_proj: Linear,
    /// d → 2·latent (`vae_encoder_latent_output_proj`).
    pub latent_output_proj: Linear,
    /// Latent size.
    pub latent_dim: usize,
}

impl CvaeEncoder {
    /// Build from the ACT sizes.
    pub fn new(config: &ActConfig, device: &Device) -> Self {
        let d = config.dim_model;
        Self {
            encoder: Encoder::new(
                config,
                config.n_vae_encoder_layers,
                WeightInit::TorchDefault,
                device,
            ),
            cls_embed: EmbeddingConfig::new(1, d).init(device),
            robot_state_input_proj: config
                .has_state()
                .then(|| LinearConfig::new(config.state_dim, d).init(device)),
            action_input_proj: LinearConfig::new(config.action_dim, d).init(device),
            latent_output_proj: LinearConfig::new(d, 2 * config.latent_dim).init(device),
            latent_dim: config.latent_dim,
        }
    }

    /// `state [B, S]` (when the model has one), `actions [B, T, A]`, `action_is_pad [B, T]`
    /// → the latent distribution.
    pub fn forward(
        &self,
        state: Option<Tensor<2>>,
        actions: Tensor<3>,
        action_is_pad: Tensor<2, Bool>,
    ) -> LatentParams {
        let [b, _, _] = actions.dims();
        let device = actions.device();
        let d = self.cls_embed.weight.dims()[1];
        let mut tokens = vec![
            self.cls_embed
                .weight
                .val()
                .reshape([1, 1, d])
                .repeat_dim(0, b),
        ];
        if let (Some(proj), Some(state)) = (&self.robot_state_input_proj, state) {
            tokens.push(proj.forward(state).unsqueeze_dim(1));
        }
        let n_prefix = tokens.len();
        tokens.push(self.action_input_proj.forward(actions));
        let tokens = Tensor::cat(tokens, 1);
        let n_tokens = tokens.dims()[1];
        // The prefix tokens (cls, state) are never padding.
        let prefix = Tensor::<2, Bool>::full([b, n_prefix], false, &device);
        let mask = Tensor::cat(vec![prefix, action_is_pad], 1);
        let pos = sinusoid_1d_tensor(n_tokens, d, &device);
        let out = self.encoder.forward(tokens, Some(&pos), Some(mask));
        let cls = out.slice([0..b, 0..1]).reshape([b, d]);
        let params = self.latent_output_proj.forward(cls);
        let l = self.latent_dim;
        LatentParams {
            mu: params.clone().slice([0..b, 0..l]),
            log_sigma_x2: params.slice([0..b, l..2 * l]),
        }
    }
}
