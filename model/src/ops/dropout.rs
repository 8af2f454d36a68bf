//! Dropout `x ⊙ mask / keep`, a Bernoulli(keep) mask, the identity outside training.
//!
//! Kernel: [`zm_kernels::dropout`] (the mask drawn in parallel by ChaCha8, the `1 / keep`
//! scale folded into it, one product each way) while training on flex; else burn's `Dropout`.
//! Every fused op that drops ([`super::attention`], [`super::residual_norm`],
//! [`super::feed_forward`]) draws its mask through [`mask`] too, so one rule decides where the
//! project's masks are drawn.

use burn::nn::Dropout;
use burn::tensor::{Device, Tensor};

/// `layer(x)`: burn's `Dropout` (its mask from the device's generator).
pub fn reference<const D: usize>(layer: &Dropout, x: Tensor<D>) -> Tensor<D> {
    layer.forward(x)
}

/// `layer(x)`, with the kernel's mask while training on flex.
pub fn forward<const D: usize>(layer: &Dropout, x: Tensor<D>) -> Tensor<D> {
    #[cfg(feature = "kernels")]
    if let Some((keep, seed)) = mask(layer, &x.device()) {
        return zm_kernels::dropout::dropout(x, keep, seed);
    }
    reference(layer, x)
}

/// `(keep probability, mask seed)` when `layer` drops anything on `device` with the project's
/// mask (training on flex), else `None`. Only then is a seed drawn from the device's generator
/// (so a fused op's fallback, whose dropout draws its own, draws nothing extra).
#[cfg(feature = "kernels")]
pub fn mask(layer: &Dropout, device: &Device) -> Option<(f64, u64)> {
    let drops = layer.training.is_enabled()
        && device.is_autodiff()
        && layer.prob > 0.0
        && super::on_flex(device);
    drops.then(|| (1.0 - layer.prob, zm_kernels::dropout::mask_seed(device)))
}

/// Without the `kernels` feature no site draws the project's mask.
#[cfg(not(feature = "kernels"))]
pub fn mask(_layer: &Dropout, _device: &Device) -> Option<(f64, u64)> {
    None
}
