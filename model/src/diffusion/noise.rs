//! Host-side random draws (noise, timesteps, crop offsets) from a caller-owned RNG, so runs are
//! reproducible on every backend and independent of burn's global device seed.

use alloc::vec::Vec;

use burn::prelude::*;
use rand::Rng;
use rand_distr::StandardNormal;

/// A `[d0, …]` tensor of independent standard-normal f32 draws.
pub fn standard_normal<const D: usize>(
    rng: &mut impl Rng,
    shape: [usize; D],
    device: &Device,
) -> Tensor<D> {
    let n: usize = shape.iter().product();
    let values: Vec<f32> = (0..n).map(|_| rng.sample(StandardNormal)).collect();
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// `batch` training timesteps, uniform in `[0, num_train_timesteps)` (LeRobot's `randint`).
pub fn uniform_timesteps(
    rng: &mut impl Rng,
    batch: usize,
    num_train_timesteps: usize,
) -> Vec<usize> {
    (0..batch)
        .map(|_| rng.random_range(0..num_train_timesteps.max(1)))
        .collect()
}
