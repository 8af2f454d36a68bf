//! ACT's transformer at inference (encoder, decoder, final norm, action head) on
//! [`zm_kernels::packed`] ([`super::sgemm`] with the weights packed once), with residuals
//! added in the products' output and the norms in place: this module reads zm-model's
//! [`Act`] into those pieces.
//!
//! Why: after the trunk moved to [`super::sgemm`], burn flex's matmul (the `gemm` crate) under
//! the encoder's projections and feed-forward was a quarter of ACT's latency. Built only for
//! what ACT runs at inference (post-norm, ReLU, no padding mask, dropout off); any other
//! configuration keeps the burn modules. Checked against them in `tests/fast_act.rs`.

use zm_kernels::packed::{
    Attention, AttentionInputs, Dense, Mlp, Norm, plus_positions, self_attention_sublayer,
};
use zm_model::act::Act;
use zm_model::act::attention::MultiHeadAttention;
use zm_model::act::config::FeedForwardActivation;
use zm_model::act::transformer::{DecoderLayer, EncoderLayer, FeedForward, LAYER_NORM_EPSILON};

use super::conv::{recycle, take};

fn attention(att: &MultiHeadAttention) -> Option<Attention> {
    let projections = [&att.q_proj, &att.k_proj, &att.v_proj, &att.out_proj];
    Attention::new(projections, att.n_heads)
}

fn mlp(ff: &FeedForward) -> Option<Mlp> {
    matches!(ff.activation, FeedForwardActivation::Relu).then_some(())?;
    Mlp::new(&ff.linear1, &ff.linear2)
}

fn norm(norm: &burn::nn::LayerNorm) -> Option<Norm> {
    Norm::new(norm, LAYER_NORM_EPSILON)
}

#[derive(Debug, Clone)]
struct EncoderBlock {
    attention: Attention,
    mlp: Mlp,
    norm1: Norm,
    norm2: Norm,
}

impl EncoderBlock {
    fn new(layer: &EncoderLayer) -> Option<Self> {
        (!layer.pre_norm).then_some(())?;
        Some(Self {
            attention: attention(&layer.self_attn)?,
            mlp: mlp(&layer.ff)?,
            norm1: norm(&layer.norm1)?,
            norm2: norm(&layer.norm2)?,
        })
    }

    /// Post-norm: `x = norm1(x + attn(x + pos, x + pos, x)); norm2(x + mlp(x))`.
    fn forward(&self, x: Vec<f32>, pos: &[f32], batch: usize) -> Vec<f32> {
        let h = self_attention_sublayer(&self.attention, &self.norm1, x, pos, batch);
        let mut out = self.mlp.forward_plus_input(&h);
        recycle(h);
        self.norm2.apply(&mut out);
        out
    }
}

#[derive(Debug, Clone)]
struct DecoderBlock {
    self_attention: Attention,
    cross_attention: Attention,
    mlp: Mlp,
    norms: [Norm; 3],
}

/// The decoder's view of the encoder: its output, and its output plus positions (the keys).
struct Memory<'a> {
    values: &'a [f32],
    keys: &'a [f32],
}

impl DecoderBlock {
    fn new(layer: &DecoderLayer) -> Option<Self> {
        (!layer.pre_norm).then_some(())?;
        Some(Self {
            self_attention: attention(&layer.self_attn)?,
            cross_attention: attention(&layer.multihead_attn)?,
            mlp: mlp(&layer.ff)?,
            norms: [
                norm(&layer.norm1)?,
                norm(&layer.norm2)?,
                norm(&layer.norm3)?,
            ],
        })
    }

    /// Post-norm self-attention, cross-attention and MLP, as `DecoderLayer::forward`.
    fn forward(&self, x: Vec<f32>, query_pos: &[f32], memory: &Memory, batch: usize) -> Vec<f32> {
        let h = self_attention_sublayer(&self.self_attention, &self.norms[0], x, query_pos, batch);
        let q = plus_positions(&h, query_pos);
        let cross = AttentionInputs {
            query: &q,
            key: memory.keys,
            value: memory.values,
            batch,
        };
        let mut h2 = self.cross_attention.forward(&cross, &h);
        recycle(q);
        recycle(h);
        self.norms[1].apply(&mut h2);
        let mut out = self.mlp.forward_plus_input(&h2);
        recycle(h2);
        self.norms[2].apply(&mut out);
        out
    }
}

/// The transformer and action head of an ACT, packed for inference.
#[derive(Debug, Clone)]
pub struct FastTransformer {
    encoder: Vec<EncoderBlock>,
    decoder: Vec<DecoderBlock>,
    decoder_norm: Norm,
    action_head: Dense,
}

/// The transformer's inputs, host-side.
pub struct TransformerInputs<'a> {
    /// Encoder tokens `[batch, tokens, d]` (latent, state, then pixels).
    pub tokens: Vec<f32>,
    /// Their positions `[tokens, d]`, the same for every batch element.
    pub positions: &'a [f32],
    /// The decoder's query positions `[chunk, d]`.
    pub query_positions: &'a [f32],
    /// Batch size.
    pub batch: usize,
}

impl FastTransformer {
    /// Pack `act`'s transformer, or `None` when it is not what this path covers (pre-norm,
    /// GELU, a final encoder norm) or `ZM_ISA=scalar`.
    pub fn new(act: &Act) -> Option<Self> {
        act.encoder.norm.is_none().then_some(())?;
        Some(Self {
            encoder: act
                .encoder
                .layers
                .iter()
                .map(EncoderBlock::new)
                .collect::<Option<_>>()?,
            decoder: act
                .decoder
                .layers
                .iter()
                .map(DecoderBlock::new)
                .collect::<Option<_>>()?,
            decoder_norm: norm(&act.decoder.norm)?,
            action_head: Dense::new(&act.action_head)?,
        })
    }

    /// Actions `[batch, chunk, action_dim]` (row-major), the decoder's queries starting at 0.
    pub fn forward(&self, inputs: TransformerInputs<'_>) -> Vec<f32> {
        let batch = inputs.batch;
        let memory = self.encoder.iter().fold(inputs.tokens, |x, block| {
            block.forward(x, inputs.positions, batch)
        });
        let keys = plus_positions(&memory, inputs.positions);
        let context = Memory {
            values: &memory,
            keys: &keys,
        };
        let mut queries = take(batch * inputs.query_positions.len());
        queries.fill(0.0);
        let mut x = self.decoder.iter().fold(queries, |x, block| {
            block.forward(x, inputs.query_positions, &context, batch)
        });
        self.decoder_norm.apply(&mut x);
        let actions = self.action_head.forward(&x, None, false);
        recycle(x);
        recycle(keys);
        recycle(memory);
        actions
    }
}
