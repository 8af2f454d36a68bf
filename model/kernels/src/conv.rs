//! ResNet's convolutions on the project's own kernels ([`zm_conv`]) on burn's flex CPU backend
//! under a packed ISA, forward and (with the `autodiff` feature) backward (`zm-model`'s `ops::conv`
//! runs burn's own `conv2d` everywhere else).
//!
//! Why: flex computes a convolution's weight gradient as a convolution whose kernel is the
//! whole output map, which leaves its product 9 rows high (3×3 kernels) and spent a fifth of
//! an ACT training step in the `gemm` crate's narrowest kernel; its forward and input
//! gradient reached about half of what the peer's MKL reaches. [`zm_conv`] runs the forward and
//! the stride-1 input gradient by Winograd F(2×2, 3×3), the other input gradients as one
//! product and a scatter, and the weight gradient as products over in-place gradient planes.
//!
//! The op is a burn backend extension: [`ChannelsLastConv`] is implemented for `Flex` (the
//! forward) and for `Autodiff<Flex>` (the forward plus a hand-written backward step).

use burn::backend::flex::FlexTensor;
use burn::backend::ops::ModuleOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Flex, backend_extension};
use burn::tensor::Tensor;
use burn::tensor::ops::ConvOptions;
use zm_conv::{Conv, Geometry, recycle};

use crate::channels_last::{contiguous_f32, f32_tensor, nhwc_of, release};

/// A bias-free, square-kernel convolution with equal strides and symmetric padding, on the
/// project's kernels.
#[backend_extension(Flex, Autodiff: cfg(feature = "autodiff"))]
pub trait ChannelsLastConv: burn::backend::Backend {
    /// `conv2d(x, weight) + bias` with the given stride and padding (both axes, all sides).
    fn zm_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        pad: usize,
    ) -> FloatTensor<Self>;
}

impl ChannelsLastConv for Flex {
    fn zm_conv2d(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        stride: usize,
        pad: usize,
    ) -> FlexTensor {
        forward(&x, &weight, &bias, stride, pad).unwrap_or_else(|| {
            <Flex as ModuleOps<Flex>>::conv2d(x, weight, Some(bias), options(stride, pad))
        })
    }
}

/// `conv2d(x, weight) + bias` (weight `[c_out, c_in, k, k]`, bias `[c_out]`) with `stride`
/// and `pad` on both axes, on [`ChannelsLastConv`]. The caller checks the device (flex, a
/// packed ISA) and the geometry (square kernel, equal strides, symmetric padding below the
/// kernel size, no dilation or groups); tensors the kernels do not take run on burn's conv2d.
pub fn conv2d(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Tensor<1>,
    stride: usize,
    pad: usize,
) -> Tensor<4> {
    Tensor::<4>::from_dispatch(<burn::backend::Dispatch as ChannelsLastConv>::zm_conv2d(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
        stride,
        pad,
    ))
}

fn options(stride: usize, pad: usize) -> ConvOptions<2> {
    ConvOptions::new([stride, stride], [pad, pad], [1, 1], 1)
}

/// The forward on [`zm_conv`], or `None` when it does not apply (then burn's conv2d runs).
fn forward(
    x: &FlexTensor,
    weight: &FlexTensor,
    bias: &FlexTensor,
    stride: usize,
    pad: usize,
) -> Option<FlexTensor> {
    let input = nhwc_of(x)?;
    let layout = weight.layout();
    let [_, c_in, k, _] = (layout.num_dims() == 4).then(|| layout.shape().dims())?;
    (c_in == input.c).then_some(())?;
    let conv = conv_of((weight, bias), Geometry { k, stride, pad })?;
    let y = conv.forward(&input, None, false);
    let shape = [input.n, conv.c_out(), y.h, y.w];
    release(input);
    let values = y.to_nchw();
    recycle(y.data);
    Some(f32_tensor(values, shape))
}

/// The [`Conv`] of a `[c_out, c_in, k, k]` weight and its `[c_out]` bias, or `None` for other
/// dtypes, ranks or sizes.
pub(crate) fn conv_of(
    (weight, bias): (&FlexTensor, &FlexTensor),
    geometry: Geometry,
) -> Option<Conv> {
    let ([c_out, c_in, k, _], weight) = contiguous_f32(weight)?;
    let ([c_bias], bias) = contiguous_f32::<1>(bias)?;
    (c_bias == c_out && k == geometry.k).then_some(())?;
    let rows = Conv::weight_rows(weight.as_slice::<f32>()?, c_out, c_in, k, None);
    Some(Conv::new(
        rows,
        bias.as_slice::<f32>()?.to_vec(),
        c_in,
        c_out,
        geometry,
    ))
}

