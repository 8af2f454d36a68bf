//! The transformer's position-wise feed-forward block `linear2(dropout(act(linear1(x))))`.
//!
//! Kernel, for ReLU with a bias on `linear1`: while `dropout` drops on flex (training,
//! [`super::dropout::mask`]), `h = x·W₁` on [`super::linear`]'s kernel, then
//! `dropout(relu(h + b₁))` as one op ([`zm_kernels::bias_relu_dropout`]: one pass each way,
//! the mask drawn as it goes), then `linear2` on the linear kernel; else the reference with
//! [`super::dropout::forward`].

use burn::nn::Dropout;
use burn::nn::Linear;
use burn::tensor::Tensor;
use burn::tensor::activation::{gelu, relu};

use crate::act::config::FeedForwardActivation;

/// `dropout(relu(h + bias))` on burn's ops, the bias broadcast over the rows of `h`.
pub fn activation_reference<const D: usize>(
    h: Tensor<D>,
    bias: Tensor<1>,
    dropout: impl FnOnce(Tensor<D>) -> Tensor<D>,
) -> Tensor<D> {
    dropout(relu(h + bias.unsqueeze::<D>()))
}

/// `linear2(dropout(act(linear1(x))))` on burn's layers, `dropout` any function of the
/// hidden activation (burn's layer, or a given mask).
pub fn reference(
    (linear1, linear2): (&Linear, &Linear),
    activation: FeedForwardActivation,
    x: Tensor<3>,
    dropout: impl FnOnce(Tensor<3>) -> Tensor<3>,
) -> Tensor<3> {
    let h = linear1.forward(x);
    let h = match activation {
        FeedForwardActivation::Relu => relu(h),
        FeedForwardActivation::Gelu => gelu(h),
    };
    linear2.forward(dropout(h))
}

/// `linear2(dropout(act(linear1(x))))` for `x [B, L, D]`: the fused activation while
/// `dropout` drops on flex (ReLU, `linear1` with a bias), else the reference.
pub fn forward(
    (linear1, linear2): (&Linear, &Linear),
    activation: FeedForwardActivation,
    dropout: &Dropout,
    x: Tensor<3>,
) -> Tensor<3> {
    #[cfg(feature = "kernels")]
    {
        let relu_bias = match activation {
            FeedForwardActivation::Relu => linear1.bias.as_ref().map(|b| b.val()),
            FeedForwardActivation::Gelu => None,
        };
        // The mask seed is drawn only when the op runs (the fallback's dropout draws its own).
        let fused = relu_bias
            .and_then(|bias| super::dropout::mask(dropout, &x.device()).map(|mask| (bias, mask)));
        if let Some((bias, (keep, seed))) = fused {
            let h = super::linear::forward_no_bias(linear1.weight.val(), x);
            let [b, l, n] = h.dims();
            let h = zm_kernels::bias_relu_dropout::bias_relu_dropout(
                h.reshape([b * l, n]),
                bias,
                keep,
                seed,
            );
            return super::linear::forward(linear2, h.reshape([b, l, n]));
        }
    }
    reference((linear1, linear2), activation, x, |h| {
        super::dropout::forward(dropout, h)
    })
}
