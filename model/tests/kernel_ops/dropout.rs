//! `ops::dropout`: while training on flex, the kernel's mask (`zm_kernels::dropout`), whose
//! gradient is the mask itself; at inference burn's reference, which passes its input through.

#[cfg(feature = "autodiff")]
#[test]
fn the_gradient_is_the_mask_and_inference_passes_through() {
    use burn::nn::DropoutConfig;
    use burn::tensor::{Device, Tensor};
    use zm_model::ops;

    let layer = DropoutConfig::new(0.25).init();
    let device = Device::flex().autodiff();
    let x = Tensor::<2>::ones([64, 300], &device).require_grad();
    let y = ops::dropout::forward(&layer, x.clone());
    let grad = x.grad(&y.clone().sum().backward()).expect("dx");
    // With an input of ones the output is the mask itself, and so is the gradient.
    let (mask, grad) = (y.into_data(), grad.into_data());
    assert_eq!(mask.try_to_vec::<f32>().ok(), grad.try_to_vec::<f32>().ok());
    let values = mask.try_to_vec::<f32>().unwrap_or_default();
    let dropped = values.iter().filter(|&&v| v == 0.0).count() as f64 / values.len() as f64;
    assert!((dropped - 0.25).abs() < 0.03, "dropped {dropped}");
    // Off the autodiff device (inference) nothing is dropped, as in the reference.
    let plain = Tensor::<2>::ones([4, 5], &Device::flex());
    let got = ops::dropout::forward(&layer, plain.clone()).sum();
    assert_eq!(got.into_scalar::<f32>(), 20.0);
    let want = ops::dropout::reference(&layer, plain).sum();
    assert_eq!(want.into_scalar::<f32>(), 20.0);
}
