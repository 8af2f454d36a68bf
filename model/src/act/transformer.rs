//! ACT's transformer encoder and decoder (LeRobot `ACTEncoder`, `ACTDecoder`), batch-first.
//!
//! Every attention uses `q = k = x + pos` and `v = x`. Post-norm by default (ACT), pre-norm on
//! request (LeRobot `pre_norm`), with the same residual wiring as LeRobot in both cases.

use alloc::vec::Vec;

use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear};
use burn::tensor::{Bool, Device, Tensor};

use super::attention::MultiHeadAttention;
use super::config::{ActConfig, FeedForwardActivation};
use super::init::{WeightInit, linear};
use crate::ops;

/// `x + pos`, broadcasting a `[1, L, D]` table over the batch.
fn with_pos(x: Tensor<3>, pos: Option<&Tensor<3>>) -> Tensor<3> {
    match pos {
        Some(pos) => x + pos.clone(),
        None => x,
    }
}

/// The position-wise feed-forward block `linear2(dropout(act(linear1(x))))`.
#[derive(Module, Debug)]
pub struct FeedForward {
    /// d → ffn.
    pub linear1: Linear,
    /// ffn → d.
    pub linear2: Linear,
    /// Dropout after the activation.
    pub dropout: Dropout,
    /// The activation.
    #[module(skip)]
    pub activation: FeedForwardActivation,
}

impl FeedForward {
    fn new(config: &ActConfig, init: WeightInit, device: &Device) -> Self {
        let (d, ffn) = (config.dim_model, config.dim_feedforward);
        Self {
            linear1: linear(d, ffn, init.initializer(), device),
            linear2: linear(ffn, d, init.initializer(), device),
            dropout: DropoutConfig::new(config.dropout).init(),
            activation: config.feedforward_activation,
        }
    }

    /// `[B, L, D] → [B, L, D]`: `linear2(dropout(act(linear1(x))))` ([`ops::feed_forward`]).
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let linears = (&self.linear1, &self.linear2);
        ops::feed_forward::forward(linears, self.activation, &self.dropout, x)
    }
}

/// The epsilon of every layer norm in ACT (PyTorch's default), for code that re-implements
/// the norms (burn keeps the module's own private).
pub const LAYER_NORM_EPSILON: f64 = 1e-5;

/// `norm(x + dropout(branch))` ([`ops::residual_norm`]).
fn residual_norm(
    norm: &LayerNorm,
    dropout: &Dropout,
    x: Tensor<3>,
    branch: Tensor<3>,
) -> Tensor<3> {
    ops::residual_norm::forward(norm, LAYER_NORM_EPSILON, dropout, x, branch)
}

/// `x + dropout(branch)` ([`ops::dropout`]).
fn residual(dropout: &Dropout, x: Tensor<3>, branch: Tensor<3>) -> Tensor<3> {
    x + ops::dropout::forward(dropout, branch)
}

fn layer_norm(d: usize, device: &Device) -> LayerNorm {
    LayerNormConfig::new(d)
        .with_epsilon(LAYER_NORM_EPSILON)
        .init(device)
}

/// One encoder block: self-attention and feed-forward, each with a residual and a norm.
#[derive(Module, Debug)]
pub struct EncoderLayer {
    /// Self-attention.
    pub self_attn: MultiHeadAttention,
    /// Feed-forward block (`linear1`, `linear2`).
    pub ff: FeedForward,
    /// Norm around the attention.
    pub norm1: LayerNorm,
    /// Norm around the feed-forward block.
    pub norm2: LayerNorm,
    /// Dropout on the attention output.
    pub dropout1: Dropout,
    /// Dropout on the feed-forward output.
    pub dropout2: Dropout,
    /// Pre-norm wiring instead of post-norm.
    pub pre_norm: bool,
}

impl EncoderLayer {
    fn new(config: &ActConfig, init: WeightInit, device: &Device) -> Self {
        Self {
            self_attn: MultiHeadAttention::new(
                config.dim_model,
                config.n_heads,
                config.dropout,
                init,
                device,
            ),
            ff: FeedForward::new(config, init, device),
            norm1: layer_norm(config.dim_model, device),
            norm2: layer_norm(config.dim_model, device),
            dropout1: DropoutConfig::new(config.dropout).init(),
            dropout2: DropoutConfig::new(config.dropout).init(),
            pre_norm: config.pre_norm,
        }
    }

    /// `x [B, L, D]`, positions `[1 or B, L, D]`, padding mask `[B, L]` → `[B, L, D]`.
    pub fn forward(
        &self,
        x: Tensor<3>,
        pos: Option<&Tensor<3>>,
        mask: Option<Tensor<2, Bool>>,
    ) -> Tensor<3> {
        if self.pre_norm {
            let h = self.norm1.forward(x.clone());
            let qk = with_pos(h.clone(), pos);
            let x = residual(
                &self.dropout1,
                x,
                self.self_attn.forward(qk.clone(), qk, h, mask),
            );
            let h = self.norm2.forward(x.clone());
            residual(&self.dropout2, x, self.ff.forward(h))
        } else {
            let qk = with_pos(x.clone(), pos);
            let att = self.self_attn.forward(qk.clone(), qk, x.clone(), mask);
            let x = residual_norm(&self.norm1, &self.dropout1, x, att);
            residual_norm(&self.norm2, &self.dropout2, x.clone(), self.ff.forward(x))
        }
    }
}

/// A stack of encoder layers, with a final norm only in pre-norm mode (LeRobot `ACTEncoder`).
#[derive(Module, Debug)]
pub struct Encoder {
    /// The layers, applied in order.
    pub layers: Vec<EncoderLayer>,
    /// Final norm (pre-norm only; post-norm has `nn.Identity` there).
    pub norm: Option<LayerNorm>,
}

