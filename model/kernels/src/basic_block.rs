//! ResNet's basic block with frozen batch norms, `relu(conv2(relu(conv1(x))) + skip(x))` (the
//! norms folded into the convolutions, `skip` the identity or a 1×1 convolution), as one op on
//! the project's kernels: forward, and with the `autodiff` feature a hand-written backward.
//!
//! Why one op and not three convolutions: between its convolutions a block has only the ReLUs
//! and the residual add, which [`zm_conv::Conv`]'s epilogue does as it writes each output. As
//! one op the activations stay channels-last from block to block ([`crate::channels_last`]) with
//! no burn elementwise pass in between, and the gradient of the block's input, which the first
//! convolution and the skip both add to, is summed here, channels-last, instead of by autodiff
//! in the channels-first order (which would change the layout twice more).

use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{DType, Flex, backend_extension};
use burn::tensor::Tensor;
use zm_conv::{Geometry, Nhwc, recycle};

use crate::channels_last::{NhwcInput, channels_last_tensor, nhwc_of, release};
use crate::conv::conv_of;

/// One residual block on the project's kernels; see the module docs.
#[backend_extension(Flex, Autodiff: cfg(feature = "autodiff"))]
pub trait ResidualBlockOps: burn::backend::Backend {
    /// `relu(conv2(relu(conv1(x))) + x)`: `conv1` and `conv2` 3×3 with stride 1 and padding 1,
    /// weights `[c, c, 3, 3]`, biases `[c]`.
    fn zm_basic_block(
        x: FloatTensor<Self>,
        conv1_weight: FloatTensor<Self>,
        conv1_bias: FloatTensor<Self>,
        conv2_weight: FloatTensor<Self>,
        conv2_bias: FloatTensor<Self>,
    ) -> FloatTensor<Self>;

    /// `relu(conv2(relu(conv1(x))) + down(x))`: `conv1` 3×3 with `stride` and padding 1,
    /// `conv2` 3×3 with stride 1 and padding 1, `down` 1×1 with `stride`. Weights `[c_out, c_in,
    /// k, k]`, biases `[c_out]`.
    #[allow(clippy::too_many_arguments)]
    fn zm_basic_block_down(
        x: FloatTensor<Self>,
        conv1_weight: FloatTensor<Self>,
        conv1_bias: FloatTensor<Self>,
        conv2_weight: FloatTensor<Self>,
        conv2_bias: FloatTensor<Self>,
        down_weight: FloatTensor<Self>,
        down_bias: FloatTensor<Self>,
        stride: usize,
    ) -> FloatTensor<Self>;
}

/// A folded convolution's weight `[c_out, c_in, k, k]` and bias `[c_out]`.
pub type Folded = (Tensor<4>, Tensor<1>);

/// The block on [`ResidualBlockOps`]. The caller checks that the project's kernels run on
/// `x`'s device (flex, [`crate::device::packed_available`]) and that the geometry is a
/// basic block's (see [`ResidualBlockOps::zm_basic_block`]); [`accepts`] checks the tensors.
pub fn basic_block(
    x: Tensor<4>,
    conv1: Folded,
    conv2: Folded,
    downsample: Option<Folded>,
    stride: usize,
) -> Tensor<4> {
    type Ops = burn::backend::Dispatch;
    let (w1, b1) = (conv1.0.into_dispatch(), conv1.1.into_dispatch());
    let (w2, b2) = (conv2.0.into_dispatch(), conv2.1.into_dispatch());
    let x = x.into_dispatch();
    Tensor::<4>::from_dispatch(match downsample {
        Some((wd, bd)) => {
            let (wd, bd) = (wd.into_dispatch(), bd.into_dispatch());
            <Ops as ResidualBlockOps>::zm_basic_block_down(x, w1, b1, w2, b2, wd, bd, stride)
        }
        None => <Ops as ResidualBlockOps>::zm_basic_block(x, w1, b1, w2, b2),
    })
}

