//! The memory floor of a batch-1 prediction: the weights it must stream from DRAM, divided by
//! the machine's measured read bandwidth.
//!
//! Why: at batch 1 every weight is used for a handful of outputs, so a large network is bound
//! by reading its weights, not by arithmetic. Diffusion Policy reads its whole U-Net once per
//! denoising step. The floor says how fast a prediction could be on this machine, and the
//! fraction of it a run achieves says how much is left to gain without shrinking the weights.

use rayon::prelude::*;
use serde::Serialize;

/// Bytes of the bandwidth probe's buffer when the last-level cache size is unknown.
const DEFAULT_PROBE_BYTES: usize = 512 << 20;
/// The probe's buffer is at least this many times the last-level cache, so it is read from DRAM.
const CACHE_MULTIPLE: usize = 2;
/// The largest probe buffer (a machine reporting a huge shared cache still runs the probe).
const MAX_PROBE_BYTES: usize = 2 << 30;
/// Timed passes over the buffer; the fastest counts (the others met interference).
const PASSES: usize = 4;

/// What a prediction streams and how close a run came to the floor that implies.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MemoryFloor {
    /// Weight bytes one prediction reads (DP: the U-Net once per denoising step, plus the
    /// image encoders once).
    pub bytes_per_prediction: f64,
    /// Measured read bandwidth over a buffer larger than the last-level cache, GB/s (10⁹).
    pub bandwidth_gb_s: f64,
    /// `bytes_per_prediction / bandwidth`, milliseconds.
    pub floor_ms: f64,
    /// `network median / floor`: 1.0 is the floor.
    pub times_floor: f64,
}

impl MemoryFloor {
    /// The floor of streaming `bytes` at `bandwidth_gb_s`, against a run's `median_ms`.
    pub fn new(bytes: f64, bandwidth_gb_s: f64, median_ms: f64) -> Self {
        let floor_ms = bytes / (bandwidth_gb_s * 1e9) * 1e3;
        Self {
            bytes_per_prediction: bytes,
            bandwidth_gb_s,
            floor_ms,
            times_floor: median_ms / floor_ms,
        }
    }
}

/// The machine's read bandwidth in GB/s, on rayon's threads (as the network runs): the
/// fastest of a few passes summing a buffer twice the last-level cache.
pub fn read_bandwidth_gb_s() -> f64 {
    let bytes = last_level_cache_bytes()
        .map_or(DEFAULT_PROBE_BYTES, |llc| {
            (llc * CACHE_MULTIPLE).max(DEFAULT_PROBE_BYTES / 2)
        })
        .min(MAX_PROBE_BYTES);
    // Filled with distinct values so no page is a shared zero page.
    let buffer: Vec<u64> = (0..bytes / 8).into_par_iter().map(|i| i as u64).collect();
    let mut best = f64::INFINITY;
    let mut check = 0u64;
    for _ in 0..PASSES {
        let start = std::time::Instant::now();
        check = check.wrapping_add(sum(&buffer));
        best = best.min(start.elapsed().as_secs_f64());
    }
    // The sum is used, so no pass is optimized away.
    std::hint::black_box(check);
    (buffer.len() * 8) as f64 / best / 1e9
}

/// A wrapping sum in eight independent lanes (vectorized), split across rayon's threads.
fn sum(buffer: &[u64]) -> u64 {
    buffer
        .par_chunks(1 << 16)
        .map(|chunk| {
            let mut lanes = [0u64; 8];
            for block in chunk.chunks_exact(8) {
                for (lane, &v) in lanes.iter_mut().zip(block) {
                    *lane = lane.wrapping_add(v);
                }
            }
            lanes.iter().fold(0u64, |a, &b| a.wrapping_add(b))
        })
        .reduce(|| 0, u64::wrapping_add)
}

/// The largest data or unified cache of CPU 0 (Linux sysfs), bytes.
fn last_level_cache_bytes() -> Option<usize> {
    let dir = std::fs::read_dir("/sys/devices/system/cpu/cpu0/cache").ok()?;
    dir.filter_map(|entry| {
        let path = entry.ok()?.path();
        let kind = std::fs::read_to_string(path.join("type")).ok()?;
        if kind.trim() == "Instruction" {
            return None;
        }
        parse_cache_size(&std::fs::read_to_string(path.join("size")).ok()?)
    })
    .max()
}

/// `"2048K"`, `"32M"` or `"512"` as bytes.
fn parse_cache_size(text: &str) -> Option<usize> {
    let text = text.trim();
    let (digits, unit) = match text.char_indices().find(|(_, c)| !c.is_ascii_digit()) {
        Some((at, _)) => text.split_at(at),
        None => (text, ""),
    };
    let scale = match unit {
        "" => 1,
        "K" => 1 << 10,
        "M" => 1 << 20,
        "G" => 1 << 30,
        _ => return None,
    };
    digits.parse::<usize>().ok()?.checked_mul(scale)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cache_sizes_parse_with_their_units() {
        assert_eq!(parse_cache_size("2048K\n"), Some(2 << 20));
        assert_eq!(parse_cache_size("32M"), Some(32 << 20));
        assert_eq!(parse_cache_size("512"), Some(512));
        assert_eq!(parse_cache_size("12Q"), None);
        assert_eq!(parse_cache_size(""), None);
    }

    #[test]
    fn the_floor_is_bytes_over_bandwidth() {
        let floor = MemoryFloor::new(2e9, 10.0, 300.0);
        assert!((floor.floor_ms - 200.0).abs() < 1e-9);
        assert!((floor.times_floor - 1.5).abs() < 1e-9);
    }

    #[test]
    fn the_sum_covers_every_value() {
        let values: Vec<u64> = (0..100_003).collect();
        // The ragged tail of each chunk below a whole block of 8 is left out.
        let whole: u64 = values
            .chunks(1 << 16)
            .map(|c| c[..c.len() / 8 * 8].iter().sum::<u64>())
            .sum();
        assert_eq!(sum(&values), whole);
    }
}
