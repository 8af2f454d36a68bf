//! The train/validation split, by clip: every frame of a clip lands on the same side, so
//! validation measures generalization to unseen clips, not to neighbouring frames.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

/// Clip indices of each side, sorted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClipSplit {
    pub train: Vec<u32>,
    pub validation: Vec<u32>,
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error(
    "{clips} clip(s) with samples: at least 2 are needed to hold out whole clips for validation"
)]
pub struct TooFewClips {
    pub clips: usize,
}

/// Holds out `max(min_clips, round(fraction · n))` of `clips` (seeded shuffle), always leaving
/// at least one clip for training.
pub fn split_clips(
    clips: &[u32],
    fraction: f64,
    min_clips: usize,
    seed: u64,
) -> Result<ClipSplit, TooFewClips> {
    if clips.len() < 2 {
        return Err(TooFewClips { clips: clips.len() });
    }
    let mut order = clips.to_vec();
    order.sort_unstable();
    order.dedup();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9E37_79B9_7F4A_7C15);
    order.shuffle(&mut rng);
    let wanted = ((fraction * order.len() as f64).round() as usize)
        .max(min_clips)
        .max(1);
    let n_val = wanted.min(order.len() - 1);
    let mut validation = order[..n_val].to_vec();
    let mut train = order[n_val..].to_vec();
    validation.sort_unstable();
    train.sort_unstable();
    Ok(ClipSplit { train, validation })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sides_are_disjoint_seeded_and_cover_every_clip() {
        let clips: Vec<u32> = (0..20).collect();
        let a = split_clips(&clips, 0.2, 1, 7).unwrap();
        assert_eq!(a, split_clips(&clips, 0.2, 1, 7).unwrap());
        assert_eq!(a.validation.len(), 4);
        let mut all: Vec<u32> = a.train.iter().chain(&a.validation).copied().collect();
        all.sort_unstable();
        assert_eq!(all, clips);
        assert_ne!(
            a.validation,
            split_clips(&clips, 0.2, 1, 8).unwrap().validation
        );
    }

    #[test]
    fn one_clip_always_stays_for_training() {
        let s = split_clips(&[3, 9], 0.9, 5, 0).unwrap();
        assert_eq!((s.train.len(), s.validation.len()), (1, 1));
        assert_eq!(split_clips(&[1], 0.1, 1, 0), Err(TooFewClips { clips: 1 }));
    }
}
