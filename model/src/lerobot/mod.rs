//! Importers for LeRobot checkpoint directories (`config.json` + `model.safetensors`).
//!
//! An import is all or nothing: every checkpoint key must land in a module parameter (or, for
//! a buffer the network computes itself, be checked against that computation), and every
//! module parameter must be filled; anything else is a [`LerobotImportError`] naming the keys.
//!
//! The pieces shared by the ACT and Diffusion Policy importers live here: reading the
//! safetensors file ([`read_safetensors`]), PyTorch → burn layout helpers
//! ([`RawTensor::linear_weight`]) and the all-or-nothing apply ([`apply_tensors`]).

pub mod act;
pub mod diffusion;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::tensor::TensorData;
use burn_store::ModuleSnapshot;

/// What can go wrong while importing a LeRobot checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum LerobotImportError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// `config.json` is not JSON, or a field has the wrong type.
    #[error("{path}: {message}")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The checkpoint uses an option this port does not implement.
    #[error("unsupported LeRobot option `{field}` = {value}: {why}")]
    Unsupported {
        /// The config field.
        field: String,
        /// Its value, as JSON.
        value: String,
        /// Why it is refused.
        why: String,
    },
    /// `config.json` has fields this importer does not know; refusing beats guessing.
    #[error("unknown LeRobot config fields {0:?}")]
    UnknownConfigFields(Vec<String>),
    /// The safetensors file is malformed or truncated.
    #[error("{path}: {message}")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A tensor has a dtype the importer cannot convert to f32.
    #[error("{key}: unsupported dtype {dtype}")]
    Dtype {
        /// The checkpoint key.
        key: String,
        /// Its dtype.
        dtype: String,
    },
    /// A tensor has a shape the mapping cannot use (for example a packed projection not 3d × d).
    #[error("{key}: shape {shape:?}, expected {expected}")]
    Shape {
        /// The checkpoint key.
        key: String,
        /// Its shape.
        shape: Vec<usize>,
        /// What was expected.
        expected: String,
    },
    /// Checkpoint keys that no module parameter takes.
    #[error("{n} checkpoint keys are not used by the model: {0:?}", n = .0.len())]
    UnusedKeys(Vec<String>),
    /// Module parameters the checkpoint does not fill.
    #[error("{n} model parameters are missing from the checkpoint: {0:?}", n = .0.len())]
    MissingParameters(Vec<String>),
    /// Tensors that reached a parameter of a different shape.
    #[error("shape mismatches: {0:?}")]
    ShapeMismatch(Vec<String>),
    /// A stored buffer differs from the value the network computes itself.
    #[error("{key}: stored buffer differs from the recomputed one by {max_abs_diff}")]
    BufferMismatch {
        /// The checkpoint key.
        key: String,
        /// Largest element difference.
        max_abs_diff: f32,
    },
    /// The model could not be built from the parsed config.
    #[error("invalid model config: {0}")]
    Model(String),
    /// A config refusal (an option, unknown fields, the model), with the file it came from.
    #[error("{path}: {source}")]
    InFile {
        /// The `config.json`.
        path: PathBuf,
        /// The refusal.
        source: Box<LerobotImportError>,
    },
}

impl LerobotImportError {
    /// The refusal with `path` attached, for the variants that carry no path of their own.
    pub fn in_file(self, path: &Path) -> Self {
        match self {
            e @ (Self::Unsupported { .. } | Self::UnknownConfigFields(_) | Self::Model(_)) => {
                Self::InFile {
                    path: path.to_owned(),
                    source: Box::new(e),
                }
            }
            e => e,
        }
    }

    /// The refusal itself, without the file [`LerobotImportError::InFile`] wraps it in.
    pub fn root(&self) -> &Self {
        match self {
            Self::InFile { source, .. } => source.root(),
            e => e,
        }
    }
}

/// A checkpoint tensor converted to f32, PyTorch layout (row-major, PyTorch shape).
#[derive(Debug, Clone, PartialEq)]
pub struct RawTensor {
    /// PyTorch shape.
    pub shape: Vec<usize>,
    /// Row-major values.
    pub values: Vec<f32>,
}

/// Config fields of every LeRobot policy that do not change the network: runtime and hub
/// settings, and the normalizer mapping (statistics come from their own file).
pub(crate) const RUNTIME_FIELDS: &[&str] = &[
    "type",
    "device",
    "use_amp",
    "use_peft",
    "push_to_hub",
    "repo_id",
    "private",
    "tags",
    "license",
    "pretrained_path",
    "normalization_mapping",
];

/// A config value the import refuses by name, with why.
pub(crate) fn unsupported(
    field: &str,
    value: impl std::fmt::Debug,
    why: &str,
) -> LerobotImportError {
    LerobotImportError::Unsupported {
        field: field.to_owned(),
        value: format!("{value:?}"),
        why: why.to_owned(),
    }
}

impl RawTensor {
    /// As burn data of the same shape (convolutions, embeddings, norms, biases).
    pub fn into_data(self) -> TensorData {
        TensorData::new(self.values, self.shape)
    }

    /// A PyTorch `nn.Linear` weight `[out, in]` as burn's `[in, out]`.
    pub fn linear_weight(&self, key: &str) -> Result<TensorData, LerobotImportError> {
        let [rows, cols] = self.shape[..] else {
            return Err(LerobotImportError::Shape {
                key: key.to_owned(),
                shape: self.shape.clone(),
                expected: "a 2-D Linear weight".into(),
            });
        };
        let mut t = vec![0.0; rows * cols];
        for (r, row) in self.values.chunks_exact(cols).enumerate() {
            for (c, &v) in row.iter().enumerate() {
                t[c * rows + r] = v;
            }
        }
        Ok(TensorData::new(t, [cols, rows]))
    }

