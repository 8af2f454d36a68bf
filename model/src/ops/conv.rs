//! A 2-D convolution `conv2d(x)`, and a convolution followed by a per-channel affine
//! `conv2d(x)·scale + shift` (a frozen batch norm after it), [`ConvAffine`].
//!
//! Kernel: [`zm_kernels::conv`] (channels-last on zm-conv, Winograd for 3×3 stride 1) on flex
//! with a packed ISA ([`super::packed_on_flex`]) for square kernels, equal strides and symmetric
//! padding without dilation or groups, the affine folded into the weight and bias; else burn's
//! `Conv2d`.

use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::Tensor;

/// A convolution followed by a per-channel affine: `conv(x)·scale + shift`.
#[derive(Debug, Clone)]
pub struct ConvAffine<'a> {
    /// The convolution.
    pub conv: &'a Conv2d,
    /// Per output channel.
    pub scale: Tensor<1>,
    /// Per output channel.
    pub shift: Tensor<1>,
}

impl ConvAffine<'_> {
    /// The weight `[c_out, c_in, k, k]` and bias `[c_out]` of the same map as one convolution:
    /// exact up to rounding.
    pub fn folded(&self) -> (Tensor<4>, Tensor<1>) {
        let [c] = self.scale.dims();
        let weight = self.conv.weight.val() * self.scale.clone().reshape([c, 1, 1, 1]);
        let bias = match &self.conv.bias {
            Some(b) => b.val() * self.scale.clone() + self.shift.clone(),
            None => self.shift.clone(),
        };
        (weight, bias)
    }
}

/// `conv(x)`: burn's `Conv2d`.
pub fn reference(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    conv.forward(x)
}

/// `conv(x)`, on the kernel where it runs (see the module docs).
pub fn forward(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    #[cfg(feature = "kernels")]
    if let Some((stride, pad)) = geometry(conv).filter(|_| super::packed_on_flex(&x.device())) {
        let weight = conv.weight.val();
        let bias = match &conv.bias {
            Some(b) => b.val(),
            None => Tensor::zeros([weight.dims()[0]], &x.device()),
        };
        return zm_kernels::conv::conv2d(x, weight, bias, stride, pad);
    }
    reference(conv, x)
}

/// `conv(x)·scale + shift` on burn's ops.
pub fn affine_reference(conv: &ConvAffine, x: Tensor<4>) -> Tensor<4> {
    let [c] = conv.scale.dims();
    conv.conv.forward(x) * conv.scale.clone().reshape([1, c, 1, 1])
        + conv.shift.clone().reshape([1, c, 1, 1])
}

/// `conv(x)·scale + shift`, the affine folded into the convolution when the kernel runs: two
/// whole-activation passes (and their backward) fewer per layer.
pub fn forward_affine(conv: &ConvAffine, x: Tensor<4>) -> Tensor<4> {
    #[cfg(feature = "kernels")]
    if let Some((stride, pad)) = geometry(conv.conv).filter(|_| super::packed_on_flex(&x.device()))
    {
        let (weight, bias) = conv.folded();
        return zm_kernels::conv::conv2d(x, weight, bias, stride, pad);
    }
    affine_reference(conv, x)
}

/// `(stride, pad)` when the kernels cover the layer's geometry: a square kernel, equal
/// strides, symmetric padding below the kernel size, no dilation or groups.
pub fn geometry(conv: &Conv2d) -> Option<(usize, usize)> {
    let [_, _, kh, kw] = conv.weight.val().dims();
    let pad = match conv.padding {
        PaddingConfig2d::Explicit(t, l, b, r) if t == l && l == b && b == r => t,
        PaddingConfig2d::Valid => 0,
        _ => return None,
    };
    let plain = kh == kw
        && conv.stride[0] == conv.stride[1]
        && conv.dilation == [1, 1]
        && conv.groups == 1
        && pad < kh;
    plain.then_some((conv.stride[0], pad))
}
