//! ResNet's basic block with frozen batch norms, `relu(conv2(relu(conv1(x))) + skip(x))`, each
//! convolution with its norm a [`ConvAffine`] and `skip` the identity or a 1×1 one.
//!
//! Kernel: [`zm_kernels::basic_block`] (the whole block as one op, channels-last from block to
//! block) on flex with a packed ISA ([`super::packed_on_flex`]) for a basic block's geometry (3×3
//! convolutions with padding 1, the first carrying the stride, a 1×1 skip with it); else the
//! block layer by layer on [`super::conv::forward_affine`].

use burn::tensor::Tensor;
use burn::tensor::activation::relu;

use super::conv::{self, ConvAffine};

/// A block's convolutions: `conv1`, `conv2` and the skip's (`None`: the identity).
pub type BlockConvs<'c, 'a> = (
    &'c ConvAffine<'a>,
    &'c ConvAffine<'a>,
    Option<&'c ConvAffine<'a>>,
);

/// `relu(conv2(relu(conv1(x))) + skip(x))` on burn's ops.
pub fn reference(x: Tensor<4>, convs: BlockConvs) -> Tensor<4> {
    by_layers(x, convs, conv::affine_reference)
}

/// `relu(conv2(relu(conv1(x))) + skip(x))`, as one op where the kernel runs (see the module
/// docs).
pub fn forward(x: Tensor<4>, convs: BlockConvs) -> Tensor<4> {
    #[cfg(feature = "kernels")]
    if let Some((conv1, conv2, down, stride)) = kernel_args(&x, convs) {
        return zm_kernels::basic_block::basic_block(x, conv1, conv2, down, stride);
    }
    by_layers(x, convs, conv::forward_affine)
}

/// The block with `conv` for each convolution and its affine.
fn by_layers(
    x: Tensor<4>,
    (conv1, conv2, down): BlockConvs,
    conv: impl Fn(&ConvAffine, Tensor<4>) -> Tensor<4>,
) -> Tensor<4> {
    let skip = match down {
        Some(down) => conv(down, x.clone()),
        None => x.clone(),
    };
    let y = relu(conv(conv1, x));
    let y = conv(conv2, y);
    relu(y + skip)
}

/// The kernel's arguments: the folded `conv1`, `conv2` and skip, and the stride.
#[cfg(feature = "kernels")]
type KernelArgs = (Folded, Folded, Option<Folded>, usize);

#[cfg(feature = "kernels")]
use zm_kernels::basic_block::Folded;

/// The folded convolutions and the stride, when the block runs as one op.
#[cfg(feature = "kernels")]
fn kernel_args(x: &Tensor<4>, (conv1, conv2, down): BlockConvs) -> Option<KernelArgs> {
    if !super::packed_on_flex(&x.device()) {
        return None;
    }
    let fold = |c: &ConvAffine, (k, stride, pad): (usize, usize, usize)| {
        let fits =
            conv::geometry(c.conv) == Some((stride, pad)) && c.conv.weight.val().dims()[2] == k;
        fits.then(|| c.folded())
    };
    let stride = conv1.conv.stride[0];
    let folded1 = fold(conv1, (3, stride, 1))?;
    let folded2 = fold(conv2, (3, 1, 1))?;
    let down = match down {
        Some(d) => Some(fold(d, (1, stride, 0))?),
        None if stride == 1 => None,
        None => return None,
    };
    zm_kernels::basic_block::accepts(x, &folded1, &folded2, down.as_ref())
        .then_some((folded1, folded2, down, stride))
}
