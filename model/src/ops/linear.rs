//! A linear layer `y = x·W + b` on `[B, L, d_in]` rows, its bias-free form, and the plain
//! product `a·b` (DP's temporal convolutions are such products).
//!
//! Kernel: [`zm_kernels::linear`] (one strided product per direction, outputs written once)
//! while training on flex with f32 values, and for the plain product also at inference on flex
//! (a batch-1 temporal convolution streams its weight once there); else burn's `Linear` /
//! `matmul`.

use burn::nn::Linear;
use burn::tensor::Tensor;

/// `layer(x)`: burn's `Linear`.
pub fn reference(layer: &Linear, x: Tensor<3>) -> Tensor<3> {
    layer.forward(x)
}

/// `layer(x)` for `x [B, L, d_in]`, on the kernel while training on flex.
pub fn forward(layer: &Linear, x: Tensor<3>) -> Tensor<3> {
    #[cfg(feature = "kernels")]
    if applies(&x, &layer.weight.val()) {
        return rows(x, layer.weight.val(), layer.bias.as_ref().map(|b| b.val()));
    }
    reference(layer, x)
}

/// `x·weight` (no bias): burn's `linear`.
pub fn reference_no_bias(weight: Tensor<2>, x: Tensor<3>) -> Tensor<3> {
    burn::tensor::module::linear(x, weight, None)
}

/// `x·weight` (no bias) for `x [B, L, d_in]`, on the kernel while training on flex.
pub fn forward_no_bias(weight: Tensor<2>, x: Tensor<3>) -> Tensor<3> {
    #[cfg(feature = "kernels")]
    if applies(&x, &weight) {
        return rows(x, weight, None);
    }
    reference_no_bias(weight, x)
}

/// `a·b`: burn's `matmul`.
pub fn matmul_reference(a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
    a.matmul(b)
}

/// `a·b` for `a [m, k]` and `b [k, n]`, on the kernel on flex, training or not (the bias-free
/// layer with `a` as its input and `b` as its weight).
pub fn matmul(a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
    #[cfg(feature = "kernels")]
    if super::on_flex(&a.device()) && zm_kernels::linear::accepts(&a, &b) {
        return zm_kernels::linear::linear(a, b, None);
    }
    matmul_reference(a, b)
}

/// Whether the kernel runs: training on flex, with tensors it takes.
#[cfg(feature = "kernels")]
fn applies<const D: usize>(x: &Tensor<D>, weight: &Tensor<2>) -> bool {
    super::trains_on_flex(&x.device()) && zm_kernels::linear::accepts(x, weight)
}

/// The kernel on `x`'s `B·L` rows.
#[cfg(feature = "kernels")]
fn rows(x: Tensor<3>, weight: Tensor<2>, bias: Option<Tensor<1>>) -> Tensor<3> {
    let [b, l, d_in] = x.dims();
    let d_out = weight.dims()[1];
    zm_kernels::linear::linear(x.reshape([b * l, d_in]), weight, bias).reshape([b, l, d_out])
}
