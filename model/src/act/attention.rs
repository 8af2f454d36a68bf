//! Multi-head attention as `torch.nn.MultiheadAttention` computes it, batch-first.
//!
//! burn's own `MultiHeadAttention` takes one input for query and key; ACT adds positions to the
//! query and key only (`q = k = x + pos`, `v = x`), so the three inputs are separate here.
//! The packed PyTorch `in_proj_weight` (3d × d) splits into `q_proj`, `k_proj`, `v_proj`.

use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, Linear};
use burn::tensor::{Bool, Device, Tensor};

use super::init::{WeightInit, linear, zero_bias};
use crate::ops;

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
            let packed = WeightInit::Xavier.with_gain(core::f64::consts::FRAC_1_SQRT_2);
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

    /// `query [B, Lq, D]`, `key` and `value [B, Lk, D]` → `[B, Lq, D]`:
    /// `out_proj(attention(q_proj(query), k_proj(key), v_proj(value)))`, the attention per head
    /// `dropout(softmax(q·kᵀ/√d_head + mask)) · v` ([`ops::attention`]).
    ///
    /// `key_padding_mask [B, Lk]` is `true` where a key is padding and must get no weight.
    pub fn forward(
        &self,
        query: Tensor<3>,
        key: Tensor<3>,
        value: Tensor<3>,
        key_padding_mask: Option<Tensor<2, Bool>>,
    ) -> Tensor<3> {
        let qkv = (
            ops::linear::forward(&self.q_proj, query),
            ops::linear::forward(&self.k_proj, key),
            ops::linear::forward(&self.v_proj, value),
        );
        let context = ops::attention::forward(qkv, key_padding_mask, self.n_heads, &self.dropout);
        ops::linear::forward(&self.out_proj, context)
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
        let diff = crate::fill::max_abs_diff(&out, &want);
        assert!(diff < 1e-5, "{diff}");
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
