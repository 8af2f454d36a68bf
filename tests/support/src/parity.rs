//! The parity fixtures of the PyTorch peer (`keys.json`, `config.json`, `expected.json`, made
//! by `model/tests/parity/make_fixtures.py`) turned back into a LeRobot checkpoint directory,
//! with the formula of `zm_model::fill`. CI holds neither the peer checkpoints nor torch.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use zm_model::fill::param_values;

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
