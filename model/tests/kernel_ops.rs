//! Every CPU kernel behind `zm_model::ops` against its op's reference
//! (`zm_model::ops::*::reference`, burn's standard ops): the same output and, with the
//! `autodiff` feature, the same gradients. Ops that draw a dropout mask are checked through
//! their kernel with a fixed seed against the reference with the same mask; the others through
//! their dispatch point (`ops::*::forward`). A test that cannot run on this CPU records a skip
//! (`zm_test_support::skip`), which the run's closing summary lists; one that runs, runs once per
//! ISA this CPU has and records each.

mod attention;
mod basic_block;
mod conv;
mod dropout;
mod feed_forward;
mod linear;
mod residual_norm;

use burn::tensor::Device;
use zm_model::ops;

/// Runs `check` once under each ISA this CPU has ([`zm_sgemm::on_each_isa`], `scalar` being
/// the reference path, so there it checks the dispatch alone), recording each as run; on a
/// device where no kernel runs, records a skip instead.
pub fn on_each_isa(test: &str, device: &Device, mut check: impl FnMut()) {
    if !ops::on_flex(device) {
        zm_test_support::skip(test, "the kernels run only on flex");
        return;
    }
    zm_sgemm::on_each_isa(|isa| {
        check();
        zm_test_support::ran_isa(test, isa.name());
    });
}

/// Fixed values (not the device's generator, which other tests draw from concurrently):
/// element `i` is `((37·i + 11·salt) mod 23) / divisor − offset`.
pub fn ramp<const N: usize>(
    shape: [usize; N],
    salt: usize,
    (divisor, offset): (f32, f32),
    device: &Device,
) -> burn::tensor::Tensor<N> {
    let len: usize = shape.iter().product();
    let values: Vec<f32> = (0..len)
        .map(|i| ((i * 37 + salt * 11) % 23) as f32 / divisor - offset)
        .collect();
    burn::tensor::Tensor::from_data(burn::tensor::TensorData::new(values, shape), device)
}

/// The largest absolute difference between two tensors of one shape.
pub fn max_diff<const N: usize>(a: burn::tensor::Tensor<N>, b: burn::tensor::Tensor<N>) -> f32 {
    (a - b).abs().max().into_scalar::<f32>()
}
