//! `config.json`: which network, its sizes, the action representation and the normalization
//! statistics, with the checks that the statistics fit the network.

use alloc::borrow::ToOwned;
use alloc::collections::BTreeMap;
use alloc::format;
use alloc::string::String;
use alloc::vec::Vec;

use serde::{Deserialize, Serialize};
use zm_core::action::ActionRepr;

use super::CheckpointError;
use crate::act::ActConfig;
use crate::diffusion::DiffusionConfig;

/// The `format_version` this code writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// The config file inside a checkpoint directory.
pub const CONFIG_FILE: &str = "config.json";
/// The weights file inside a checkpoint directory.
pub const WEIGHTS_FILE: &str = "model.bpk";

/// Which network and its sizes; serialized as `"arch": "act" | "diffusion"` plus `"model"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "arch", content = "model", rename_all = "snake_case")]
pub enum NetworkConfig {
    /// ACT.
    Act(ActConfig),
    /// Diffusion Policy.
    Diffusion(DiffusionConfig),
}

impl NetworkConfig {
    /// `"act"` or `"diffusion"`, as in the file.
    pub fn arch(&self) -> &'static str {
        match self {
            Self::Act(_) => "act",
            Self::Diffusion(_) => "diffusion",
        }
    }

    /// `(state_dim, action_dim, actions per prediction)` the statistics must fit.
    fn io_sizes(&self) -> (usize, usize, usize) {
        match self {
            Self::Act(c) => (c.state_dim, c.action_dim, c.chunk_size),
            Self::Diffusion(c) => (c.state_dim, c.action_dim, c.horizon),
        }
    }
}

/// Per-feature normalization statistics, as the data pipeline computed them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum FeatureStats {
    /// z-score: `(x − mean) / std`.
    MeanStd {
        /// Shape of one feature, e.g. `[6]` or `[chunk, 6]` (ACT's per-step action statistics).
        shape: Vec<usize>,
        /// Means, row-major.
        mean: Vec<f64>,
        /// Standard deviations, row-major, all > 0.
        std: Vec<f64>,
    },
    /// Min-max to `[−1, 1]`: `2 (x − min) / (max − min) − 1`.
    MinMax {
        /// Shape of one feature.
        shape: Vec<usize>,
        /// Minima, row-major.
        min: Vec<f64>,
        /// Maxima, row-major, each > its minimum.
        max: Vec<f64>,
    },
}

impl FeatureStats {
    /// Shape of the feature these statistics describe.
    pub fn shape(&self) -> &[usize] {
        match self {
            Self::MeanStd { shape, .. } | Self::MinMax { shape, .. } => shape,
        }
    }

    /// `(offset, scale)` pairs with `normalized = (x − offset) / scale`.
    fn affine(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        let (a, b, min_max) = match self {
            Self::MeanStd { mean, std, .. } => (mean, std, false),
            Self::MinMax { min, max, .. } => (min, max, true),
        };
        a.iter().zip(b).map(move |(&a, &b)| {
            if min_max {
                ((a + b) / 2.0, (b - a) / 2.0)
            } else {
                (a, b)
            }
        })
    }

    /// Normalize `x` (row-major, `shape` elements; extra elements repeat the statistics
    /// cyclically, so `[6]` statistics apply to every step of a chunk).
    pub fn normalize(&self, x: &[f64]) -> Vec<f64> {
        let pairs: Vec<_> = self.affine().collect();
        x.iter()
            .zip(pairs.iter().cycle())
            .map(|(v, (o, s))| (v - o) / s)
            .collect()
    }

    /// The inverse of [`normalize`](Self::normalize).
    pub fn denormalize(&self, x: &[f64]) -> Vec<f64> {
        let pairs: Vec<_> = self.affine().collect();
        x.iter()
            .zip(pairs.iter().cycle())
            .map(|(v, (o, s))| v * s + o)
            .collect()
    }

    fn validate(&self, name: &str) -> Result<(), CheckpointError> {
        let n: usize = self.shape().iter().product();
        let bad = |why: String| CheckpointError::Stats {
            feature: name.to_owned(),
            why,
        };
        let (a, b, what) = match self {
            Self::MeanStd { mean, std, .. } => (mean, std, "std"),
            Self::MinMax { min, max, .. } => (min, max, "max − min"),
        };
        if n == 0 || a.len() != n || b.len() != n {
            return Err(bad(format!(
                "shape {:?} needs {n} values, got {} and {}",
                self.shape(),
                a.len(),
                b.len()
            )));
        }
        if self
            .affine()
            .any(|(o, s)| !(o.is_finite() && s.is_finite() && s > 0.0))
        {
            return Err(bad(format!("every {what} must be finite and > 0")));
        }
        Ok(())
    }
}

/// Normalization statistics of the network's inputs and outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Normalization {
    /// The state input (`None` when the network takes no state).
    pub state: Option<FeatureStats>,
    /// The action output.
    pub action: Option<FeatureStats>,
}

/// Height and width, in pixels, of the images the network was trained on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageSize {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
}

/// `config.json` of a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// `arch` + `model`.
    #[serde(flatten)]
    pub network: NetworkConfig,
    /// How the actions are encoded.
    pub action_representation: ActionRepr,
    /// Input/output statistics.
    pub normalization: Normalization,
    /// Training image size.
    pub image_size: ImageSize,
    /// Anything else worth keeping (skill, dataset, epoch, git revision, ...).
    #[serde(default)]
    pub metadata: BTreeMap<String, serde_json::Value>,
}

impl CheckpointMeta {
    /// Check the statistics against the model's sizes: state statistics of `state_dim` values
    /// (or none without a state), action statistics of `action_dim` or `steps × action_dim`.
    pub fn validate(&self) -> Result<(), CheckpointError> {
        let (state_dim, action_dim, steps) = self.network.io_sizes();
        let stats_len = |s: &FeatureStats| s.shape().iter().product::<usize>();
        match (&self.normalization.state, state_dim) {
            (None, _) => {}
            (Some(_), 0) => return Err(stats_err("state", "the model takes no state")),
            (Some(s), n) => {
                s.validate("state")?;
                if stats_len(s) != n {
                    return Err(stats_err(
                        "state",
                        &format!("{} values for a state of {n}", stats_len(s)),
                    ));
                }
            }
        }
        if let Some(a) = &self.normalization.action {
            a.validate("action")?;
            let n = stats_len(a);
            if n != action_dim && n != action_dim * steps {
                return Err(stats_err(
                    "action",
                    &format!("{n} values, want {action_dim} or {steps} × {action_dim}"),
                ));
            }
        }
        Ok(())
    }
}

fn stats_err(feature: &str, why: &str) -> CheckpointError {
    CheckpointError::Stats {
        feature: feature.to_owned(),
        why: why.to_owned(),
    }
}

/// Parse and check a `config.json` held in memory; `file` names it in errors. The version is
/// read first, so a newer format gets a version error rather than a field error.
pub fn parse_meta(text: &str, file: &str) -> Result<CheckpointMeta, CheckpointError> {
    let json_err = |source| CheckpointError::Json {
        path: file.to_owned(),
        source,
    };
    let version: VersionOnly = serde_json::from_str(text).map_err(json_err)?;
    if version.format_version != FORMAT_VERSION {
        return Err(CheckpointError::Version {
            found: version.format_version,
        });
    }
    let meta: CheckpointMeta = serde_json::from_str(text).map_err(json_err)?;
    meta.validate()?;
    Ok(meta)
}

#[derive(Deserialize)]
struct VersionOnly {
    format_version: u32,
}
