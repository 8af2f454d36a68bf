//! Helpers shared by the fused ops' tests.

use burn::tensor::{Device, Tensor, TensorData};

/// Fixed values (not the device's generator, which other tests draw from concurrently):
/// element `i` is `((37·i + 11·salt) mod 23) / divisor − offset`.
pub fn ramp<const N: usize>(
    shape: [usize; N],
    salt: usize,
    (divisor, offset): (f32, f32),
    device: &Device,
) -> Tensor<N> {
    let len: usize = shape.iter().product();
    let values: Vec<f32> = (0..len)
        .map(|i| ((i * 37 + salt * 11) % 23) as f32 / divisor - offset)
        .collect();
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// The largest absolute difference between two tensors of one shape.
pub fn max_diff<const N: usize>(a: Tensor<N>, b: Tensor<N>) -> f32 {
    (a - b).abs().max().into_scalar::<f32>()
}
