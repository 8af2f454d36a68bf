//! ACT's transformer pieces at inference on [`zm_sgemm`] with the weights packed once: linear
//! layers with the bias, a residual and a ReLU in the products' output, layer norms in place,
//! multi-head attention and the ReLU feed-forward block, on host slices (`[rows, d]`,
//! row-major). `zm-infer` builds ACT's encoder and decoder from them.
//!
//! Why: after the trunk moved to zm-sgemm, burn flex's matmul (the `gemm` crate) under the
//! encoder's projections and feed-forward was a quarter of ACT's latency. Built only for what
//! ACT runs at inference (post-norm, ReLU, no padding mask, dropout off); `zm-infer` keeps the
//! burn modules for any other configuration, and checks these against them
//! (`infer/tests/fast_act.rs`).

use burn::nn::{LayerNorm, Linear};
use rayon::prelude::*;
use zm_conv::{recycle, take};
use zm_sgemm::{self as sgemm, Epilogue, Lhs, PackedRhs, Run};

fn host<const D: usize>(t: burn::tensor::Tensor<D>) -> Option<Vec<f32>> {
    t.into_data().try_into_vec::<f32>().ok()
}

/// `x·W + b` with `W` packed.
#[derive(Debug, Clone)]
pub struct Dense {
    weight: PackedRhs,
    bias: Vec<f32>,
}

impl Dense {
    /// `linear` packed, or `None` off f32 or under `ZM_ISA=scalar`.
    pub fn new(linear: &Linear) -> Option<Self> {
        let [k, n] = linear.weight.val().dims();
        let bias = match &linear.bias {
            Some(b) => host(b.val())?,
            None => vec![0.0; n],
        };
        let weight = PackedRhs::new(&host(linear.weight.val())?, k, n)?;
        Some(Self { weight, bias })
    }

    /// Output columns.
    pub fn width(&self) -> usize {
        self.weight.n()
    }

    /// `x [rows, k] → relu?(x·W + b (+ residual))`, `[rows, n]`.
    pub fn forward(&self, x: &[f32], residual: Option<&[f32]>, relu: bool) -> Vec<f32> {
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
pub struct Norm {
    gamma: Vec<f32>,
    beta: Vec<f32>,
    epsilon: f32,
}

impl Norm {
    /// `norm` with its `epsilon` (burn keeps the module's own private), or `None` off f32.
    pub fn new(norm: &LayerNorm, epsilon: f64) -> Option<Self> {
        let gamma = host(norm.gamma.val())?;
        let beta = match &norm.beta {
            Some(b) => host(b.val())?,
            None => vec![0.0; gamma.len()],
        };
        Some(Self {
            gamma,
            beta,
            epsilon: epsilon as f32,
        })
    }

    /// Normalize every row of `x`.
    pub fn apply(&self, x: &mut [f32]) {
        let d = self.gamma.len();
        x.par_chunks_mut(d).for_each(|row| {
            let mean = row.iter().sum::<f32>() / d as f32;
            let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
            let inv = 1.0 / (var + self.epsilon).sqrt();
            for ((v, g), b) in row.iter_mut().zip(&self.gamma).zip(&self.beta) {
                *v = (*v - mean) * inv * g + b;
            }
        });
    }
}

/// Multi-head attention with its output projection.
#[derive(Debug, Clone)]
pub struct Attention {
    q: Dense,
    k: Dense,
    v: Dense,
    out: Dense,
    heads: usize,
}

/// The attention's inputs, `[batch, rows, d]` each.
pub struct AttentionInputs<'a> {
    /// Queries, before their projection.
    pub query: &'a [f32],
    /// Keys, before their projection.
    pub key: &'a [f32],
    /// Values, before their projection.
    pub value: &'a [f32],
    /// Batch size.
    pub batch: usize,
}

impl Attention {
    /// The query, key, value and output projections, packed, over `heads` heads.
    pub fn new([q, k, v, out]: [&Linear; 4], heads: usize) -> Option<Self> {
        Some(Self {
            q: Dense::new(q)?,
            k: Dense::new(k)?,
            v: Dense::new(v)?,
            out: Dense::new(out)?,
            heads,
        })
    }

    /// `out_proj(softmax(q·kᵀ/√d_head)·v) + residual`, `[batch, lq, d]`.
    pub fn forward(&self, inputs: &AttentionInputs<'_>, residual: &[f32]) -> Vec<f32> {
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
                    .expect("a packed ISA was active when the transformer was built");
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
                    .expect("a packed ISA was active when the transformer was built");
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
pub fn self_attention_sublayer(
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
pub struct Mlp {
    up: Dense,
    down: Dense,
}

impl Mlp {
    /// The ReLU block of `linear1` and `linear2`, packed.
    pub fn new(linear1: &Linear, linear2: &Linear) -> Option<Self> {
        Some(Self {
            up: Dense::new(linear1)?,
            down: Dense::new(linear2)?,
        })
    }

    /// `linear2(relu(linear1(x))) + x`.
    pub fn forward_plus_input(&self, x: &[f32]) -> Vec<f32> {
        let hidden = self.up.forward(x, None, true);
        let out = self.down.forward(&hidden, Some(x), false);
        recycle(hidden);
        out
    }
}

/// `x + pos`, with `pos` `[rows, d]` repeated over the batch.
pub fn plus_positions(x: &[f32], pos: &[f32]) -> Vec<f32> {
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
