//! Normalization statistics of a LeRobot 0.4 checkpoint. They live outside the network, in the
//! normalizer step of the preprocessor pipeline:
//! `policy_preprocessor_step_<i>_normalizer_processor.safetensors`, keys `<feature>.mean`,
//! `.std`, `.min`, `.max`; `config.json`'s `normalization_mapping` says which mode each feature
//! type (`VISUAL`, `STATE`, `ACTION`) uses.
//!
//! Where LeRobot silently skips a feature whose statistics are missing, this reader refuses:
//! a policy run on unnormalized inputs gives a garbage chunk, not an error.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use zm_model::checkpoint::{FeatureStats, Normalization};
use zm_model::lerobot::{RawTensor, read_safetensors};

use crate::error::InferError;
use crate::preprocess::ImageNormalization;

/// LeRobot's guard against a zero scale (`eps` of its normalizer).
const EPS: f64 = 1e-8;

/// What a LeRobot checkpoint's normalizer file says.
#[derive(Debug, Clone, PartialEq)]
pub struct LerobotStats {
    /// State and action statistics (`None`: identity, LeRobot's `IDENTITY` mode).
    pub normalization: Normalization,
    /// One entry per camera, in the order given.
    pub images: Vec<ImageNormalization>,
    /// The file they came from.
    pub file: PathBuf,
}

#[derive(Deserialize)]
struct MappingProbe {
    #[serde(default)]
    normalization_mapping: BTreeMap<String, String>,
}

/// The normalizer file of `dir`, if there is exactly one.
pub fn find_normalizer_file(dir: &Path) -> Result<Option<PathBuf>, InferError> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(InferError::io(dir))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy())
                .unwrap_or_default();
            name.starts_with("policy_preprocessor")
                && name.contains("normalizer")
                && name.ends_with(".safetensors")
        })
        .collect();
    found.sort();
    match found.len() {
        0 => Ok(None),
        1 => Ok(found.pop()),
        _ => Err(InferError::MissingStats {
            dir: dir.to_owned(),
            why: format!("several preprocessor normalizer files: {found:?}"),
        }),
    }
}

/// Read the statistics of `dir` for a state of `state_dim` (0: none), actions of `action_dim`
/// and the cameras `camera_keys`. `Ok(None)` when the directory has no normalizer file.
pub fn read_lerobot_stats(
    dir: &Path,
    camera_keys: &[String],
    state_dim: usize,
    action_dim: usize,
) -> Result<Option<LerobotStats>, InferError> {
    let Some(file) = find_normalizer_file(dir)? else {
        return Ok(None);
    };
    let config = dir.join("config.json");
    let text = std::fs::read_to_string(&config).map_err(InferError::io(&config))?;
    let mapping: MappingProbe =
        serde_json::from_str(&text).map_err(|e| InferError::MissingStats {
            dir: dir.to_owned(),
            why: format!("config.json normalization_mapping: {e}"),
        })?;
    let tensors = read_safetensors(&file)?;
    let reader = Reader {
        dir,
        tensors: &tensors,
        mapping: &mapping.normalization_mapping,
    };
    let state = if state_dim == 0 {
        None
    } else {
        reader.feature("observation.state", "STATE", state_dim)?
    };
    let action = reader.feature("action", "ACTION", action_dim)?;
    let images = camera_keys
        .iter()
        .map(|key| reader.image(key))
        .collect::<Result<_, _>>()?;
    Ok(Some(LerobotStats {
        normalization: Normalization { state, action },
        images,
        file,
    }))
}

struct Reader<'a> {
    dir: &'a Path,
    tensors: &'a BTreeMap<String, RawTensor>,
    mapping: &'a BTreeMap<String, String>,
}

impl Reader<'_> {
    fn mode(&self, kind: &str) -> &str {
        self.mapping
            .get(kind)
            .map(String::as_str)
            .unwrap_or("IDENTITY")
    }

    fn missing(&self, why: String) -> InferError {
        InferError::MissingStats {
            dir: self.dir.to_owned(),
            why,
        }
    }

    fn values(&self, key: &str, stat: &str, n: usize) -> Result<Vec<f64>, InferError> {
        let name = format!("{key}.{stat}");
        let raw = self
            .tensors
            .get(&name)
            .ok_or_else(|| self.missing(format!("normalizer file has no `{name}`")))?;
        if raw.values.len() != n || raw.values.iter().any(|v| !v.is_finite()) {
            return Err(self.missing(format!(
                "`{name}` has shape {:?}, expected {n} finite values",
                raw.shape
            )));
        }
        Ok(raw.values.iter().map(|&v| f64::from(v)).collect())
    }

    fn feature(&self, key: &str, kind: &str, n: usize) -> Result<Option<FeatureStats>, InferError> {
        let shape = vec![n];
        match self.mode(kind) {
            "IDENTITY" => Ok(None),
            "MEAN_STD" => Ok(Some(FeatureStats::MeanStd {
                shape,
                mean: self.values(key, "mean", n)?,
                std: self
                    .values(key, "std", n)?
                    .into_iter()
                    .map(|s| s + EPS)
                    .collect(),
            })),
            "MIN_MAX" => {
                let min = self.values(key, "min", n)?;
                let max = self
                    .values(key, "max", n)?
                    .into_iter()
                    .zip(&min)
                    .map(|(hi, &lo)| if hi - lo == 0.0 { lo + EPS } else { hi })
                    .collect();
                Ok(Some(FeatureStats::MinMax { shape, min, max }))
            }
            other => Err(self.missing(format!(
                "{kind} normalization mode `{other}` is not supported"
            ))),
        }
    }

    fn image(&self, key: &str) -> Result<ImageNormalization, InferError> {
        match self.mode("VISUAL") {
            "IDENTITY" => Ok(ImageNormalization::Unit),
            "MEAN_STD" => {
                let mean = self.values(key, "mean", 3)?;
                let std = self.values(key, "std", 3)?;
                let three = |v: &[f64], add: f64| std::array::from_fn(|c| (v[c] + add) as f32);
                Ok(ImageNormalization::MeanStd {
                    mean: three(&mean, 0.0),
                    std: three(&std, EPS),
                })
            }
            other => Err(self.missing(format!(
                "VISUAL normalization mode `{other}` is not supported"
            ))),
        }
    }
}
