//! ResNet's stem with a frozen batch norm, `max_pool_3×3/2(relu(conv(x)))` (the norm folded into
//! the convolution), as one op on the project's kernels: forward, and with the `autodiff`
//! feature a hand-written backward.
//!
//! Why one op: the stem's output is the trunk's largest activation (64 channels at half the
//! image size). Layer by layer it was changed to channels-first after the convolution, passed
//! through burn's ReLU and max-pool and their backward, and changed back for the first block:
//! each a whole pass over it, and burn's max-pool alone was a thirtieth of an ACT step. Here
//! the ReLU is the convolution's epilogue, the pool and its gradient run channels-last
//! ([`zm_conv::max_pool_3x3_s2`]), and the pooled output goes to the first block as a
//! channels-last view.

use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Flex, backend_extension};
use burn::tensor::{DType, Tensor};
use zm_conv::{Geometry, Nhwc, max_pool_3x3_s2, recycle};

use crate::basic_block::Folded;
use crate::channels_last::{NhwcInput, channels_last_tensor, nhwc_of, release};
use crate::conv::conv_of;

/// The stem on the project's kernels; see the module docs.
#[backend_extension(Flex, Autodiff: cfg(feature = "autodiff"))]
pub trait StemOps: burn::backend::Backend {
    /// `max_pool_3×3/2, padding 1(relu(conv(x) + bias))`, the convolution square with `stride`
    /// and `pad`; weight `[c_out, c_in, k, k]`, bias `[c_out]`.
    fn zm_stem(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        pad: usize,
    ) -> FloatTensor<Self>;
}

/// The stem on [`StemOps`]. The caller checks the device
/// (flex, [`crate::device::packed_available`]) and the pool (3×3, stride 2, padding 1);
/// [`accepts`] checks the tensors.
pub fn stem(x: Tensor<4>, (weight, bias): Folded, stride: usize, pad: usize) -> Tensor<4> {
    Tensor::<4>::from_dispatch(<burn::backend::Dispatch as StemOps>::zm_stem(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
        stride,
        pad,
    ))
}

/// Whether [`stem`] takes these tensors: f32, a square kernel over `x`'s channels, a bias per
/// output channel.
pub fn accepts(x: &Tensor<4>, (weight, bias): &Folded) -> bool {
    let [_, c_in, _, _] = x.dims();
    let [c_out, w_in, kh, kw] = weight.dims();
    x.dtype() == DType::F32
        && weight.dtype() == DType::F32
        && (w_in, kh) == (c_in, kw)
        && bias.dims() == [c_out]
}

const ACCEPTED: &str = "zm_stem's inputs were checked by stem::accepts";

impl StemOps for Flex {
    fn zm_stem(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        stride: usize,
        pad: usize,
    ) -> FlexTensor {
        let (pooled, activation, x) = forward(&x, (&weight, &bias), stride, pad).expect(ACCEPTED);
        recycle(activation.data);
        release(x);
        channels_last_tensor(pooled)
    }
}

/// `(pool(relu(conv(x))), relu(conv(x)), x)`, all channels-last.
fn forward<'x>(
    x: &'x FlexTensor,
    weights: (&FlexTensor, &FlexTensor),
    stride: usize,
    pad: usize,
) -> Option<(Nhwc, Nhwc, NhwcInput<'x>)> {
    let x = nhwc_of(x)?;
    let k = weights.0.layout().shape().dims::<4>()[2];
    let geometry = Geometry { k, stride, pad };
    let activation = conv_of(weights, geometry)?.forward(&x, None, true);
    let pooled = max_pool_3x3_s2(&activation);
    Some((pooled, activation, x))
}

#[cfg(feature = "autodiff")]
mod backward {
    use std::borrow::Cow;

