//! The run's seeded randomness: each epoch's shuffled batches, and each step's random
//! generator and device seed, all functions of the seed and position so a resume replays them.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::data::batch::{SampleDraw, augment_seed};

/// The shuffled batches of epoch `epoch`: a seeded permutation of the training rows, cut into
/// batches (a trailing partial batch is dropped unless it is the only one).
pub fn epoch_plan(
    train: &[usize],
    batch_size: usize,
    seed: u64,
    epoch: usize,
) -> Vec<Vec<SampleDraw>> {
    let mut order = train.to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0E90_C45E);
    rng.set_stream(epoch as u64);
    order.shuffle(&mut rng);
    let mut batches: Vec<Vec<SampleDraw>> = order
        .chunks(batch_size)
        .enumerate()
        .map(|(b, rows)| {
            rows.iter()
                .enumerate()
                .map(|(i, &row)| SampleDraw {
                    row,
                    augment_seed: Some(augment_seed(seed, epoch, b * batch_size + i)),
                })
                .collect()
        })
        .collect();
    if batches.len() > 1 && batches.last().is_some_and(|b| b.len() < batch_size) {
        batches.pop();
    }
    batches
}

/// The random generator of optimizer step `step` (CVAE ε, diffusion noise and timesteps).
pub(super) fn step_rng(seed: u64, step: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x57E9_0000);
    rng.set_stream(step);
    rng
}

/// The device seed of step `step` (dropout draws), one per step so a resume replays it.
pub(super) fn device_seed(seed: u64, step: u64) -> u64 {
    let mut z = seed.wrapping_add(step.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