    /// Split along dim 0 into `n` equal row blocks (PyTorch's packed `in_proj_*`).
    pub fn split_rows(&self, key: &str, n: usize) -> Result<Vec<RawTensor>, LerobotImportError> {
        let rows = self.shape.first().copied().unwrap_or(0);
        if rows == 0 || rows % n != 0 {
            return Err(LerobotImportError::Shape {
                key: key.to_owned(),
                shape: self.shape.clone(),
                expected: format!("a first dimension divisible by {n}"),
            });
        }
        let block = self.values.len() / n;
        let mut shape = self.shape.clone();
        shape[0] = rows / n;
        Ok(self
            .values
            .chunks_exact(block)
            .map(|values| RawTensor {
                shape: shape.clone(),
                values: values.to_vec(),
            })
            .collect())
    }
}

/// Read every tensor of a safetensors file as f32 (F32, F16, BF16 and F64 are converted).
pub fn read_safetensors(path: &Path) -> Result<BTreeMap<String, RawTensor>, LerobotImportError> {
    let bytes = std::fs::read(path).map_err(|source| LerobotImportError::Io {
        path: path.to_owned(),
        source,
    })?;
    let file = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| {
        LerobotImportError::Safetensors {
            path: path.to_owned(),
            message: e.to_string(),
        }
    })?;
    file.iter()
        .map(|(key, view)| {
            let values = dtype_to_f32(key, view.dtype(), view.data())?;
            let raw = RawTensor {
                shape: view.shape().to_vec(),
                values,
            };
            Ok((key.to_owned(), raw))
        })
        .collect()
}

/// Little-endian F32, F64, BF16 or F16 values as f32; any other dtype is refused.
pub(crate) fn dtype_to_f32(
    key: &str,
    dtype: safetensors::Dtype,
    data: &[u8],
) -> Result<Vec<f32>, LerobotImportError> {
    use safetensors::Dtype;
    let words = |n: usize| data.chunks_exact(n);
    let values = match dtype {
        Dtype::F32 => words(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
        Dtype::F64 => words(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as f32)
            .collect(),
        Dtype::BF16 => words(2)
            .map(|b| f32::from_bits(u32::from(u16::from_le_bytes([b[0], b[1]])) << 16))
            .collect(),
        Dtype::F16 => words(2)
            .map(|b| f16_to_f32(u16::from_le_bytes([b[0], b[1]])))
            .collect(),
        other => {
            return Err(LerobotImportError::Dtype {
                key: key.to_owned(),
                dtype: format!("{other:?}"),
            });
        }
    };
    Ok(values)
}

/// IEEE half → single, exact (subnormals, infinities and NaN included).
fn f16_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = i32::from((h >> 10) & 0x1f);
    let frac = f32::from(h & 0x3ff);
    match exp {
        0 => sign * frac * 2f32.powi(-24),
        31 if frac == 0.0 => sign * f32::INFINITY,
        31 => f32::NAN,
        _ => sign * (1.0 + frac / 1024.0) * 2f32.powi(exp - 15),
    }
}

/// One tensor on its way into a module: the burn parameter path, the checkpoint key it came
/// from (for error messages), and the data in burn layout.
#[derive(Debug, Clone)]
pub struct MappedTensor {
    /// burn module path, without enum variant names (`encoder.layers.0.ff.linear1.weight`).
    pub path: String,
    /// The checkpoint key it came from.
    pub source_key: String,
    /// The data, in burn layout.
    pub data: TensorData,
}

/// Load `tensors` into `module`, all or nothing: any tensor that lands nowhere (reported by its
/// checkpoint key), any parameter left unfilled (by its burn path), or any shape mismatch is an
/// error listing them all.
pub fn apply_tensors<M: Module + ModuleSnapshot>(
    mut module: M,
    tensors: Vec<MappedTensor>,
) -> Result<M, LerobotImportError> {
    let sources: BTreeMap<String, String> = tensors
        .iter()
        .map(|t| (t.path.clone(), t.source_key.clone()))
        .collect();
    let packed = tensors
        .into_iter()
        .map(|t| burn_store::bridge::from_data(t.data, t.path, None))
        .collect();
    let result = module.apply(packed, None, None, true);
    if !result.errors.is_empty() {
        return Err(LerobotImportError::ShapeMismatch(
            result.errors.iter().map(ToString::to_string).collect(),
        ));
    }
    if !result.unused.is_empty() {
        let mut keys: Vec<String> = result
            .unused
            .iter()
            .map(|path| sources.get(path).unwrap_or(path).clone())
            .collect();
        keys.sort();
        keys.dedup();
        return Err(LerobotImportError::UnusedKeys(keys));
    }
    if !result.missing.is_empty() {
        return Err(LerobotImportError::MissingParameters(
            result.missing.into_iter().map(|(path, _)| path).collect(),
        ));
    }
    Ok(module)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_weight_transposes() {
        let raw = RawTensor {
            shape: vec![2, 3],
            values: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        };
        let t = raw.linear_weight("w").unwrap();
        assert_eq!(t.shape().as_slice(), &[3, 2]);
        assert_eq!(
            t.try_to_vec::<f32>().unwrap(),
            vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0]
        );
    }

    #[test]
    fn split_rows_makes_equal_blocks() {
        let raw = RawTensor {
            shape: vec![6],
            values: (0..6).map(|v| v as f32).collect(),
        };
        let parts = raw.split_rows("b", 3).unwrap();
        assert_eq!(parts[1].values, vec![2.0, 3.0]);
        assert!(raw.split_rows("b", 4).is_err());
    }

    #[test]
    fn half_precision_converts_exactly() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24));
        assert_eq!(f16_to_f32(0x7bff), 65504.0);
    }
}