    use burn::backend::autodiff::Autodiff;
    use burn::backend::autodiff::checkpoint::base::Checkpointer;
    use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
    use burn::backend::autodiff::grads::Gradients;
    use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
    use zm_conv::backward::{bias_grad, input_grad, relu_grad_in_place, weight_grad_nhwc};
    use zm_conv::max_pool_3x3_s2_grad;

    use super::*;
    use crate::channels_last::{contiguous_f32, f32_tensor};

    impl<C: CheckpointStrategy> StemOps for Autodiff<Flex, C> {
        fn zm_stem(
            x: FloatTensor<Self>,
            weight: FloatTensor<Self>,
            bias: FloatTensor<Self>,
            stride: usize,
            pad: usize,
        ) -> FloatTensor<Self> {
            let (x, x_node) = x.into_parts();
            let (weight, weight_node) = weight.into_parts();
            let (bias, bias_node) = bias.into_parts();
            let (pooled, activation, x_nhwc) =
                forward(&x, (&weight, &bias), stride, pad).expect(ACCEPTED);
            let shape = x_nhwc.with_data(());
            let x = match x_nhwc.data {
                Cow::Borrowed(_) => x,
                Cow::Owned(data) => channels_last_tensor(shape.with_data(data)),
            };
            let pooled = channels_last_tensor(pooled);
            let prep = StemBackward
                .prepare::<C>([x_node, weight_node, bias_node])
                .compute_bound()
                .stateful();
            match prep {
                OpsKind::Tracked(prep) => {
                    let state = State {
                        x,
                        weight,
                        activation: channels_last_tensor(activation),
                        pooled: pooled.clone(),
                        geometry: (stride, pad),
                    };
                    prep.finish(state, pooled)
                }
                OpsKind::UnTracked(prep) => {
                    recycle(activation.data);
                    prep.finish(pooled)
                }
            }
        }
    }

    /// The input and weight, the convolution's activation and the pooled output (all three
    /// activations channels-last), and the stride and padding.
    #[derive(Debug, Clone)]
    struct State {
        x: FlexTensor,
        weight: FlexTensor,
        activation: FlexTensor,
        pooled: FlexTensor,
        geometry: (usize, usize),
    }

    #[derive(Debug)]
    struct StemBackward;

    impl Backward<Flex, 3> for StemBackward {
        type State = State;

        fn backward(self, ops: Ops<State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
            let dy = grads.consume::<Flex>(&ops.node);
            let [node_x, node_weight, node_bias] = ops.parents;
            let s = &ops.state;
            let activation = nhwc_of(&s.activation).expect(ACCEPTED);
            let pooled = nhwc_of(&s.pooled).expect(ACCEPTED);
            let dy = nhwc_of(&dy).expect(ACCEPTED);
            // Through the pool, then the ReLU (from its output).
            let mut grad = max_pool_3x3_s2_grad(&activation, &pooled, &dy);
            relu_grad_in_place(&mut grad.data, &activation.data);
            release(dy);
            release(pooled);
            release(activation);
            let ([c_out, c_in, k, _], weight) = contiguous_f32(&s.weight).expect(ACCEPTED);
            let (stride, pad) = s.geometry;
            let geometry = Geometry { k, stride, pad };
            let x = nhwc_of(&s.x).expect(ACCEPTED);
            if let Some(node) = node_bias {
                grads.register::<Flex>(node.id, f32_tensor(bias_grad(&grad), [c_out]));
            }
            if let Some(node) = node_weight {
                let dw = weight_grad_nhwc(&x, &grad, geometry).expect(ACCEPTED);
                grads.register::<Flex>(node.id, f32_tensor(dw, [c_out, c_in, k, k]));
            }
            if let Some(node) = node_x {
                let w = weight.as_slice::<f32>().expect(ACCEPTED);
                let dx = input_grad(w, c_in, geometry, &grad, (x.h, x.w)).expect(ACCEPTED);
                grads.register::<Flex>(node.id, channels_last_tensor(dx));
            }
            release(x);
            recycle(grad.data);
        }
    }
}
