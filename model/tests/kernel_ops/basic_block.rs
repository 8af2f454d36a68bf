//! ResNet's basic block and stem as one op each (`ops::basic_block::forward`,
//! `ops::stem::forward`; the kernels `zm_kernels::basic_block`, `zm_kernels::stem`) against
//! their references on burn's ops: the same output, and (with the `autodiff` feature) the same
//! gradients of the input and of every convolution weight, for an identity skip and a strided
//! 1×1 skip, chained so that the second block reads the first one's channels-last output.

use super::on_each_isa;
use burn::module::Param;
use burn::tensor::{Device, Distribution, Tensor};
use zm_model::ops;
use zm_model::resnet::{BasicBlock, Norm2d, NormKind, ResNet18, ResNetConfig};

/// A strided block with a downsampling skip, then an identity block, with batch norms that
/// are not the identity.
fn blocks(device: &Device) -> [BasicBlock; 2] {
    let mut blocks = [
        BasicBlock::new(4, 6, 2, NormKind::FrozenBatchNorm, device),
        BasicBlock::new(6, 6, 1, NormKind::FrozenBatchNorm, device),
    ];
    for block in &mut blocks {
        let mut norms = vec![&mut block.bn1, &mut block.bn2];
        if let Some(down) = &mut block.downsample {
            norms.push(&mut down.norm);
        }
        for (i, norm) in norms.into_iter().enumerate() {
            let Norm2d::Frozen(bn) = norm else {
                unreachable!("frozen batch norms were asked for")
            };
            let ramp = |from: f32, step: f32| {
                let values: Vec<f32> = (0..6).map(|c| from + step * (c + i) as f32).collect();
                Param::from_tensor(Tensor::<1>::from_floats(values.as_slice(), device))
                    .set_require_grad(false)
            };
            bn.weight = ramp(0.6, 0.1);
            bn.bias = ramp(-0.2, 0.07);
            bn.running_mean = ramp(0.1, -0.03);
            bn.running_var = ramp(0.5, 0.2);
        }
    }
    blocks
}

/// `block` on `ops::basic_block::reference`.
fn reference(block: &BasicBlock, x: Tensor<4>) -> Tensor<4> {
    let (conv1, conv2, down) = block.frozen_convs().expect("frozen batch norms");
    ops::basic_block::reference(x, (&conv1, &conv2, down.as_ref()))
}

fn worst<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
    (a - b).abs().max().into_scalar()
}

fn input(device: &Device) -> Tensor<4> {
    Tensor::<4>::random([2, 4, 9, 11], Distribution::Normal(0.0, 1.0), device)
}

#[test]
fn the_block_matches_its_reference() {
    let device = Device::flex();
    on_each_isa("the_block_matches_its_reference", &device, || {
        let [a, b] = blocks(&device);
        let x = input(&device);
        let fused = b.forward(a.forward(x.clone()));
        let layers = reference(&b, reference(&a, x));
        assert_eq!(fused.dims(), [2, 6, 5, 6]);
        let err = worst(fused, layers);
        assert!(err < 1e-4, "{err}");
    });
}

#[cfg(feature = "autodiff")]
#[test]
fn the_block_gradients_match_its_reference() {
    let device = Device::flex().autodiff();
    on_each_isa("the_block_gradients_match_its_reference", &device, || {
        let [a, b] = blocks(&device);
        let x = input(&device);
        // A probe that weighs every output differently, so a misplaced gradient shows.
        let probe = |y: Tensor<4>| {
            let r = Tensor::<4>::ones(y.dims(), &device).cumsum(3) / 7.0;
            (y * r).sum()
        };
        let grads_of = |fused: bool| {
            let x = x.clone().detach().require_grad();
            let y = if fused {
                b.forward(a.forward(x.clone()))
            } else {
                reference(&b, reference(&a, x.clone()))
            };
            let grads = probe(y).backward();
            let down = &a
                .downsample
                .as_ref()
                .expect("a strided block has a skip")
                .conv;
            let weights = [&a.conv1, &a.conv2, down, &b.conv1, &b.conv2];
            let dw: Vec<Tensor<4>> = weights
                .iter()
                .map(|conv| conv.weight.val().grad(&grads).expect("dW"))
                .collect();
            (x.grad(&grads).expect("dx"), dw)
        };
        let (dx, dw) = grads_of(true);
        let (want_dx, want_dw) = grads_of(false);
        let err = worst(dx, want_dx);
        assert!(err < 1e-3, "dx: {err}");
        for (i, (got, want)) in dw.into_iter().zip(want_dw).enumerate() {
            let err = worst(got, want);
            assert!(err < 1e-3, "weight {i}: {err}");
        }
    });
}

/// A trunk whose stem norm is not the identity.
fn trunk(device: &Device) -> ResNet18 {
    let mut net = ResNetConfig::new(NormKind::FrozenBatchNorm).init(device);
    let Norm2d::Frozen(bn) = &mut net.bn1 else {
        unreachable!("frozen batch norms were asked for")
    };
    let ramp = |from: f32, step: f32| {
        let values: Vec<f32> = (0..64).map(|c| from + step * (c % 7) as f32).collect();
        Param::from_tensor(Tensor::<1>::from_floats(values.as_slice(), device))
            .set_require_grad(false)
    };
    bn.weight = ramp(0.6, 0.1);
    bn.bias = ramp(-0.3, 0.1);
    bn.running_mean = ramp(0.1, -0.03);
    bn.running_var = ramp(0.5, 0.2);
    net
}

/// The trunk's stem on `ops::stem::reference`.
fn stem_reference(net: &ResNet18, x: Tensor<4>) -> Tensor<4> {
    let Norm2d::Frozen(bn) = &net.bn1 else {
        unreachable!("frozen batch norms were asked for")
    };
    ops::stem::reference(x, &bn.after(&net.conv1), &net.maxpool)
}

#[test]
fn the_stem_matches_its_reference() {
    let device = Device::flex();
    on_each_isa("the_stem_matches_its_reference", &device, || {
        let net = trunk(&device);
        let x = Tensor::<4>::random([2, 3, 29, 38], Distribution::Normal(0.0, 1.0), &device);
        let (fused, layers) = (net.stem(x.clone()), stem_reference(&net, x));
        assert_eq!(fused.dims(), layers.dims());
        let err = worst(fused, layers);
        assert!(err < 1e-4, "{err}");
    });
}

#[cfg(feature = "autodiff")]
#[test]
fn the_stem_gradients_match_its_reference() {
    let device = Device::flex().autodiff();
    on_each_isa("the_stem_gradients_match_its_reference", &device, || {
        let net = trunk(&device);
        let x = Tensor::<4>::random([2, 3, 29, 38], Distribution::Normal(0.0, 1.0), &device);
        let grads_of = |fused: bool| {
            let x = x.clone().detach().require_grad();
            let y = if fused {
                net.stem(x.clone())
            } else {
                stem_reference(&net, x.clone())
            };
            let r = Tensor::<4>::ones(y.dims(), &device).cumsum(2) / 5.0;
            let grads = (y * r).sum().backward();
            let dw = net.conv1.weight.val().grad(&grads).expect("dW");
            (x.grad(&grads).expect("dx"), dw)
        };
        let ((dx, dw), (want_dx, want_dw)) = (grads_of(true), grads_of(false));
        let (ex, ew) = (worst(dx, want_dx), worst(dw, want_dw));
        assert!(ex < 1e-3 && ew < 1e-3, "dx {ex}, dW {ew}");
    });
}
