//! The deterministic fill formula shared with `model/tests/parity/make_fixtures.py`, and the
//! plumbing that turns a committed fixture (`keys.json`, `config.json`, `expected.json`) back
//! into a LeRobot checkpoint directory.
//!
//! CI holds neither the peer checkpoints nor torch, so every peer parameter and every input is a
//! pure function of its state-dict key and element index (see `/work/notes/parity.md`). Python and
//! Rust compute the same `f32` values bit for bit: everything up to `u` is integer arithmetic,
//! and the few `f32` operations after it (`2u - 1`, `0.5 + u`, `0.1 * s`, `s / sqrt(fan_in)`) are
//! single IEEE-754 operations, correctly rounded on both sides.
//!
//! Used by both the ACT and the Diffusion Policy parity tests.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// FNV-1a, 64 bit, over the UTF-8 bytes of a key.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The splitmix64 finalizer (one step of the generator, seeded with `x`).
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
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
        let scale = 1.0 / fan_in.sqrt();
        values.map(|(h, i)| signed_at(h, i) * scale).collect()
    };
    Some(out)
}

/// One state-dict entry of the peer model, as `keys.json` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyEntry {
    /// The LeRobot state-dict key.
    pub key: String,
    /// PyTorch shape.
    pub shape: Vec<usize>,
    /// PyTorch dtype name without the `torch.` prefix (`float32`, `int64`, ...).
    pub dtype: String,
    /// Whether the formula filled it; `false` for buffers the peer computes itself.
    pub filled: bool,
    /// For unfilled float buffers: checksums of the peer's own values, to check the Rust
    /// recomputation against.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checksum: Option<Checksum>,
}

/// A cheap fingerprint of a tensor the fixture does not store in full.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checksum {
    /// Sum of all elements (f64).
    pub sum: f64,
    /// Sum of absolute values (f64).
    pub abs_sum: f64,
    /// The first elements in row-major order (at most 64).
    pub head: Vec<f32>,
}

impl Checksum {
    /// The fingerprint of `values`, computed the way `make_fixtures.py` computes it.
    pub fn of(values: &[f32]) -> Self {
        Self {
            sum: values.iter().map(|&v| f64::from(v)).sum(),
            abs_sum: values.iter().map(|&v| f64::from(v).abs()).sum(),
            head: values.iter().take(64).copied().collect(),
        }
    }

    /// The largest difference between two fingerprints, scaled per element for the sums.
    pub fn max_abs_diff(&self, other: &Checksum, n: usize) -> f64 {
        let n = n.max(1) as f64;
        let head = self
            .head
            .iter()
            .zip(&other.head)
            .map(|(a, b)| f64::from((a - b).abs()))
            .fold(0.0, f64::max);
        let len_mismatch = if self.head.len() == other.head.len() {
            0.0
        } else {
            f64::INFINITY
        };
        head.max((self.sum - other.sum).abs() / n)
            .max((self.abs_sum - other.abs_sum).abs() / n)
            .max(len_mismatch)
    }
}

/// The peer's output(s), as `expected.json` holds them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Expected {
    /// Named output tensors.
    pub outputs: BTreeMap<String, ExpectedTensor>,
    /// Named scalars (losses, ...).
    #[serde(default)]
    pub scalars: BTreeMap<String, f64>,
    /// Free-form facts about how the fixture was made (versions, batch size, ...).
    #[serde(default)]
    pub meta: BTreeMap<String, serde_json::Value>,
}

/// One output tensor, flattened row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExpectedTensor {
    /// Its shape.
    pub shape: Vec<usize>,
    /// Its values.
    pub values: Vec<f32>,
}

/// What can go wrong while reading a fixture or writing the checkpoint built from it.
#[derive(Debug, thiserror::Error)]
pub enum FixtureError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A JSON file did not parse.
    #[error("{path}: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// An unfilled entry has no value the caller could compute.
    #[error("{key}: not filled by the formula and no recomputed value was provided")]
    Unfillable {
        /// Its key.
        key: String,
    },
    /// A recomputed value has the wrong number of elements.
    #[error("{key}: recomputed value has {got} elements, shape {shape:?} needs {want}")]
    WrongLength {
        /// Its key.
        key: String,
        /// Its shape.
        shape: Vec<usize>,
        /// Elements the shape needs.
        want: usize,
        /// Elements provided.
        got: usize,
    },
    /// The safetensors serializer refused the tensors.
    #[error("writing safetensors: {0}")]
    Safetensors(#[from] safetensors::SafeTensorError),
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, FixtureError> {
    let text = std::fs::read_to_string(path).map_err(|source| FixtureError::Io {
        path: path.to_owned(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| FixtureError::Json {
        path: path.to_owned(),
        source,
    })
}

/// Read `<fixture_dir>/keys.json`.
pub fn read_keys(fixture_dir: &Path) -> Result<Vec<KeyEntry>, FixtureError> {
    read_json(&fixture_dir.join("keys.json"))
}

/// Read `<fixture_dir>/expected.json`.
pub fn read_expected(fixture_dir: &Path) -> Result<Expected, FixtureError> {
    read_json(&fixture_dir.join("expected.json"))
}

/// Write a LeRobot checkpoint directory (`config.json` + `model.safetensors`) into `out_dir`
/// from a fixture: every filled entry gets the formula, every unfilled float entry gets what
/// `recompute` returns for it (the Rust side's own value of a buffer the peer computes), and
/// integer / 0-d entries are skipped, as the formula says. The safetensors file holds exactly
/// those keys, all float32.
pub fn write_lerobot_checkpoint(
    fixture_dir: &Path,
    out_dir: &Path,
    recompute: &dyn Fn(&KeyEntry) -> Option<Vec<f32>>,
) -> Result<(), FixtureError> {
    let keys = read_keys(fixture_dir)?;
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::with_capacity(keys.len());
    for entry in &keys {
        if entry.dtype != "float32" || entry.shape.is_empty() {
            continue;
        }
        let values = entry_values(entry, recompute)?;
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        tensors.push((entry.key.clone(), entry.shape.clone(), bytes));
    }
    let views = tensors
        .iter()
        .map(|(key, shape, bytes)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), bytes)
                .map(|view| (key.clone(), view))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let io = |path: PathBuf| move |source| FixtureError::Io { path, source };
    std::fs::create_dir_all(out_dir).map_err(io(out_dir.to_owned()))?;
    let model_path = out_dir.join("model.safetensors");
    safetensors::serialize_to_file(views, None, &model_path)?;
    let config_src = fixture_dir.join("config.json");
    std::fs::copy(&config_src, out_dir.join("config.json")).map_err(io(config_src))?;
    Ok(())
}

fn entry_values(
    entry: &KeyEntry,
    recompute: &dyn Fn(&KeyEntry) -> Option<Vec<f32>>,
) -> Result<Vec<f32>, FixtureError> {
    let want: usize = entry.shape.iter().product();
    let values = if entry.filled {
        param_values(&entry.key, &entry.shape)
    } else {
        recompute(entry)
    }
    .ok_or_else(|| FixtureError::Unfillable {
        key: entry.key.clone(),
    })?;
    if values.len() != want {
        return Err(FixtureError::WrongLength {
            key: entry.key.clone(),
            shape: entry.shape.clone(),
            want,
            got: values.len(),
        });
    }
    Ok(values)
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
