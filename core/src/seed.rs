//! The one seed mixer, SplitMix64, and the named salts that keep the project's random streams
//! apart.
//!
//! Every counter-derived seed in the project (training steps, evaluation trials, parity fixtures)
//! goes through [`stream`], and a stream that shares a user seed with another one is salted with a
//! named constant from [`salt`], so the salt says what the stream is for.

/// SplitMix64's increment, 2⁶⁴/φ: consecutive multiples of it spread over the whole range.
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's output function (Steele, Lea & Flood 2014): a bijection on `u64` whose outputs
/// pass BigCrush even for consecutive inputs, which is what seeding from counters needs.
pub const fn finalize(state: u64) -> u64 {
    let mut z = state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Draw `k` of the SplitMix64 stream at `seed`: the state `seed + k·γ`, finalized. Draws of one
/// stream are independent, so a counter (a step, a trial) picks its own seed.
pub const fn stream(seed: u64, k: u64) -> u64 {
    finalize(seed.wrapping_add(k.wrapping_mul(GOLDEN_GAMMA)))
}

/// One step of the SplitMix64 generator from state `x`: its first output (Vigna's reference code).
pub const fn splitmix64(x: u64) -> u64 {
    stream(x, 1)
}

/// Salts XOR-ed into a user seed so that streams drawn from one seed never coincide.
pub mod salt {
    /// The train / validation split of clips.
    pub const TRAIN_VALIDATION_SPLIT: u64 = super::GOLDEN_GAMMA;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_the_reference_sequence() {
        // The first outputs of Vigna's SplitMix64 seeded with 0.
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(stream(0, 2), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(stream(0, 3), 0x06C4_5D18_8009_454F);
    }

    #[test]
    fn draws_of_a_stream_differ() {
        assert_ne!(stream(7, 0), stream(7, 1));
        assert_ne!(stream(7, 1), stream(8, 1));
    }
}
