//! Post-norm's residual `norm(x + dropout(branch))`, the norm a layer norm over the last axis.
//!
//! Kernel: [`zm_kernels::residual_norm`] (one pass over the rows each way) while `dropout`
//! drops on flex (training, [`super::dropout::mask`]) and the norm has a shift; else the
//! reference with [`super::dropout::forward`].

use burn::nn::{Dropout, LayerNorm};
use burn::tensor::Tensor;

/// `norm(x + dropout(branch))` on burn's ops, `dropout` any function of the branch (burn's
/// layer, or a given mask to compare a kernel with).
pub fn reference<const D: usize>(
    norm: &LayerNorm,
    x: Tensor<D>,
    branch: Tensor<D>,
    dropout: impl FnOnce(Tensor<D>) -> Tensor<D>,
) -> Tensor<D> {
    norm.forward(x + dropout(branch))
}

/// `norm(x + dropout(branch))` for `[B, L, D]` tensors, `epsilon` the norm's (burn keeps the
/// module's own private): one fused op while `dropout` drops on flex, else the reference.
pub fn forward(
    norm: &LayerNorm,
    epsilon: f64,
    dropout: &Dropout,
    x: Tensor<3>,
    branch: Tensor<3>,
) -> Tensor<3> {
    #[cfg(feature = "kernels")]
    {
        let fusable = zm_kernels::residual_norm::accepts(&x, &branch);
        // The mask seed is drawn only when the op runs (the fallback's dropout draws its own).
        let fused =
            norm.beta.as_ref().filter(|_| fusable).and_then(|beta| {
                super::dropout::mask(dropout, &x.device()).map(|m| (beta.val(), m))
            });
        if let Some((beta, (keep, seed))) = fused {
            return fused_rows(norm, epsilon, (x, branch), beta, (keep, seed));
        }
    }
    #[cfg(not(feature = "kernels"))]
    let _ = epsilon;
    reference(norm, x, branch, |b| super::dropout::forward(dropout, b))
}

/// The kernel on the `B·L` rows, with the mask of `keep` and `seed`.
#[cfg(feature = "kernels")]
fn fused_rows(
    norm: &LayerNorm,
    epsilon: f64,
    (x, branch): (Tensor<3>, Tensor<3>),
    beta: Tensor<1>,
    (keep, seed): (f64, u64),
) -> Tensor<3> {
    use burn::tensor::TensorData;
    let device = x.device();
    let shape = x.shape();
    let [b, l, d] = x.dims();
    let mask = zm_kernels::dropout::scaled_keep_mask(b * l * d, keep, seed);
    let mask = Tensor::<2>::from_data(TensorData::new(mask, [b * l, d]), &device);
    let rows = |t: Tensor<3>| t.reshape([b * l, d]);
    zm_kernels::residual_norm::residual_norm(
        (rows(x), rows(branch), mask),
        norm.gamma.val(),
        beta,
        epsilon,
    )
    .reshape(shape)
}