impl Encoder {
    /// `n_layers` layers of the sizes in `config`, weights initialized by `init`.
    pub fn new(config: &ActConfig, n_layers: usize, init: WeightInit, device: &Device) -> Self {
        Self {
            layers: (0..n_layers)
                .map(|_| EncoderLayer::new(config, init, device))
                .collect(),
            norm: config
                .pre_norm
                .then(|| layer_norm(config.dim_model, device)),
        }
    }

    /// Run every layer with the same positions and padding mask.
    pub fn forward(
        &self,
        x: Tensor<3>,
        pos: Option<&Tensor<3>>,
        mask: Option<Tensor<2, Bool>>,
    ) -> Tensor<3> {
        let x = self
            .layers
            .iter()
            .fold(x, |x, layer| layer.forward(x, pos, mask.clone()));
        match &self.norm {
            Some(norm) => norm.forward(x),
            None => x,
        }
    }
}

/// One decoder block: self-attention, cross-attention to the encoder, feed-forward.
#[derive(Module, Debug)]
pub struct DecoderLayer {
    /// Self-attention over the queries.
    pub self_attn: MultiHeadAttention,
    /// Cross-attention (LeRobot `multihead_attn`).
    pub multihead_attn: MultiHeadAttention,
    /// Feed-forward block.
    pub ff: FeedForward,
    /// Norm around the self-attention.
    pub norm1: LayerNorm,
    /// Norm around the cross-attention.
    pub norm2: LayerNorm,
    /// Norm around the feed-forward block.
    pub norm3: LayerNorm,
    /// Dropout on the self-attention output.
    pub dropout1: Dropout,
    /// Dropout on the cross-attention output.
    pub dropout2: Dropout,
    /// Dropout on the feed-forward output.
    pub dropout3: Dropout,
    /// Pre-norm wiring instead of post-norm.
    pub pre_norm: bool,
}

/// What the decoder attends to: encoder output and its positions, plus the query positions.
pub struct DecoderContext<'a> {
    /// Encoder output `[B, Le, D]`.
    pub memory: &'a Tensor<3>,
    /// Encoder positions `[1 or B, Le, D]`.
    pub memory_pos: &'a Tensor<3>,
    /// Query positions `[1 or B, Lq, D]`.
    pub query_pos: &'a Tensor<3>,
}

impl DecoderLayer {
    fn new(config: &ActConfig, device: &Device) -> Self {
        let init = WeightInit::Xavier;
        let attn = || {
            MultiHeadAttention::new(
                config.dim_model,
                config.n_heads,
                config.dropout,
                init,
                device,
            )
        };
        let dropout = || DropoutConfig::new(config.dropout).init();
        Self {
            self_attn: attn(),
            multihead_attn: attn(),
            ff: FeedForward::new(config, init, device),
            norm1: layer_norm(config.dim_model, device),
            norm2: layer_norm(config.dim_model, device),
            norm3: layer_norm(config.dim_model, device),
            dropout1: dropout(),
            dropout2: dropout(),
            dropout3: dropout(),
            pre_norm: config.pre_norm,
        }
    }

    fn cross(&self, x: Tensor<3>, ctx: &DecoderContext) -> Tensor<3> {
        let q = with_pos(x, Some(ctx.query_pos));
        let k = with_pos(ctx.memory.clone(), Some(ctx.memory_pos));
        self.multihead_attn.forward(q, k, ctx.memory.clone(), None)
    }

    /// `x [B, Lq, D]` → `[B, Lq, D]`.
    pub fn forward(&self, x: Tensor<3>, ctx: &DecoderContext) -> Tensor<3> {
        let self_att = |h: Tensor<3>| {
            let qk = with_pos(h.clone(), Some(ctx.query_pos));
            self.self_attn.forward(qk.clone(), qk, h, None)
        };
        if self.pre_norm {
            let x = residual(&self.dropout1, x.clone(), self_att(self.norm1.forward(x)));
            let x = residual(
                &self.dropout2,
                x.clone(),
                self.cross(self.norm2.forward(x), ctx),
            );
            residual(
                &self.dropout3,
                x.clone(),
                self.ff.forward(self.norm3.forward(x)),
            )
        } else {
            let x = residual_norm(&self.norm1, &self.dropout1, x.clone(), self_att(x));
            let x = residual_norm(&self.norm2, &self.dropout2, x.clone(), self.cross(x, ctx));
            residual_norm(&self.norm3, &self.dropout3, x.clone(), self.ff.forward(x))
        }
    }
}

/// A stack of decoder layers followed by a final norm (LeRobot `ACTDecoder`).
#[derive(Module, Debug)]
pub struct Decoder {
    /// The layers, applied in order.
    pub layers: Vec<DecoderLayer>,
    /// Final norm.
    pub norm: LayerNorm,
}

impl Decoder {
    /// `config.n_decoder_layers` layers, Xavier-initialized as LeRobot does.
    pub fn new(config: &ActConfig, device: &Device) -> Self {
        Self {
            layers: (0..config.n_decoder_layers)
                .map(|_| DecoderLayer::new(config, device))
                .collect(),
            norm: layer_norm(config.dim_model, device),
        }
    }

    /// Run every layer, then the final norm.
    pub fn forward(&self, x: Tensor<3>, ctx: &DecoderContext) -> Tensor<3> {
        let x = self.layers.iter().fold(x, |x, layer| layer.forward(x, ctx));
        self.norm.forward(x)
    }
}
