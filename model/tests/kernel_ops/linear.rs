//! `ops::linear` (the kernel `zm_kernels::linear`) against burn's `Linear`: the same output
//! and, with the `autodiff` feature, the same gradients of the input, the weight and the bias,
//! on one thread's size and on a product split across threads.

use super::{max_diff, on_each_isa, ramp};
use burn::module::Param;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Tensor};
use zm_model::ops;

fn tensor<const N: usize>(shape: [usize; N], salt: usize, device: &Device) -> Tensor<N> {
    ramp(shape, salt, (11.0, 1.0), device)
}

fn layer(d_in: usize, d_out: usize, bias: bool, device: &Device) -> Linear {
    let mut layer = LinearConfig::new(d_in, d_out).with_bias(bias).init(device);
    layer.weight = Param::from_tensor(tensor([d_in, d_out], 1, device));
    if bias {
        layer.bias = Some(Param::from_tensor(tensor([d_out], 2, device)));
    }
    layer
}

#[cfg(feature = "autodiff")]
#[test]
fn linear_matches_its_reference_with_gradients() {
    let device = Device::flex().autodiff();
    on_each_isa(
        "linear_matches_its_reference_with_gradients",
        &device,
        || {
            // (batch, rows, d_in, d_out): one thread's product, then one split across threads.
            for (b, l, d_in, d_out) in [(2, 37, 24, 40), (4, 50, 96, 80)] {
                for bias in [true, false] {
                    let layer = layer(d_in, d_out, bias, &device);
                    let x = tensor::<3>([b, l, d_in], 3, &device).require_grad();
                    let weights = tensor::<3>([b, l, d_out], 4, &device);
                    let got = ops::linear::forward(&layer, x.clone());
                    let want = ops::linear::reference(&layer, x.clone());
                    let case = format!("{b}×{l}×{d_in}→{d_out}, bias {bias}");
                    assert!(
                        max_diff(got.clone(), want.clone()) < 1e-4,
                        "{case}: forward"
                    );
                    let got = (got * weights.clone()).sum().backward();
                    let want = (want * weights).sum().backward();
                    let dx = max_diff(x.grad(&got).expect("dx"), x.grad(&want).expect("dx"));
                    assert!(dx < 1e-4, "{case}: dx {dx}");
                    let w = layer.weight.val();
                    let dw = max_diff(w.grad(&got).expect("dw"), w.grad(&want).expect("dw"));
                    assert!(dw < 1e-3, "{case}: dweight {dw}");
                    if let Some(bias) = &layer.bias {
                        let bias = bias.val();
                        let db =
                            max_diff(bias.grad(&got).expect("db"), bias.grad(&want).expect("db"));
                        assert!(db < 1e-3, "{case}: dbias {db}");
                    }
                }
            }
        },
    );
}

/// Off the autodiff device it is burn's layer itself.
#[test]
fn linear_is_its_reference_in_inference() {
    let device = Device::flex();
    let layer = layer(24, 40, true, &device);
    let x = tensor::<3>([2, 37, 24], 3, &device);
    let got = ops::linear::forward(&layer, x.clone());
    assert_eq!(max_diff(got, ops::linear::reference(&layer, x)), 0.0);
}

/// The plain product at inference (a batch-1 temporal convolution: the weight as `a`, a few
/// steps as `b`'s columns) on each ISA: narrow products on zm-sgemm, wider ones on the `gemm`
/// crate, all matching burn's `matmul`, with rows enough to split across threads.
#[test]
fn matmul_matches_its_reference_at_inference() {
    let device = Device::flex();
    on_each_isa("matmul_matches_its_reference_at_inference", &device, || {
        for (m, k, n) in [(300, 700, 4), (301, 2100, 16), (7, 5, 64), (50, 40, 100)] {
            let a = tensor::<2>([m, k], 5, &device);
            let b = tensor::<2>([k, n], 6, &device);
            let got = ops::linear::matmul(a.clone(), b.clone());
            let want = ops::linear::matmul_reference(a, b);
            let d = max_diff(got, want);
            // Sums of k products of values in [-1, 1]: rounding grows with k.
            assert!(d < 1e-5 * k as f32, "{m}×{k}×{n}: {d}");
        }
    });
}
