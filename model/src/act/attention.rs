//! Multi-head attention as `torch.nn.MultiheadAttention` computes it, batch-first.
//!
//! burn's own `MultiHeadAttention` takes one input for query and key; ACT adds positions to the
//! query and key only (`q = k = x + pos`, `v = x`), so the three inputs are separate here.
//! The packed PyTorch `in_proj_weight` (3d × d) splits into `q_proj`, `k_proj`, `v_proj`.

use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, Linear};
use burn::tensor::activation::softmax;
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::{Bool, Device, Tensor};

use super::attention_core::{self, attention_core};
use super::init::{WeightInit, linear, zero_bias};
use crate::dropout::flex_mask;
use crate::row_linear;

/// Scaled dot-product attention over `n_heads` heads, with dropout on the attention weights.
#[derive(Module, Debug)]
pub struct MultiHeadAttention {
    /// Query projection (rows `0..d` of PyTorch's `in_proj_weight`).
    pub q_proj: Linear,
    /// Key projection (rows `d..2d`).
    pub k_proj: Linear,
    /// Value projection (rows `2d..3d`).
    pub v_proj: Linear,
    /// Output projection (`out_proj`).
    pub out_proj: Linear,
    /// Dropout on the attention weights (training only).
    pub dropout: Dropout,
    /// Number of heads.
    pub n_heads: usize,
}

impl MultiHeadAttention {
    /// `d_model` wide, `n_heads` heads, initialized as PyTorch initializes
    /// `nn.MultiheadAttention`: the packed 3d × d `in_proj_weight` Xavier-uniform (so gain 1/√2
    /// on each d × d slice), zero biases, and `out_proj.weight` Kaiming-uniform, or
    /// Xavier-uniform under [`WeightInit::Xavier`] (LeRobot re-initializes the weights of the
    /// main encoder and decoder that way).
    pub fn new(
        d_model: usize,
        n_heads: usize,
        dropout: f64,
        init: WeightInit,
        device: &Device,
    ) -> Self {
        let in_proj = || {
            let packed = WeightInit::Xavier.with_gain(std::f64::consts::FRAC_1_SQRT_2);
            zero_bias(linear(d_model, d_model, packed.initializer(), device))
        };
        Self {
            q_proj: in_proj(),
            k_proj: in_proj(),
            v_proj: in_proj(),
            out_proj: zero_bias(linear(d_model, d_model, init.initializer(), device)),
            dropout: DropoutConfig::new(dropout).init(),
            n_heads,
        }
    }

    /// `query [B, Lq, D]`, `key` and `value [B, Lk, D]` → `[B, Lq, D]`.
    ///
    /// `key_padding_mask [B, Lk]` is `true` where a key is padding and must get no weight.
    /// Off the autodiff device (inference, where dropout does nothing) this runs burn's fused
    /// attention kernel; otherwise softmax(q·kᵀ/√d_head) with dropout, step by step.
    pub fn forward(
        &self,
        query: Tensor<3>,
        key: Tensor<3>,
        value: Tensor<3>,
        key_padding_mask: Option<Tensor<2, Bool>>,
    ) -> Tensor<3> {
        let [b, lq, d] = query.dims();
        let lk = key.dims()[1];
        let (h, hd) = (self.n_heads, d / self.n_heads);
        let (q, k, v) = (
            row_linear::forward(&self.q_proj, query),
            row_linear::forward(&self.k_proj, key),
            row_linear::forward(&self.v_proj, value),
        );
        let mask = attention_core::available()
            .then(|| flex_mask(&self.dropout, &q.device()))
            .flatten();
        if let Some(dropout) = mask {
            // Training on flex: every head in one op, read in place from the projections.
            let context = attention_core((q, k, v), key_padding_mask, h, dropout);
            return row_linear::forward(&self.out_proj, context);
        }
        let heads = |x: Tensor<3>, l: usize| x.reshape([b, l, h, hd]).swap_dims(1, 2);
        let (q, k, v) = (heads(q, lq), heads(k, lk), heads(v, lk));
        let mask = key_padding_mask.map(|m| m.reshape([b, 1, 1, lk]).expand([b, h, lq, lk]));
        let context = if q.device().is_autodiff() {
            self.attend_stepwise(q, k, v, mask)
        } else {
            attention(q, k, v, mask, None, AttentionModuleOptions::default())
        };
        self.out_proj
            .forward(context.swap_dims(1, 2).reshape([b, lq, d]))
    }

