//! ACT's transformer at inference (encoder, decoder, final norm, action head) on
//! [`super::sgemm`], with residuals added in the products' output and the norms in place.
//!
//! Why: after the trunk moved to [`super::sgemm`], burn flex's matmul (the `gemm` crate) under
//! the encoder's projections and feed-forward was a quarter of ACT's latency. Built only for
//! what ACT runs at inference (post-norm, ReLU, no padding mask, dropout off); any other
//! configuration keeps the burn modules. Checked against them in `tests/fast_act.rs`.

use burn::nn::{LayerNorm, Linear};
use rayon::prelude::*;
use zm_model::act::Act;
use zm_model::act::attention::MultiHeadAttention;
use zm_model::act::config::FeedForwardActivation;
use zm_model::act::transformer::{DecoderLayer, EncoderLayer, FeedForward, LAYER_NORM_EPSILON};

use super::conv::{recycle, take};
use super::sgemm::{self, Epilogue, Lhs, PackedRhs, Run};

fn host<const D: usize>(t: burn::tensor::Tensor<D>) -> Option<Vec<f32>> {
    t.into_data().try_into_vec::<f32>().ok()
}

/// `x·W + b` with `W` packed.
#[derive(Debug, Clone)]
struct Dense {
    weight: PackedRhs,
    bias: Vec<f32>,
}

impl Dense {
    fn new(linear: &Linear) -> Option<Self> {
        let [k, n] = linear.weight.val().dims();
        let bias = match &linear.bias {
            Some(b) => host(b.val())?,
            None => vec![0.0; n],
        };
        let weight = PackedRhs::new(&host(linear.weight.val())?, k, n)?;
        Some(Self { weight, bias })
    }

    fn width(&self) -> usize {
        self.weight.n()
    }

    /// `x [rows, k] → relu?(x·W + b (+ residual))`, `[rows, n]`.
    fn forward(&self, x: &[f32], residual: Option<&[f32]>, relu: bool) -> Vec<f32> {
        let (k, n) = (self.weight.k(), self.weight.n());
        let rows = x.len() / k;
        let mut out = take(rows * n);
        let offsets = Lhs::dense_offsets(rows, k);
        let lhs = Lhs {
            data: x,
            row_offsets: &offsets,
            runs: &ONE_RUN,
            run_len: k,
        };
        let epilogue = Epilogue {
            bias: Some(&self.bias),
            residual,
            relu,
        };
        sgemm::gemm(&lhs, &self.weight, &mut out, n, epilogue);
        out
    }
}

/// A dense left-hand side is one run from each row's start.
const ONE_RUN: [Run; 1] = [Run {
    offset: 0,
    rhs_row: 0,
}];

/// Layer norm over the last dimension, in place.
#[derive(Debug, Clone)]
struct Norm {
    gamma: Vec<f32>,
    beta: Vec<f32>,
}

impl Norm {
    fn new(norm: &LayerNorm) -> Option<Self> {
        let gamma = host(norm.gamma.val())?;
        let beta = match &norm.beta {
            Some(b) => host(b.val())?,
            None => vec![0.0; gamma.len()],
        };
        Some(Self { gamma, beta })
    }

    fn apply(&self, x: &mut [f32]) {
        let d = self.gamma.len();
        x.par_chunks_mut(d).for_each(|row| {
            let mean = row.iter().sum::<f32>() / d as f32;
            let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
            let inv = 1.0 / (var + LAYER_NORM_EPSILON as f32).sqrt();
            for ((v, g), b) in row.iter_mut().zip(&self.gamma).zip(&self.beta) {
                *v = (*v - mean) * inv * g + b;
            }
        });
    }
}

/// Multi-head attention with its output projection.
#[derive(Debug, Clone)]
struct Attention {
    q: Dense,
    k: Dense,
    v: Dense,
    out: Dense,
    heads: usize,
}

/// The attention's inputs, `[batch, rows, d]` each.
struct AttentionInputs<'a> {
    query: &'a [f32],
    key: &'a [f32],
    value: &'a [f32],
    batch: usize,
}

impl Attention {
    fn new(att: &MultiHeadAttention) -> Option<Self> {
        Some(Self {
            q: Dense::new(&att.q_proj)?,
            k: Dense::new(&att.k_proj)?,
            v: Dense::new(&att.v_proj)?,
            out: Dense::new(&att.out_proj)?,
            heads: att.n_heads,
        })
    }