/// Whether [`basic_block`] takes these tensors: f32, and shapes that chain (`x` `[n, c_in, h,
/// w]`, 3×3 kernels, a 1×1 skip exactly when the channels or the size change).
pub fn accepts(x: &Tensor<4>, conv1: &Folded, conv2: &Folded, down: Option<&Folded>) -> bool {
    let [_, c_in, _, _] = x.dims();
    let [c_out, c1_in, k1, k1w] = conv1.0.dims();
    let [c2_out, c2_in, k2, k2w] = conv2.0.dims();
    let down_fits = match down {
        Some((w, b)) => w.dims() == [c_out, c_in, 1, 1] && b.dims() == [c_out],
        None => c_in == c_out,
    };
    x.dtype() == DType::F32
        && [conv1.0.dtype(), conv2.0.dtype()] == [DType::F32; 2]
        && (c1_in, k1, k1w, c2_out, c2_in, k2, k2w) == (c_in, 3, 3, c_out, c_out, 3, 3)
        && conv1.1.dims() == [c_out]
        && conv2.1.dims() == [c_out]
        && down_fits
}

impl ResidualBlockOps for Flex {
    fn zm_basic_block(
        x: FlexTensor,
        conv1_weight: FlexTensor,
        conv1_bias: FlexTensor,
        conv2_weight: FlexTensor,
        conv2_bias: FlexTensor,
    ) -> FlexTensor {
        let weights = BlockWeights {
            conv1: (&conv1_weight, &conv1_bias),
            conv2: (&conv2_weight, &conv2_bias),
            down: None,
            stride: 1,
        };
        inference(&x, &weights)
    }

    fn zm_basic_block_down(
        x: FlexTensor,
        conv1_weight: FlexTensor,
        conv1_bias: FlexTensor,
        conv2_weight: FlexTensor,
        conv2_bias: FlexTensor,
        down_weight: FlexTensor,
        down_bias: FlexTensor,
        stride: usize,
    ) -> FlexTensor {
        let weights = BlockWeights {
            conv1: (&conv1_weight, &conv1_bias),
            conv2: (&conv2_weight, &conv2_bias),
            down: Some((&down_weight, &down_bias)),
            stride,
        };
        inference(&x, &weights)
    }
}

/// The block's output alone, channels-last.
fn inference(x: &FlexTensor, weights: &BlockWeights<'_>) -> FlexTensor {
    let (y, hidden, x) = forward(x, weights).expect(ACCEPTED);
    recycle(hidden);
    release(x);
    channels_last_tensor(y)
}

const ACCEPTED: &str = "zm_basic_block's inputs were checked by basic_block::accepts";

/// A block's weights and biases, borrowed.
struct BlockWeights<'a> {
    conv1: (&'a FlexTensor, &'a FlexTensor),
    conv2: (&'a FlexTensor, &'a FlexTensor),
    down: Option<(&'a FlexTensor, &'a FlexTensor)>,
    stride: usize,
}

impl BlockWeights<'_> {
    fn conv1_geometry(&self) -> Geometry {
        Geometry {
            k: 3,
            stride: self.stride,
            pad: 1,
        }
    }

    fn conv2_geometry(&self) -> Geometry {
        Geometry {
            k: 3,
            stride: 1,
            pad: 1,
        }
    }

    fn down_geometry(&self) -> Geometry {
        Geometry {
            k: 1,
            stride: self.stride,
            pad: 0,
        }
    }
}

/// `(y, relu(conv1(x)), x)`, all channels-last (`x` as read: borrowed or transposed).
fn forward<'x>(
    x: &'x FlexTensor,
    weights: &BlockWeights<'_>,
) -> Option<(Nhwc, Vec<f32>, NhwcInput<'x>)> {
    let x = nhwc_of(x)?;
    let hidden = conv_of(weights.conv1, weights.conv1_geometry())?.forward(&x, None, true);
    let skip = match weights.down {
        Some(down) => Some(conv_of(down, weights.down_geometry())?.forward(&x, None, false)),
        None => None,
    };
    let residual: &[f32] = skip.as_ref().map_or(&x.data, |s| &s.data);
    let y =
        conv_of(weights.conv2, weights.conv2_geometry())?.forward(&hidden, Some(residual), true);
    if let Some(s) = skip {
        recycle(s.data);
    }
    let Nhwc { data, .. } = hidden;
    Some((y, data, x))
}

#[cfg(feature = "autodiff")]
mod backward {
    use std::borrow::Cow;

    use burn::backend::autodiff::Autodiff;
    use burn::backend::autodiff::checkpoint::base::Checkpointer;
    use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
    use burn::backend::autodiff::grads::Gradients;
    use burn::backend::autodiff::ops::{Backward, NodeGuard, Ops, OpsKind};
    use zm_conv::backward::{
        add_in_place, bias_grad, input_grad, relu_grad, relu_grad_in_place, weight_grad_nhwc,
    };

