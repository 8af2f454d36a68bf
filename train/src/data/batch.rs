//! One batch on the host: images `[B, 2, 3, H, W]` (current, goal), normalized state
//! `[B, 6]`, normalized action targets `[B, T, 6]` with their padding mask `[B, T]` (T = the
//! network's horizon; steps past the dataset's chunk are padded copies of its last step), and
//! the raw chunk for measuring L1 in metres and radians. Samples are decoded and augmented in
//! parallel; a frame that fails to decode drops its sample and is counted.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use zm_datasets::format::SampleRow;

use super::image::{FrameStore, Jitter, write_chw};
use super::{Normalizer, TrainData};
use crate::config::AugmentConfig;

/// Sizes of the tensors a batch fills.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchShape {
    /// `(width, height)`.
    pub image: (u32, u32),
    /// Steps the network predicts (ACT: the chunk; DP: the horizon).
    pub horizon: usize,
    /// Steps in the dataset's chunk.
    pub chunk: usize,
}

#[derive(Debug, Clone, Default)]
pub struct HostBatch {
    pub len: usize,
    pub images: Vec<f32>,
    pub state: Vec<f32>,
    pub action: Vec<f32>,
    pub is_pad: Vec<bool>,
    /// `[B, chunk, 6]` in original units.
    pub raw_action: Vec<f32>,
    /// `[B, chunk]`.
    pub raw_pad: Vec<bool>,
    /// `[B, 6]` in original units.
    pub raw_state: Vec<f32>,
    /// Samples dropped because a frame did not decode, with the first reason.
    pub skipped: usize,
    pub skipped_reason: Option<String>,
}

/// Everything a batch is made from.
pub struct BatchSource<'a> {
    pub data: &'a TrainData,
    pub frames: &'a FrameStore,
    pub shape: BatchShape,
}

/// How one sample is drawn: which row, and the seed of its augmentation (`None` = none).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleDraw {
    pub row: usize,
    pub augment_seed: Option<u64>,
}

struct OneSample {
    images: Vec<f32>,
    state: [f32; 6],
    action: Vec<f32>,
    is_pad: Vec<bool>,
    row: usize,
}

impl BatchSource<'_> {
    /// Builds the batch of `draws` (augmented as `augment` says where a draw has a seed).
    pub fn build(&self, draws: &[SampleDraw], augment: &AugmentConfig) -> HostBatch {
        let results: Vec<Result<OneSample, String>> =
            draws.par_iter().map(|d| self.sample(d, augment)).collect();
        let mut batch = HostBatch::default();
        for r in results {
            match r {
                Ok(s) => self.push(&mut batch, s),
                Err(reason) => {
                    batch.skipped += 1;
                    batch.skipped_reason.get_or_insert(reason);
                }
            }
        }
        batch
    }

    fn sample(&self, draw: &SampleDraw, augment: &AugmentConfig) -> Result<OneSample, String> {
        let row = &self.data.rows[draw.row];
        let (w, h) = self.shape.image;
        let plane = 3 * (w * h) as usize;
        let current_path = self.data.root.join(&row.image);
        let goal_path = self
            .data
            .goals
            .get(&row.clip)
            .ok_or_else(|| format!("clip {} has no goal image", row.clip))?;
        let current = self
            .frames
            .load(&current_path)
            .map_err(|e| format!("{}: {e}", current_path.display()))?;
        let goal = self
            .frames
            .load(goal_path)
            .map_err(|e| format!("{}: {e}", goal_path.display()))?;
        let mut images = vec![0f32; 2 * plane];
        let mut rng = draw
            .augment_seed
            .filter(|_| augment.enabled)
            .map(ChaCha8Rng::seed_from_u64);
        for (k, img) in [current, goal].iter().enumerate() {
            let jitter = match rng.as_mut() {
                Some(r) => Jitter::draw(r, augment, (w, h)),
                None => Jitter::NONE,
            };
            write_chw(img, &jitter, &mut images[k * plane..(k + 1) * plane]);
        }
        let (action, is_pad) = targets(&self.data.normalizer, row, self.shape);
        Ok(OneSample {
            images,
            state: self.data.normalizer.normalize_state(&row.state),
            action,
            is_pad,
            row: draw.row,
        })
    }

    fn push(&self, batch: &mut HostBatch, s: OneSample) {
        let row = &self.data.rows[s.row];
        batch.len += 1;
        batch.images.extend_from_slice(&s.images);
        batch.state.extend_from_slice(&s.state);
        batch.action.extend_from_slice(&s.action);
        batch.is_pad.extend_from_slice(&s.is_pad);
        batch.raw_action.extend_from_slice(&row.action);
        batch.raw_pad.extend_from_slice(&row.action_is_pad);
        batch.raw_state.extend_from_slice(&row.state);
    }
}

/// Normalized targets over the network's horizon: the chunk's steps, then copies of the last
/// one flagged as padding (or the first `horizon` steps when the chunk is longer).
fn targets(normalizer: &Normalizer, row: &SampleRow, shape: BatchShape) -> (Vec<f32>, Vec<bool>) {
    let normalized = normalizer.normalize_action(&row.action);
    let mut action = Vec::with_capacity(shape.horizon * 6);
    let mut is_pad = Vec::with_capacity(shape.horizon);
    for k in 0..shape.horizon {
        let src = k.min(shape.chunk - 1);
        action.extend_from_slice(&normalized[src * 6..src * 6 + 6]);
        is_pad.push(k >= shape.chunk || row.action_is_pad[src]);
    }
    (action, is_pad)
}

/// A seed for sample `position` of epoch `epoch`: one ChaCha stream per epoch, so a resumed
/// run draws exactly what the uninterrupted one would have.
pub fn augment_seed(seed: u64, epoch: usize, position: usize) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xA06_0E7A_7105);
    rng.set_stream(epoch as u64);
    rng.set_word_pos(position as u128 * 2);
    rand::Rng::random(&mut rng)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn augmentation_seeds_are_positional() {
        assert_eq!(augment_seed(1, 2, 3), augment_seed(1, 2, 3));
        assert_ne!(augment_seed(1, 2, 3), augment_seed(1, 2, 4));
        assert_ne!(augment_seed(1, 2, 3), augment_seed(1, 3, 3));
    }
}