    /// `out_proj(softmax(q·kᵀ/√d_head)·v) + residual`, `[batch, lq, d]`.
    fn forward(&self, inputs: &AttentionInputs<'_>, residual: &[f32]) -> Vec<f32> {
        let q = self.q.forward(inputs.query, None, false);
        let k = self.k.forward(inputs.key, None, false);
        let v = self.v.forward(inputs.value, None, false);
        let d = self.q.width();
        let (lq, lk) = (q.len() / (inputs.batch * d), k.len() / (inputs.batch * d));
        let hd = d / self.heads;
        let pairs: Vec<(usize, Vec<f32>)> = (0..inputs.batch * self.heads)
            .into_par_iter()
            .map(|pair| {
                let (b, h) = (pair / self.heads, pair % self.heads);
                let col = h * hd;
                let q_rows: Vec<usize> = (0..lq).map(|i| (b * lq + i) * d + col).collect();
                let keys_t = PackedRhs::from_fn(hd, lk, |c, j| k[(b * lk + j) * d + col + c])
                    .expect("AVX-512 was found when the transformer was built");
                let mut scores = vec![0.0f32; lq * lk];
                let lhs = Lhs {
                    data: &q,
                    row_offsets: &q_rows,
                    runs: &ONE_RUN,
                    run_len: hd,
                };
                sgemm::gemm_on_this_thread(&lhs, &keys_t, &mut scores, lk, Epilogue::default());
                softmax_rows(&mut scores, lk, 1.0 / (hd as f32).sqrt());
                let values = PackedRhs::from_fn(lk, hd, |j, c| v[(b * lk + j) * d + col + c])
                    .expect("AVX-512 was found when the transformer was built");
                let mut context = vec![0.0f32; lq * hd];
                let weights = Lhs {
                    data: &scores,
                    row_offsets: &Lhs::dense_offsets(lq, lk),
                    runs: &ONE_RUN,
                    run_len: lk,
                };
                sgemm::gemm_on_this_thread(
                    &weights,
                    &values,
                    &mut context,
                    hd,
                    Epilogue::default(),
                );
                (pair, context)
            })
            .collect();
        let mut context = take(inputs.batch * lq * d);
        for (pair, part) in pairs {
            let (b, h) = (pair / self.heads, pair % self.heads);
            for (i, row) in part.chunks_exact(hd).enumerate() {
                context[(b * lq + i) * d + h * hd..][..hd].copy_from_slice(row);
            }
        }
        recycle(q);
        recycle(k);
        recycle(v);
        let out = self.out.forward(&context, Some(residual), false);
        recycle(context);
        out
    }
}

/// `norm(x + attention(x + pos, x + pos, x))`: the self-attention sub-layer of both blocks,
/// post-norm. Consumes `x`.
fn self_attention_sublayer(
    attention: &Attention,
    norm: &Norm,
    x: Vec<f32>,
    pos: &[f32],
    batch: usize,
) -> Vec<f32> {
    let qk = plus_positions(&x, pos);
    let inputs = AttentionInputs {
        query: &qk,
        key: &qk,
        value: &x,
        batch,
    };
    let mut h = attention.forward(&inputs, &x);
    recycle(qk);
    recycle(x);
    norm.apply(&mut h);
    h
}

/// `softmax(scale · row)` for every row of `width`, in place.
fn softmax_rows(x: &mut [f32], width: usize, scale: f32) {
    for row in x.chunks_exact_mut(width) {
        let max = row.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v)) * scale;
        let mut sum = 0.0;
        for v in row.iter_mut() {
            *v = (*v * scale - max).exp();
            sum += *v;
        }
        row.iter_mut().for_each(|v| *v /= sum);
    }
}

/// `linear2(relu(linear1(x))) + x`.
#[derive(Debug, Clone)]
struct Mlp {
    up: Dense,
    down: Dense,
}

impl Mlp {
    fn new(ff: &FeedForward) -> Option<Self> {
        matches!(ff.activation, FeedForwardActivation::Relu).then_some(())?;
        Some(Self {
            up: Dense::new(&ff.linear1)?,
            down: Dense::new(&ff.linear2)?,
        })
    }

    fn forward_plus_input(&self, x: &[f32]) -> Vec<f32> {
        let hidden = self.up.forward(x, None, true);
        let out = self.down.forward(&hidden, Some(x), false);
        recycle(hidden);
        out
    }
}

/// `x + pos`, with `pos` `[rows, d]` repeated over the batch.
fn plus_positions(x: &[f32], pos: &[f32]) -> Vec<f32> {
    let mut out = take(x.len());
    for (dst, (src, p)) in out
        .chunks_exact_mut(pos.len())
        .zip(x.chunks_exact(pos.len()).map(|s| (s, pos)))
    {
        for ((o, a), b) in dst.iter_mut().zip(src).zip(p) {
            *o = a + b;
        }
    }
    out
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
            attention: Attention::new(&layer.self_attn)?,
            mlp: Mlp::new(&layer.ff)?,
            norm1: Norm::new(&layer.norm1)?,
            norm2: Norm::new(&layer.norm2)?,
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
            self_attention: Attention::new(&layer.self_attn)?,
            cross_attention: Attention::new(&layer.multihead_attn)?,
            mlp: Mlp::new(&layer.ff)?,
            norms: [
                Norm::new(&layer.norm1)?,
                Norm::new(&layer.norm2)?,
                Norm::new(&layer.norm3)?,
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
    /// GELU, a final encoder norm) or the CPU has no AVX-512.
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
            decoder_norm: Norm::new(&act.decoder.norm)?,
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
