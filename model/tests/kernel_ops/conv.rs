//! ResNet's convolutions on the project's kernels (`ops::conv::forward`, the kernel
//! `zm_kernels::conv`) against `ops::conv::reference` (burn's own conv2d): the same output, and
//! (with the `autodiff` feature, which `zm-train` turns on) the same input and weight
//! gradients, at every geometry ResNet-18 uses plus odd sizes and a bias.

use super::on_each_isa;
use burn::module::Param;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::tensor::{Device, Distribution, Tensor};
use zm_model::ops;

/// `(c_in, c_out, k, stride, pad, h, w, bias)`.
type Case = (usize, usize, usize, usize, usize, usize, usize, bool);

const CASES: [Case; 6] = [
    (3, 8, 7, 2, 3, 19, 23, false),
    (6, 8, 3, 1, 1, 9, 11, false),
    (6, 10, 3, 2, 1, 9, 12, false),
    (6, 10, 1, 2, 0, 8, 7, false),
    (5, 7, 1, 1, 0, 6, 5, true),
    (4, 6, 3, 1, 0, 7, 8, false),
];

fn layer(case: Case, device: &Device) -> Conv2d {
    let (c_in, c_out, k, stride, pad, _, _, bias) = case;
    Conv2dConfig::new([c_in, c_out], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
        .with_bias(bias)
        .init(device)
}

fn worst(a: Tensor<4>, b: Tensor<4>) -> f32 {
    (a - b).abs().max().into_scalar()
}

#[test]
fn the_conv_forward_matches_its_reference() {
    let device = Device::flex();
    on_each_isa("the_conv_forward_matches_its_reference", &device, || {
        for case in CASES {
            let conv = layer(case, &device);
            let (c_in, .., h, w, _) = case;
            let x = Tensor::<4>::random([2, c_in, h, w], Distribution::Normal(0.0, 1.0), &device);
            let err = worst(
                ops::conv::forward(&conv, x.clone()),
                ops::conv::reference(&conv, x),
            );
            assert!(err < 1e-4, "{case:?}: {err}");
        }
    });
}

#[cfg(feature = "autodiff")]
#[test]
fn the_conv_gradients_match_its_reference() {
    let device = Device::flex().autodiff();
    on_each_isa("the_conv_gradients_match_its_reference", &device, || {
        for case in CASES {
            let conv = layer(case, &device);
            let (c_in, .., h, w, _) = case;
            let x = Tensor::<4>::random([3, c_in, h, w], Distribution::Normal(0.0, 1.0), &device);
            let probe = |y: Tensor<4>| {
                let r = Tensor::<4>::ones(y.dims(), &device).cumsum(3) / 7.0;
                (y * r).sum()
            };
            let grads_of = |forward: &dyn Fn(&Conv2d, Tensor<4>) -> Tensor<4>| {
                let x = x.clone().detach().require_grad();
                let weight = Param::from_tensor(conv.weight.val().detach().require_grad());
                let local = Conv2d {
                    weight,
                    ..conv.clone()
                };
                let grads = probe(forward(&local, x.clone())).backward();
                let dx = x.grad(&grads).expect("dx");
                let dw = local.weight.val().grad(&grads).expect("dW");
                (dx, dw)
            };
            let (dx, dw) = grads_of(&|c, x| ops::conv::forward(c, x));
            let (want_dx, want_dw) = grads_of(&|c, x| ops::conv::reference(c, x));
            let (ex, ew) = (worst(dx, want_dx), worst(dw, want_dw));
            assert!(ex < 1e-3 && ew < 1e-3, "{case:?}: dx {ex}, dW {ew}");
        }
    });
}