    use super::*;
    use crate::channels_last::{contiguous_f32, f32_tensor};

    impl<C: CheckpointStrategy> ResidualBlockOps for Autodiff<Flex, C> {
        fn zm_basic_block(
            x: FloatTensor<Self>,
            conv1_weight: FloatTensor<Self>,
            conv1_bias: FloatTensor<Self>,
            conv2_weight: FloatTensor<Self>,
            conv2_bias: FloatTensor<Self>,
        ) -> FloatTensor<Self> {
            let (inputs, nodes) = split([x, conv1_weight, conv1_bias, conv2_weight, conv2_bias]);
            track::<C, 5>(inputs, nodes)
        }

        fn zm_basic_block_down(
            x: FloatTensor<Self>,
            conv1_weight: FloatTensor<Self>,
            conv1_bias: FloatTensor<Self>,
            conv2_weight: FloatTensor<Self>,
            conv2_bias: FloatTensor<Self>,
            down_weight: FloatTensor<Self>,
            down_bias: FloatTensor<Self>,
            stride: usize,
        ) -> FloatTensor<Self> {
            let (inputs, [x, w1, b1, w2, b2]) =
                split([x, conv1_weight, conv1_bias, conv2_weight, conv2_bias]);
            let (wd, wd_node) = down_weight.into_parts();
            let (bd, bd_node) = down_bias.into_parts();
            let inputs = Primitives {
                down: Some((wd, bd)),
                stride,
                ..inputs
            };
            track::<C, 7>(inputs, [x, w1, b1, w2, b2, wd_node, bd_node])
        }
    }

    /// The primitives and nodes of `[x, w1, b1, w2, b2]`, as an identity-skip block's inputs.
    fn split(tensors: [FloatTensor<Autodiff<Flex>>; 5]) -> (Primitives, [NodeGuard; 5]) {
        let [x, w1, b1, w2, b2] = tensors.map(|t| t.into_parts());
        let inputs = Primitives {
            x: x.0,
            conv1: (w1.0, b1.0),
            conv2: (w2.0, b2.0),
            down: None,
            stride: 1,
        };
        (inputs, [x.1, w1.1, b1.1, w2.1, b2.1])
    }

    /// The block's inputs on flex.
    #[derive(Debug, Clone)]
    struct Primitives {
        x: FlexTensor,
        conv1: (FlexTensor, FlexTensor),
        conv2: (FlexTensor, FlexTensor),
        down: Option<(FlexTensor, FlexTensor)>,
        stride: usize,
    }

