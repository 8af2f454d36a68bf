//! The core of multi-head attention, per head `dropout(softmax(q·kᵀ/√d_head + mask)) · v`,
//! on the projections' `[B, L, D]` rows split into heads of `D / n_heads` columns and merged
//! back; the mask is `−∞` at padding keys.
//!
//! Kernel: [`zm_kernels::attention_core`] (every head in one op, read in place from the
//! projections) while `dropout` drops on flex (training, [`super::dropout::mask`]) under a
//! packed ISA. Else, while training, the reference with [`super::dropout::forward`]; at
//! inference (where dropout does nothing) burn's fused attention op.

use crate::math;
use burn::nn::Dropout;
use burn::tensor::activation::softmax;
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::{Bool, Tensor};

/// `[B, L, D]` → `[B, H, L, D / H]`.
fn split_heads(x: Tensor<3>, n_heads: usize) -> Tensor<4> {
    let [b, l, d] = x.dims();
    x.reshape([b, l, n_heads, d / n_heads]).swap_dims(1, 2)
}

/// `[B, H, L, d_head]` → `[B, L, H·d_head]`.
fn merge_heads(x: Tensor<4>) -> Tensor<3> {
    let [b, h, l, hd] = x.dims();
    x.swap_dims(1, 2).reshape([b, l, h * hd])
}

/// `[B, Lk]` padding → `[B, H, Lq, Lk]`.
fn expand_mask(mask: Tensor<2, Bool>, n_heads: usize, lq: usize) -> Tensor<4, Bool> {
    let [b, lk] = mask.dims();
    mask.reshape([b, 1, 1, lk]).expand([b, n_heads, lq, lk])
}

/// Per head `dropout(softmax(q·kᵀ/√d_head + mask)) · v` on burn's ops, step by step, for
/// `q [B, Lq, D]`, `k` and `v [B, Lk, D]`, `key_padding_mask [B, Lk]` (`true` at padding);
/// `dropout` is any function of the weights (burn's layer, or given factors).
pub fn reference(
    (q, k, v): (Tensor<3>, Tensor<3>, Tensor<3>),
    key_padding_mask: Option<Tensor<2, Bool>>,
    n_heads: usize,
    dropout: impl FnOnce(Tensor<4>) -> Tensor<4>,
) -> Tensor<3> {
    let lq = q.dims()[1];
    let (q, k, v) = (
        split_heads(q, n_heads),
        split_heads(k, n_heads),
        split_heads(v, n_heads),
    );
    let hd = q.dims()[3];
    let scores = q.matmul(k.swap_dims(2, 3)) * (1.0 / math::sqrt(hd as f64));
    let scores = match key_padding_mask {
        Some(mask) => scores.mask_fill(expand_mask(mask, n_heads, lq), f32::NEG_INFINITY),
        None => scores,
    };
    merge_heads(dropout(softmax(scores, 3)).matmul(v))
}

/// The attention core for `q [B, Lq, D]`, `k` and `v [B, Lk, D]` → `[B, Lq, D]`; see the
/// module docs for where it runs.
pub fn forward(
    (q, k, v): (Tensor<3>, Tensor<3>, Tensor<3>),
    key_padding_mask: Option<Tensor<2, Bool>>,
    n_heads: usize,
    dropout: &Dropout,
) -> Tensor<3> {
    #[cfg(feature = "kernels")]
    {
        let mask = zm_kernels::attention_core::available()
            .then(|| super::dropout::mask(dropout, &q.device()))
            .flatten();
        if let Some(mask) = mask {
            use zm_kernels::attention_core::attention_core;
            return attention_core((q, k, v), key_padding_mask, n_heads, mask);
        }
    }
    if q.device().is_autodiff() {
        return reference((q, k, v), key_padding_mask, n_heads, |w| {
            super::dropout::forward(dropout, w)
        });
    }
    inference((q, k, v), key_padding_mask, n_heads)
}

/// The core without dropout on burn's fused attention op.
fn inference(
    (q, k, v): (Tensor<3>, Tensor<3>, Tensor<3>),
    key_padding_mask: Option<Tensor<2, Bool>>,
    n_heads: usize,
) -> Tensor<3> {
    let lq = q.dims()[1];
    let mask = key_padding_mask.map(|m| expand_mask(m, n_heads, lq));
    let (q, k, v) = (
        split_heads(q, n_heads),
        split_heads(k, n_heads),
        split_heads(v, n_heads),
    );
    merge_heads(attention(
        q,
        k,
        v,
        mask,
        None,
        AttentionModuleOptions::default(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, Distribution, TensorData};

    #[test]
    fn the_fused_inference_op_is_the_stepwise_formula() {
        let dev = Device::flex();
        let r = |s: [usize; 3]| Tensor::<3>::random(s, Distribution::Default, &dev);
        let (q, k, v) = (r([2, 3, 8]), r([2, 5, 8]), r([2, 5, 8]));
        let pad = vec![
            false, false, false, true, true, false, false, false, false, true,
        ];
        let mask = Tensor::<2, Bool>::from_bool(TensorData::new(pad, [2, 5]), &dev);
        let qkv = (q, k, v);
        let step = reference(qkv.clone(), Some(mask.clone()), 2, |w| w);
        let fused = inference(qkv, Some(mask), 2);
        let diff = (step - fused).abs().max().into_scalar::<f32>();
        assert!(diff < 1e-6, "{diff}");
    }
}