    /// Per-head `softmax(q·kᵀ/√d_head) · v` on `[B, H, L, d_head]`, with dropout on the weights
    /// and `-inf` where `mask` is `true`.
    fn attend_stepwise(
        &self,
        q: Tensor<4>,
        k: Tensor<4>,
        v: Tensor<4>,
        mask: Option<Tensor<4, Bool>>,
    ) -> Tensor<4> {
        let hd = q.dims()[3];
        let scores = q.matmul(k.swap_dims(2, 3)) * (1.0 / (hd as f64).sqrt());
        let scores = match mask {
            Some(mask) => scores.mask_fill(mask, f32::NEG_INFINITY),
            None => scores,
        };
        crate::dropout::dropout(&self.dropout, softmax(scores, 3)).matmul(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Distribution, TensorData};

    /// A direct per-head loop, for comparison.
    fn reference(
        att: &MultiHeadAttention,
        q: &[f32],
        k: &[f32],
        lq: usize,
        lk: usize,
        d: usize,
    ) -> Vec<f32> {
        let dev = Device::flex();
        let lin = |l: &Linear, x: &[f32], n: usize| {
            let t = Tensor::<2>::from_data(TensorData::new(x.to_vec(), [n, d]), &dev);
            l.forward(t).into_data().try_into_vec::<f32>().unwrap()
        };
        let (qp, kp, vp) = (
            lin(&att.q_proj, q, lq),
            lin(&att.k_proj, k, lk),
            lin(&att.v_proj, k, lk),
        );
        let hd = d / att.n_heads;
        let mut ctx = vec![0.0f32; lq * d];
        for h in 0..att.n_heads {
            for i in 0..lq {
                let s: Vec<f32> = (0..lk)
                    .map(|j| {
                        (0..hd)
                            .map(|c| qp[i * d + h * hd + c] * kp[j * d + h * hd + c])
                            .sum::<f32>()
                            / (hd as f32).sqrt()
                    })
                    .collect();
                let m = s.iter().cloned().fold(f32::MIN, f32::max);
                let e: Vec<f32> = s.iter().map(|x| (x - m).exp()).collect();
                let z: f32 = e.iter().sum();
                for j in 0..lk {
                    for c in 0..hd {
                        ctx[i * d + h * hd + c] += e[j] / z * vp[j * d + h * hd + c];
                    }
                }
            }
        }
        lin(&att.out_proj, &ctx, lq)
    }

    #[test]
    fn matches_a_per_head_loop() {
        let dev = Device::flex();
        let (lq, lk, d) = (3, 5, 8);
        let mut att = MultiHeadAttention::new(d, 2, 0.0, WeightInit::Xavier, &dev);
        att.q_proj.bias = Some(burn::module::Param::from_tensor(Tensor::random(
            [d],
            Distribution::Default,
            &dev,
        )));
        let q = Tensor::<3>::random([1, lq, d], Distribution::Default, &dev);
        let k = Tensor::<3>::random([1, lk, d], Distribution::Default, &dev);
        let out = att
            .forward(q.clone(), k.clone(), k.clone(), None)
            .into_data()
            .try_into_vec::<f32>()
            .unwrap();
        let qv = q.into_data().try_into_vec::<f32>().unwrap();
        let kv = k.into_data().try_into_vec::<f32>().unwrap();
        let want = reference(&att, &qv, &kv, lq, lk, d);
        let diff = crate::parity::max_abs_diff(&out, &want);
        assert!(diff < 1e-5, "{diff}");
    }

    #[test]
    fn fused_and_stepwise_paths_agree() {
        let dev = Device::flex();
        let att = MultiHeadAttention::new(8, 2, 0.0, WeightInit::Xavier, &dev);
        let r = |s: [usize; 4]| Tensor::<4>::random(s, Distribution::Default, &dev);
        let (q, k, v) = (r([2, 2, 3, 4]), r([2, 2, 5, 4]), r([2, 2, 5, 4]));
        let pad = vec![
            false, false, false, true, true, false, false, false, false, true,
        ];
        let mask = Tensor::<2, Bool>::from_bool(TensorData::new(pad, [2, 5]), &dev)
            .reshape([2, 1, 1, 5])
            .expand([2, 2, 3, 5]);
        let step = att.attend_stepwise(q.clone(), k.clone(), v.clone(), Some(mask.clone()));
        let fused = attention(q, k, v, Some(mask), None, AttentionModuleOptions::default());
        let diff = (step - fused).abs().max().into_scalar::<f32>();
        assert!(diff < 1e-6, "{diff}");
    }

    #[test]
    fn padded_keys_get_no_weight() {
        let dev = Device::flex();
        let (lk, d) = (4, 8);
        let att = MultiHeadAttention::new(d, 2, 0.0, WeightInit::Xavier, &dev);
        let q = Tensor::<3>::random([1, 2, d], Distribution::Default, &dev);
        let k = Tensor::<3>::random([1, lk, d], Distribution::Default, &dev);
        let mask = Tensor::<2, Bool>::from_bool(
            TensorData::new(vec![false, false, true, true], [1, lk]),
            &dev,
        );
        let masked = att.forward(q.clone(), k.clone(), k.clone(), Some(mask));
        let short = k.slice([0..1, 0..2, 0..d]);
        let cut = att.forward(q, short.clone(), short, None);
        let diff = (masked - cut).abs().max().into_scalar::<f32>();
        assert!(diff < 1e-5, "{diff}");
    }
}
