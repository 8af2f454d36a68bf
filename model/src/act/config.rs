//! [`ActConfig`]: every size of the ACT network, with the ZeroMimic paper's values as defaults.

use serde::{Deserialize, Serialize};

use crate::resnet::NormKind;

/// The activation of the transformer feed-forward blocks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FeedForwardActivation {
    /// ReLU (ACT and LeRobot's default).
    #[default]
    Relu,
    /// Exact (erf) GELU.
    Gelu,
}

/// Sizes and switches of the ACT network (LeRobot 0.4.4 `ACTConfig`, restricted to what ACT on
/// images + an optional state vector needs).
///
/// Defaults are the official ZeroMimic ACT settings: d 512, ffn 3200, 8 heads, 4 encoder layers,
/// 1 decoder layer, 4 VAE encoder layers, latent 32, dropout 0.1, chunk 10, kl weight 10, state
/// and action of 6, two cameras (current + goal), post-norm, ReLU.
///
/// `n_decoder_layers` is 1: the original ACT code declares 7 decoder layers but, because of a
/// bug, only uses the output of the first one (tonyzhaozh/act#25); LeRobot therefore builds 1,
/// and so do we. Every layer that is built is used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActConfig {
    /// Transformer width (`dim_model`).
    pub dim_model: usize,
    /// Attention heads; must divide `dim_model`.
    pub n_heads: usize,
    /// Feed-forward hidden width.
    pub dim_feedforward: usize,
    /// Transformer encoder layers.
    pub n_encoder_layers: usize,
    /// Transformer decoder layers.
    pub n_decoder_layers: usize,
    /// Whether the CVAE encoder exists (otherwise the latent is always zero).
    pub use_vae: bool,
    /// Layers of the CVAE encoder.
    pub n_vae_encoder_layers: usize,
    /// Latent size of the CVAE.
    pub latent_dim: usize,
    /// Dropout of attention weights and of the transformer blocks (training only).
    pub dropout: f64,
    /// Weight of the KL term in the loss.
    pub kl_weight: f64,
    /// Actions predicted per query.
    pub chunk_size: usize,
    /// Size of the robot-state vector; 0 means no state input (no state token anywhere).
    pub state_dim: usize,
    /// Size of one action.
    pub action_dim: usize,
    /// Number of images per observation, all through one shared backbone.
    pub n_cameras: usize,
    /// Pre-norm transformer blocks (LeRobot `pre_norm`); ACT uses post-norm.
    pub pre_norm: bool,
    /// Feed-forward activation.
    pub feedforward_activation: FeedForwardActivation,
    /// Norm layers of the ResNet-18 backbone (ACT: frozen batch norm).
    pub backbone_norm: NormKind,
}

impl Default for ActConfig {
    fn default() -> Self {
        Self {
            dim_model: 512,
            n_heads: 8,
            dim_feedforward: 3200,
            n_encoder_layers: 4,
            n_decoder_layers: 1,
            use_vae: true,
            n_vae_encoder_layers: 4,
            latent_dim: 32,
            dropout: 0.1,
            kl_weight: 10.0,
            chunk_size: 10,
            state_dim: 6,
            action_dim: 6,
            n_cameras: 2,
            pre_norm: false,
            feedforward_activation: FeedForwardActivation::Relu,
            backbone_norm: NormKind::FrozenBatchNorm,
        }
    }
}

/// A configuration that cannot build a network.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ActConfigError {
    /// A size that must be positive is zero.
    #[error("ACT config: `{0}` must be at least 1")]
    Zero(&'static str),
    /// Heads do not divide the width.
    #[error("ACT config: n_heads {n_heads} does not divide dim_model {dim_model}")]
    HeadsDoNotDivide {
        /// Width.
        dim_model: usize,
        /// Heads.
        n_heads: usize,
    },
    /// The 2-D sinusoid needs an even half-width.
    #[error("ACT config: dim_model {0} must be a multiple of 4 (2-D sinusoidal positions)")]
    OddPositions(usize),
    /// Dropout outside `[0, 1)`.
    #[error("ACT config: dropout {0} must be in [0, 1)")]
    Dropout(f64),
}