#[cfg(feature = "autodiff")]
mod backward {
    use burn::backend::Shape;
    use burn::backend::autodiff::Autodiff;
    use burn::backend::autodiff::checkpoint::base::Checkpointer;
    use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
    use burn::backend::autodiff::grads::Gradients;
    use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};

    use super::*;

    impl<C: CheckpointStrategy> ChannelsLastConv for Autodiff<Flex, C> {
        fn zm_conv2d(
            x: FloatTensor<Self>,
            weight: FloatTensor<Self>,
            bias: FloatTensor<Self>,
            stride: usize,
            pad: usize,
        ) -> FloatTensor<Self> {
            match ConvBackward
                .prepare::<C>([x.node(), weight.node(), bias.node()])
                .compute_bound()
                .stateful()
            {
                OpsKind::Tracked(prep) => {
                    let (x, weight) = (x.into_primitive(), weight.into_primitive());
                    let y = Flex::zm_conv2d(
                        x.clone(),
                        weight.clone(),
                        bias.into_primitive(),
                        stride,
                        pad,
                    );
                    prep.finish((x, weight, stride, pad), y)
                }
                OpsKind::UnTracked(prep) => prep.finish(Flex::zm_conv2d(
                    x.into_primitive(),
                    weight.into_primitive(),
                    bias.into_primitive(),
                    stride,
                    pad,
                )),
            }
        }
    }

    #[derive(Debug)]
    struct ConvBackward;

    impl Backward<Flex, 3> for ConvBackward {
        /// The input, the weight, the stride and the padding.
        type State = (FlexTensor, FlexTensor, usize, usize);

        fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
            let [node_x, node_weight, node_bias] = ops.parents;
            let dy = grads.consume::<Flex>(&ops.node);
            let (x, weight, stride, pad) = ops.state;
            if let Some(node) = node_bias {
                grads.register::<Flex>(node.id, bias_grad(&dy));
            }
            let (dx, dw) = gradients(
                &x,
                &weight,
                &dy,
                (stride, pad),
                (node_x.is_some(), node_weight.is_some()),
            )
            .unwrap_or_else(|| {
                let options = options(stride, pad);
                let dx = node_x.is_some().then(|| {
                    <Flex as ModuleOps<Flex>>::conv2d_x_backward(
                        x.clone(),
                        weight.clone(),
                        dy.clone(),
                        options.clone(),
                    )
                });
                let dw = node_weight.is_some().then(|| {
                    <Flex as ModuleOps<Flex>>::conv2d_weight_backward(
                        x.clone(),
                        weight.clone(),
                        dy.clone(),
                        options,
                    )
                });
                (dx, dw)
            });
            if let (Some(node), Some(dx)) = (node_x, dx) {
                grads.register::<Flex>(node.id, dx);
            }
            if let (Some(node), Some(dw)) = (node_weight, dw) {
                grads.register::<Flex>(node.id, dw);
            }
        }
    }

    type Grads = (Option<FlexTensor>, Option<FlexTensor>);

    /// `Σ dy` over images and pixels, per channel.
    fn bias_grad(dy: &FlexTensor) -> FlexTensor {
        let Some(dy_nhwc) = nhwc_of(dy) else {
            // burn's own reads only the batch size from its first argument, which `dy` shares.
            let channels = dy.layout().shape().dims::<4>()[1];
            let bias = FlexTensor::zeros(Shape::new([channels]), dy.dtype());
            return <Flex as ModuleOps<Flex>>::conv2d_bias_backward(dy.clone(), bias, dy.clone());
        };
        let sums = zm_conv::backward::bias_grad(&dy_nhwc);
        let c = sums.len();
        release(dy_nhwc);
        f32_tensor(sums, [c])
    }

    /// `(dx, dW)`, each only where wanted, on [`zm_conv::backward`]; `None` when it does not
    /// apply.
    fn gradients(
        x: &FlexTensor,
        weight: &FlexTensor,
        dy: &FlexTensor,
        (stride, pad): (usize, usize),
        (want_dx, want_dw): (bool, bool),
    ) -> Option<Grads> {
        let x = nhwc_of(x)?;
        let ([c_out, c_in, k, _], weight) = contiguous_f32(weight)?;
        let dy = nhwc_of(dy)?;
        let geometry = Geometry { k, stride, pad };
        let (n, h, w) = (x.n, x.h, x.w);
        let dx = if want_dx {
            let dx = zm_conv::backward::input_grad(
                weight.as_slice::<f32>()?,
                c_in,
                geometry,
                &dy,
                (h, w),
            )?;
            let values = dx.to_nchw();
            recycle(dx.data);
            Some(f32_tensor(values, [n, c_in, h, w]))
        } else {
            None
        };
        let dw = if want_dw {
            let dw = zm_conv::backward::weight_grad_nhwc(&x, &dy, geometry)?;
            Some(f32_tensor(dw, [c_out, c_in, k, k]))
        } else {
            None
        };
        release(dy);
        release(x);
        Some((dx, dw))
    }
}
