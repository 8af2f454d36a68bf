//! Dropout whose keep-mask is drawn in parallel by ChaCha8, with the `1 / keep` scale folded
//! into the mask (`zm-model`'s `ops::dropout` runs it while training on flex, burn's `Dropout`
//! on every other device).
//!
//! Why: burn's dropout draws its Bernoulli mask one element at a time from the device's
//! generator (about 20 ns per value on flex), then multiplies twice (by the mask, then by the
//! scale), and so does its backward. ACT drops out every transformer sub-layer's output and
//! the attention weights: about 20 M values per training step at ZeroMimic's size, which
//! took about a twentieth of the step. Here the mask costs a few nanoseconds per value and
//! one product each way. The seed is drawn from the device's generator, so a seeded run stays
//! deterministic (and the same for any number of threads).

use burn::tensor::{Device, Distribution, Tensor, TensorData};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Values per generator stream (each chunk has its own stream, so the mask does not depend on
/// how the chunks are shared among threads).
pub const CHUNK: usize = 1 << 16;

/// `input ⊙ mask` for the [`scaled_keep_mask`] of `keep` and `seed`: one product each way.
pub fn dropout<const D: usize>(input: Tensor<D>, keep: f64, seed: u64) -> Tensor<D> {
    let device = input.device();
    let shape = input.shape();
    let mask = scaled_keep_mask(shape.num_elements(), keep, seed);
    input * Tensor::<D>::from_data(TensorData::new(mask, shape), &device)
}

/// A mask seed from two 24-bit draws of the device's generator, so that masks follow the
/// run's seed.
pub fn mask_seed(device: &Device) -> u64 {
    let draws = Tensor::<1>::random([2], Distribution::Uniform(0.0, 1.0), device)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap_or_default();
    let bits = |v: Option<&f32>| (v.copied().unwrap_or(0.0) * (1 << 24) as f32) as u64;
    bits(draws.first()) | bits(draws.get(1)) << 24
}

/// `len` values, each `1 / keep` with probability `keep` and 0 otherwise.
pub fn scaled_keep_mask(len: usize, keep: f64, seed: u64) -> Vec<f32> {
    let scale = (1.0 / keep) as f32;
    let mut mask = vec![0.0f32; len];
    mask.par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(chunk, values)| {
            let mut kept = KeepDraws::new(keep, seed, chunk);
            for v in values {
                *v = if kept.next_kept() { scale } else { 0.0 };
            }
        });
    mask
}

/// The keep-or-drop draws of one [`CHUNK`] of a mask: ops that apply a mask as they compute
/// (instead of reading a mask tensor) draw the same values as [`scaled_keep_mask`].
pub struct KeepDraws {
    rng: ChaCha8Rng,
    /// Kept when a uniform u32 falls below keep·2³².
    threshold: u64,
}

impl KeepDraws {
    /// The draws of chunk `chunk` of the mask of `keep` and `seed`.
    pub fn new(keep: f64, seed: u64, chunk: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(chunk as u64);
        let threshold = (keep * 4_294_967_296.0) as u64;
        Self { rng, threshold }
    }

    /// Whether the next value is kept.
    #[inline]
    pub fn next_kept(&mut self) -> bool {
        u64::from(self.rng.next_u32()) < self.threshold
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mask_keeps_the_asked_share_scaled() {
        let mask = scaled_keep_mask(200_000, 0.9, 7);
        let kept = mask.iter().filter(|&&v| v != 0.0).count() as f64 / mask.len() as f64;
        assert!((kept - 0.9).abs() < 0.005, "kept {kept}");
        let scale = 1.0 / 0.9f32;
        assert!(mask.iter().all(|&v| v == 0.0 || v == scale));
        // The mean is kept: what dropout's scale is for.
        let mean = mask.iter().map(|&v| f64::from(v)).sum::<f64>() / mask.len() as f64;
        assert!((mean - 1.0).abs() < 0.01, "mean {mean}");
    }

    #[test]
    fn the_mask_depends_on_the_seed_only() {
        assert_eq!(
            scaled_keep_mask(70_000, 0.5, 3),
            scaled_keep_mask(70_000, 0.5, 3)
        );
        assert_ne!(
            scaled_keep_mask(70_000, 0.5, 3),
            scaled_keep_mask(70_000, 0.5, 4)
        );
        // Chunks draw from their own streams: no two chunks repeat each other.
        let mask = scaled_keep_mask(2 * CHUNK, 0.5, 3);
        assert_ne!(mask[..CHUNK], mask[CHUNK..]);
    }

    #[cfg(feature = "autodiff")]
    #[test]
    fn the_gradient_is_the_mask() {
        let device = Device::flex().autodiff();
        let x = Tensor::<2>::ones([64, 300], &device).require_grad();
        let y = dropout(x.clone(), 0.75, 9);
        let grad = x.grad(&y.clone().sum().backward()).expect("dx");
        // With an input of ones the output is the mask itself, and so is the gradient.
        let (mask, grad) = (y.into_data(), grad.into_data());
        assert_eq!(mask.try_to_vec::<f32>().ok(), grad.try_to_vec::<f32>().ok());
        let values = mask.try_to_vec::<f32>().unwrap_or_default();
        let dropped = values.iter().filter(|&&v| v == 0.0).count() as f64 / values.len() as f64;
        assert!((dropped - 0.25).abs() < 0.03, "dropped {dropped}");
    }
}