impl ActConfig {
    /// The `torch_ref.py --small` peer settings (CI parity size): d 64, 4 heads, ffn 128,
    /// 2 encoder and 2 VAE layers, latent 8; everything else as the default.
    pub fn small() -> Self {
        Self {
            dim_model: 64,
            n_heads: 4,
            dim_feedforward: 128,
            n_encoder_layers: 2,
            n_vae_encoder_layers: 2,
            latent_dim: 8,
            ..Self::default()
        }
    }

    /// Check that the sizes can build a network.
    pub fn validate(&self) -> Result<(), ActConfigError> {
        let positive = [
            ("dim_model", self.dim_model),
            ("n_heads", self.n_heads),
            ("dim_feedforward", self.dim_feedforward),
            ("n_encoder_layers", self.n_encoder_layers),
            ("n_decoder_layers", self.n_decoder_layers),
            ("latent_dim", self.latent_dim),
            ("chunk_size", self.chunk_size),
            ("action_dim", self.action_dim),
            ("n_cameras", self.n_cameras),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(ActConfigError::Zero(name));
        }
        if self.use_vae && self.n_vae_encoder_layers == 0 {
            return Err(ActConfigError::Zero("n_vae_encoder_layers"));
        }
        if !self.dim_model.is_multiple_of(self.n_heads) {
            return Err(ActConfigError::HeadsDoNotDivide {
                dim_model: self.dim_model,
                n_heads: self.n_heads,
            });
        }
        if !self.dim_model.is_multiple_of(4) {
            return Err(ActConfigError::OddPositions(self.dim_model));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(ActConfigError::Dropout(self.dropout));
        }
        Ok(())
    }

    /// Whether a state vector is part of the input.
    pub fn has_state(&self) -> bool {
        self.state_dim > 0
    }

    /// Learned 1-D encoder tokens: the latent, plus the state when there is one.
    pub fn n_1d_tokens(&self) -> usize {
        1 + usize::from(self.has_state())
    }

    /// Tokens of the CVAE encoder: `[cls, (state), actions...]`.
    pub fn n_vae_tokens(&self) -> usize {
        1 + usize::from(self.has_state()) + self.chunk_size
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_paper_settings() {
        let c = ActConfig::default();
        assert_eq!((c.dim_model, c.dim_feedforward, c.n_heads), (512, 3200, 8));
        assert_eq!(
            (
                c.n_encoder_layers,
                c.n_decoder_layers,
                c.n_vae_encoder_layers
            ),
            (4, 1, 4)
        );
        assert_eq!((c.latent_dim, c.chunk_size, c.n_cameras), (32, 10, 2));
        assert_eq!((c.dropout, c.kl_weight), (0.1, 10.0));
        assert!(c.validate().is_ok() && ActConfig::small().validate().is_ok());
    }

    #[test]
    fn serde_round_trip_and_partial_json() {
        let c = ActConfig::small();
        let back: ActConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        let partial: ActConfig = serde_json::from_str(r#"{"dim_model": 256}"#).unwrap();
        assert_eq!(partial.dim_model, 256);
        assert_eq!(partial.n_heads, 8);
        assert!(serde_json::from_str::<ActConfig>(r#"{"dim_modle": 256}"#).is_err());
    }

    #[test]
    fn invalid_sizes_are_rejected() {
        let bad = ActConfig {
            n_heads: 7,
            ..ActConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(ActConfigError::HeadsDoNotDivide { .. })
        ));
        let zero = ActConfig {
            chunk_size: 0,
            ..ActConfig::default()
        };
        assert_eq!(zero.validate(), Err(ActConfigError::Zero("chunk_size")));
    }
}
