//! The feed-forward block's fused `dropout(relu(h + bias))` (`zm_kernels::bias_relu_dropout`)
//! against `ops::feed_forward::activation_reference` with the same mask (the kernels'
//! `scaled_keep_mask` of the same seed): the same output and, with the `autodiff` feature, the
//! same gradients of `h` and the bias.

use super::{max_diff, ramp};
use burn::tensor::{Device, Tensor, TensorData};
use zm_model::kernels::bias_relu_dropout::bias_relu_dropout;
use zm_model::kernels::dropout::scaled_keep_mask;
use zm_model::ops;

/// 37 rows of 2000: more than one mask chunk (65 536 values), which ends mid-row.
const ROWS: usize = 37;
const N: usize = 2000;
const KEEP: f64 = 0.75;
const SEED: u64 = 11;

fn tensor<const N: usize>(shape: [usize; N], salt: usize, device: &Device) -> Tensor<N> {
    ramp(shape, salt, (7.0, 1.5), device)
}

fn by_layers(h: Tensor<2>, bias: Tensor<1>, device: &Device) -> Tensor<2> {
    let mask = scaled_keep_mask(ROWS * N, KEEP, SEED);
    let mask = Tensor::<2>::from_data(TensorData::new(mask, [ROWS, N]), device);
    ops::feed_forward::activation_reference(h, bias, |a| a * mask)
}

#[test]
fn fused_activation_matches_its_reference() {
    let device = Device::flex();
    let (h, bias) = (tensor([ROWS, N], 1, &device), tensor([N], 2, &device));
    let got = bias_relu_dropout(h.clone(), bias.clone(), KEEP, SEED);
    let want = by_layers(h, bias, &device);
    assert_eq!(max_diff(got.clone(), want), 0.0);
    let zeros = got.equal_elem(0.0).int().sum().into_scalar::<i64>() as f64;
    assert!(
        zeros > 0.3 * (ROWS * N) as f64,
        "dropout and ReLU zero a share"
    );
}

#[cfg(feature = "autodiff")]
#[test]
fn fused_activation_gradients_match_its_reference() {
    let device = Device::flex().autodiff();
    let h = tensor::<2>([ROWS, N], 1, &device).require_grad();
    let bias = tensor::<1>([N], 2, &device).require_grad();
    let weights = tensor::<2>([ROWS, N], 3, &device);
    let fused = (bias_relu_dropout(h.clone(), bias.clone(), KEEP, SEED) * weights.clone())
        .sum()
        .backward();
    let layers = (by_layers(h.clone(), bias.clone(), &device) * weights)
        .sum()
        .backward();
    let dh = max_diff(h.grad(&fused).expect("dh"), h.grad(&layers).expect("dh"));
    assert!(dh < 1e-6, "dh {dh}");
    let db = max_diff(
        bias.grad(&fused).expect("db"),
        bias.grad(&layers).expect("db"),
    );
    assert!(db < 1e-3, "dbias {db}");
}
