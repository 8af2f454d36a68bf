//! The deterministic fill shared with the PyTorch peer (`torch_ref.py` and the parity
//! fixtures' `make_fixtures.py`): every peer parameter and every input is a pure function of
//! its state-dict key and element index, so that a benchmark times the same weights and inputs
//! on both sides, and a parity fixture needs no stored tensors.
//!
//! ```text
//! h = fnv1a64(key)      u_i = (splitmix64(h ⊕ i) >> 40) / 2²⁴ ∈ [0, 1)      s_i = 2 u_i − 1
//! ```
//!
//! Python and Rust compute the same `f32` values bit for bit: everything up to `u` is integer
//! arithmetic, and the few `f32` operations after it (`2u − 1`, `0.5 + u`, `0.1 s`,
//! `s / √fan_in`) are single IEEE-754 operations, correctly rounded on both sides.

use alloc::vec::Vec;

pub use zm_core::seed::splitmix64;

/// FNV-1a, 64 bit, over the UTF-8 bytes of a key.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// `u` for element `i` of the tensor whose key hashes to `key_hash`: in `[0, 1)`, exact in f32.
pub fn unit_at(key_hash: u64, i: u64) -> f32 {
    (splitmix64(key_hash ^ i) >> 40) as f32 / 16_777_216.0
}

/// `s = 2u - 1` for element `i`: in `[-1, 1)`.
pub fn signed_at(key_hash: u64, i: u64) -> f32 {
    2.0 * unit_at(key_hash, i) - 1.0
}

/// `n` values `u` in `[0, 1)` for the pseudo-key `key` (inputs such as images).
pub fn unit_values(key: &str, n: usize) -> Vec<f32> {
    let h = fnv1a64(key.as_bytes());
    (0..n as u64).map(|i| unit_at(h, i)).collect()
}

/// `n` values `s` in `[-1, 1)` for the pseudo-key `key` (inputs such as states and actions).
pub fn signed_values(key: &str, n: usize) -> Vec<f32> {
    let h = fnv1a64(key.as_bytes());
    (0..n as u64).map(|i| signed_at(h, i)).collect()
}

/// Unit-variance uniform noise: `s * sqrt(3)` (the `input.noise` pseudo-key of DP).
pub fn noise_values(key: &str, n: usize) -> Vec<f32> {
    signed_values(key, n)
        .into_iter()
        .map(|s| s * 1.732_050_8_f32)
        .collect()
}

/// The value of every element of the parameter `key` with PyTorch shape `shape`, or `None` for
/// the 0-d tensors the formula leaves alone.
pub fn param_values(key: &str, shape: &[usize]) -> Option<Vec<f32>> {
    if shape.is_empty() {
        return None;
    }
    let n: usize = shape.iter().product();
    let h = fnv1a64(key.as_bytes());
    let values = (0..n as u64).map(|i| (h, i));
    let out = if key.ends_with("running_var") {
        values.map(|(h, i)| 0.5 + unit_at(h, i)).collect()
    } else if key.ends_with("running_mean") {
        values.map(|(h, i)| 0.1 * signed_at(h, i)).collect()
    } else if shape.len() == 1 && key.ends_with("weight") {
        values.map(|(h, i)| 1.0 + 0.1 * signed_at(h, i)).collect()
    } else if shape.len() == 1 {
        values.map(|(h, i)| 0.1 * signed_at(h, i)).collect()
    } else {
        let fan_in = (n / shape[0]) as f32;
        let scale = 1.0 / libm::sqrtf(fan_in);
        values.map(|(h, i)| signed_at(h, i) * scale).collect()
    };
    Some(out)
}

/// The largest absolute difference between two equally long slices (`inf` if lengths differ
/// or a value is NaN).
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    if a.len() != b.len() {
        return f32::INFINITY;
    }
    a.iter().zip(b).fold(0.0_f32, |m, (x, y)| {
        let d = (x - y).abs();
        if d.is_nan() { f32::INFINITY } else { m.max(d) }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv_matches_reference_vectors() {
        // Published FNV-1a 64 test vectors.
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn splitmix_matches_reference_sequence() {
        // splitmix64 seeded with 0 produces 0xe220a8397b1dcdaf first (Vigna's reference code).
        assert_eq!(splitmix64(0), 0xe220a8397b1dcdaf);
    }

    #[test]
    fn value_ranges_follow_the_rules() {
        let var = param_values("a.bn1.running_var", &[100]).unwrap();
        assert!(var.iter().all(|v| (0.5..1.5).contains(v)));
        let mean = param_values("a.bn1.running_mean", &[100]).unwrap();
        assert!(mean.iter().all(|v| (-0.1..0.1).contains(v)));
        let scale = param_values("a.norm1.weight", &[100]).unwrap();
        assert!(scale.iter().all(|v| (0.9..1.1).contains(v)));
        let bias = param_values("a.norm1.bias", &[100]).unwrap();
        assert!(bias.iter().all(|v| (-0.1..0.1).contains(v)));
        let w = param_values("a.conv.weight", &[4, 16, 1, 1]).unwrap();
        assert!(w.iter().all(|v| (-0.25..0.25).contains(v)));
        assert!(w.iter().any(|v| v.abs() > 0.2));
        assert_eq!(param_values("a.num_batches_tracked", &[]), None);
    }

    #[test]
    fn keys_change_values() {
        assert_ne!(signed_values("x", 8), signed_values("y", 8));
        assert_eq!(signed_values("x", 8), signed_values("x", 8));
    }
}
