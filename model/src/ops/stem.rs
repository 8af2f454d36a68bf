//! ResNet's stem with a frozen batch norm, `max_pool_3×3/2(relu(conv(x)·scale + shift))`.
//!
//! Kernel: [`zm_kernels::stem`] (one op: the ReLU as the convolution's epilogue, the pool
//! channels-last, the output a channels-last view for the first block) on flex with a packed ISA
//! ([`super::packed_on_flex`]) for ResNet's pool (3×3, stride 2, padding 1) and a convolution
//! the kernels cover; else layer by layer on [`super::conv::forward_affine`].

use burn::nn::pool::MaxPool2d;
use burn::tensor::Tensor;
use burn::tensor::activation::relu;

use super::conv::{self, ConvAffine};

/// `pool(relu(conv(x)·scale + shift))` on burn's ops.
pub fn reference(x: Tensor<4>, conv: &ConvAffine, pool: &MaxPool2d) -> Tensor<4> {
    pool.forward(relu(conv::affine_reference(conv, x)))
}

/// `pool(relu(conv(x)·scale + shift))`, as one op where the kernel runs (see the module docs).
pub fn forward(x: Tensor<4>, conv: &ConvAffine, pool: &MaxPool2d) -> Tensor<4> {
    #[cfg(feature = "kernels")]
    if resnet_pool(pool)
        && super::packed_on_flex(&x.device())
        && let Some((stride, pad)) = conv::geometry(conv.conv)
    {
        let folded = conv.folded();
        if zm_kernels::stem::accepts(&x, &folded) {
            return zm_kernels::stem::stem(x, folded, stride, pad);
        }
    }
    pool.forward(relu(conv::forward_affine(conv, x)))
}

/// Whether `pool` is ResNet's: 3×3, stride 2, padding 1, no dilation or ceiling.
#[cfg(feature = "kernels")]
fn resnet_pool(pool: &MaxPool2d) -> bool {
    use burn::nn::PaddingConfig2d;
    pool.kernel_size == [3, 3]
        && pool.stride == [2, 2]
        && pool.dilation == [1, 1]
        && !pool.ceil_mode
        && matches!(pool.padding, PaddingConfig2d::Explicit(1, 1, 1, 1))
}