    impl Primitives {
        fn weights(&self) -> BlockWeights<'_> {
            BlockWeights {
                conv1: (&self.conv1.0, &self.conv1.1),
                conv2: (&self.conv2.0, &self.conv2.1),
                down: self.down.as_ref().map(|(w, b)| (w, b)),
                stride: self.stride,
            }
        }
    }

    /// What the backward reads: the inputs (`x` channels-last), the hidden activation and the
    /// output, both channels-last.
    #[derive(Debug, Clone)]
    struct State {
        inputs: Primitives,
        hidden: FlexTensor,
        y: FlexTensor,
    }

    /// The forward, recorded for the backward when any input is tracked.
    fn track<C: CheckpointStrategy, const N: usize>(
        inputs: Primitives,
        nodes: [NodeGuard; N],
    ) -> FloatTensor<Autodiff<Flex, C>> {
        let (y, hidden, x) = forward(&inputs.x, &inputs.weights()).expect(ACCEPTED);
        let hidden = channels_last_tensor(y.with_data(hidden));
        let shape = x.with_data(());
        let x = match x.data {
            Cow::Borrowed(_) => inputs.x.clone(),
            Cow::Owned(data) => channels_last_tensor(shape.with_data(data)),
        };
        let y = channels_last_tensor(y);
        match BlockBackward.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let state = State {
                    inputs: Primitives { x, ..inputs },
                    hidden,
                    y: y.clone(),
                };
                prep.finish(state, y)
            }
            OpsKind::UnTracked(prep) => prep.finish(y),
        }
    }

    #[derive(Debug)]
    struct BlockBackward;

    impl<const N: usize> Backward<Flex, N> for BlockBackward {
        type State = State;

        fn backward(self, ops: Ops<State, N>, grads: &mut Gradients, _: &mut Checkpointer) {
            let dy = grads.consume::<Flex>(&ops.node);
            let parents: Vec<_> = ops.parents.into_iter().collect();
            let wanted = |i: usize| parents.get(i).is_some_and(Option::is_some);
            let gradients = block_gradients(&ops.state, &dy, wanted);
            for (parent, grad) in parents.iter().zip(gradients) {
                if let (Some(node), Some(grad)) = (parent, grad) {
                    grads.register::<Flex>(node.id, grad);
                }
            }
        }
    }

    /// Gradients of `[x, w1, b1, w2, b2, w_down, b_down]`, each where `wanted(i)`.
    fn block_gradients(
        state: &State,
        dy: &FlexTensor,
        wanted: impl Fn(usize) -> bool,
    ) -> [Option<FlexTensor>; 7] {
        let weights = state.inputs.weights();
        let x = nhwc_of(&state.inputs.x).expect(ACCEPTED);
        let hidden = nhwc_of(&state.hidden).expect(ACCEPTED);
        let y = nhwc_of(&state.y).expect(ACCEPTED);
        let dy = nhwc_of(dy).expect(ACCEPTED);
        // Through the output ReLU: the gradient of conv2's output and of the skip.
        let g = y.with_data(relu_grad(&dy.data, &y.data));
        release(dy);
        let mut out: [Option<FlexTensor>; 7] = Default::default();
        let w_of = |t: &FlexTensor| contiguous_f32::<4>(t).expect(ACCEPTED);
        let (w1_dims, w1) = w_of(weights.conv1.0);
        let (w2_dims, w2) = w_of(weights.conv2.0);
        // conv2's bias and the skip's take the same gradient: the sums of `g`.
        let g_sums = (wanted(4) || wanted(6)).then(|| bias_grad(&g));
        if wanted(4) {
            out[4] = g_sums.clone().map(bias_tensor);
        }
        if wanted(3) {
            let dw = weight_grad_nhwc(&hidden, &g, weights.conv2_geometry());
            out[3] = Some(f32_tensor(dw.expect(ACCEPTED), w2_dims));
        }
        let mut dx_skip = None;
        if let Some((down_w, _)) = weights.down {
            let (wd_dims, wd) = w_of(down_w);
            if wanted(6) {
                out[6] = g_sums.map(bias_tensor);
            }
            if wanted(5) {
                let dw = weight_grad_nhwc(&x, &g, weights.down_geometry());
                out[5] = Some(f32_tensor(dw.expect(ACCEPTED), wd_dims));
            }
            if wanted(0) {
                dx_skip = input_grad(values(&wd), x.c, weights.down_geometry(), &g, (x.h, x.w));
            }
        }
        if wanted(0) || wanted(1) || wanted(2) {
            // Through conv2 and the hidden ReLU.
            let mut gh = input_grad(
                values(&w2),
                hidden.c,
                weights.conv2_geometry(),
                &g,
                (hidden.h, hidden.w),
            )
            .expect(ACCEPTED);
            relu_grad_in_place(&mut gh.data, &hidden.data);
            if wanted(2) {
                out[2] = Some(bias_tensor(bias_grad(&gh)));
            }
            if wanted(1) {
                let dw = weight_grad_nhwc(&x, &gh, weights.conv1_geometry());
                out[1] = Some(f32_tensor(dw.expect(ACCEPTED), w1_dims));
            }
            if wanted(0) {
                let mut dx =
                    input_grad(values(&w1), x.c, weights.conv1_geometry(), &gh, (x.h, x.w))
                        .expect(ACCEPTED);
                match &dx_skip {
                    Some(skip) => add_in_place(&mut dx.data, &skip.data),
                    None => add_in_place(&mut dx.data, &g.data),
                }
                out[0] = Some(channels_last_tensor(dx));
            }
            recycle(gh.data);
        }
        if let Some(skip) = dx_skip {
            recycle(skip.data);
        }
        recycle(g.data);
        release(x);
        release(hidden);
        release(y);
        out
    }

    fn values(t: &FlexTensor) -> &[f32] {
        t.as_slice::<f32>().expect(ACCEPTED)
    }

    fn bias_tensor(sums: Vec<f32>) -> FlexTensor {
        let c = sums.len();
        f32_tensor(sums, [c])
    }
}
