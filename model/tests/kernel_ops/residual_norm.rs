//! ACT's fused post-norm `norm(x + mask ⊙ branch)` (`zm_kernels::residual_norm`) against
//! `ops::residual_norm::reference` (burn's layer norm over the same sum): the same output and,
//! with the `autodiff` feature, the same gradients of the input, the branch, `gamma` and
//! `beta`; and `ops::residual_norm::forward` drops only while training.

use super::{max_diff, ramp};
use burn::nn::{DropoutConfig, LayerNormConfig};
use burn::tensor::{Device, Tensor, TensorData};
use zm_model::ops;

fn tensor<const N: usize>(shape: [usize; N], salt: usize, device: &Device) -> Tensor<N> {
    ramp(shape, salt, (7.0, 1.5), device)
}

/// 37 rows (two full blocks of 16 and a ragged one) of 24 values.
const ROWS: usize = 37;
const D: usize = 24;

/// Half the values dropped (0), the rest scaled by 2, in a pattern with no period of D.
fn mask(device: &Device) -> Tensor<2> {
    let m: Vec<f32> = (0..ROWS * D)
        .map(|i| if (i * 7 / 3) % 2 == 0 { 2.0 } else { 0.0 })
        .collect();
    Tensor::from_data(TensorData::new(m, [ROWS, D]), device)
}

#[cfg(feature = "autodiff")]
#[test]
fn fused_norm_matches_its_reference_with_gradients() {
    use burn::module::Param;
    use zm_model::kernels::residual_norm::residual_norm;
    let device = Device::flex().autodiff();
    let mut norm = LayerNormConfig::new(D).with_epsilon(1e-5).init(&device);
    norm.gamma = Param::from_tensor(tensor([D], 4, &device) * 0.5 + 1.0);
    norm.beta = Some(Param::from_tensor(tensor([D], 5, &device) * 0.3));
    let gamma = norm.gamma.val();
    let beta = norm.beta.as_ref().map(|b| b.val()).expect("beta");
    let x = tensor::<2>([ROWS, D], 1, &device).require_grad();
    let branch = (tensor::<2>([ROWS, D], 2, &device) * 2.0).require_grad();
    let weights = tensor::<2>([ROWS, D], 3, &device);

    let inputs = (x.clone(), branch.clone(), mask(&device));
    let fused = residual_norm(inputs, gamma.clone(), beta.clone(), 1e-5);
    let reference =
        ops::residual_norm::reference(&norm, x.clone(), branch.clone(), |b| mask(&device) * b);
    assert!(max_diff(fused.clone(), reference.clone()) < 1e-5, "forward");

    let fused_grads = (fused * weights.clone()).sum().backward();
    let reference_grads = (reference * weights).sum().backward();
    let pairs = [
        ("x", x.grad(&fused_grads), x.grad(&reference_grads)),
        (
            "branch",
            branch.grad(&fused_grads),
            branch.grad(&reference_grads),
        ),
    ];
    for (name, got, want) in pairs {
        let (got, want) = (got.expect(name), want.expect(name));
        let d = max_diff(got, want);
        assert!(d < 1e-4, "d{name}: {d}");
    }
    for (name, p) in [("gamma", &gamma), ("beta", &beta)] {
        let (got, want) = (p.grad(&fused_grads), p.grad(&reference_grads));
        let d = max_diff(got.expect(name), want.expect(name));
        assert!(d < 1e-4, "d{name}: {d}");
    }
}

/// Outside training the op is its reference `norm(x + branch)`; while training it drops some
/// of the branch (each output row is the norm of `x + m ⊙ branch` for a mask m).
#[cfg(feature = "autodiff")]
#[test]
fn residual_norm_drops_only_while_training() {
    let norm_of = |device: &Device| LayerNormConfig::new(D).init(device);
    let dropout = DropoutConfig::new(0.5).init();
    let plain = Device::flex();
    let (x, branch) = (
        tensor::<3>([1, ROWS, D], 1, &plain),
        tensor::<3>([1, ROWS, D], 2, &plain),
    );
    let norm = norm_of(&plain);
    let want = ops::residual_norm::reference(&norm, x.clone(), branch.clone(), |b| b);
    let got = ops::residual_norm::forward(&norm, 1e-5, &dropout, x, branch);
    assert!(max_diff(got, want.clone()) < 1e-6, "inference");

    let device = Device::flex().autodiff();
    let norm = norm_of(&device);
    let (x, branch) = (
        tensor::<3>([1, ROWS, D], 1, &device),
        tensor::<3>([1, ROWS, D], 2, &device),
    );
    let trained = ops::residual_norm::forward(&norm, 1e-5, &dropout, x.clone(), branch.clone());
    let kept_none = norm.forward(x);
    let differs_from = |other: Tensor<3>| max_diff(trained.clone(), other) > 1e-3;
    assert!(
        differs_from(want.to_device(&device)),
        "something was dropped"
    );
    assert!(differs_from(kept_none), "something was kept");
}
