//! The project's own checkpoint directory:
//!
//! ```text
//! <dir>/config.json   CheckpointMeta: format_version, arch + model config, action
//!                     representation, normalization statistics, image size, metadata
//! <dir>/model.bpk     the weights, burnpack (burn's ModuleRecord format)
//! ```
//!
//! Saving writes both files into a fresh temporary directory next to the target and renames it
//! into place, so a reader never sees half a checkpoint. Loading is all or nothing: version,
//! arch, representation, the statistics' lengths and every weight's presence and shape are
//! checked, and any mismatch (or a truncated file) is a [`CheckpointError`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use zm_core::action::ActionRepr;
use zm_core::atomic;

use crate::act::{Act, ActConfig};
use crate::diffusion::{DiffusionConfig, DiffusionPolicy};

/// The `format_version` this code writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// The config file inside a checkpoint directory.
pub const CONFIG_FILE: &str = "config.json";
/// The weights file inside a checkpoint directory.
pub const WEIGHTS_FILE: &str = "model.bpk";

/// Which network and its sizes; serialized as `"arch": "act" | "diffusion"` plus `"model"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "arch", content = "model", rename_all = "snake_case")]
pub enum PolicyConfig {
    /// ACT.
    Act(ActConfig),
    /// Diffusion Policy.
    Diffusion(DiffusionConfig),
}

impl PolicyConfig {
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
    pub policy: PolicyConfig,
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
        let (state_dim, action_dim, steps) = self.policy.io_sizes();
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

/// What can go wrong saving or loading a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A file system operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// `config.json` did not parse (includes an unknown `arch` or representation).
    #[error("{path}: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// Written by a different format version.
    #[error("checkpoint format_version {found}, this build reads {FORMAT_VERSION}")]
    Version {
        /// The file's version.
        found: u32,
    },
    /// A different network than asked for.
    #[error("checkpoint holds a `{found}` policy, expected `{expected}`")]
    WrongArch {
        /// Asked for.
        expected: &'static str,
        /// In the file.
        found: &'static str,
    },
    /// A different action representation than asked for.
    #[error("checkpoint actions are {found:?}, expected {expected:?}")]
    WrongRepresentation {
        /// Asked for.
        expected: ActionRepr,
        /// In the file.
        found: ActionRepr,
    },
    /// Normalization statistics that do not fit the model.
    #[error("normalization statistics of `{feature}`: {why}")]
    Stats {
        /// `state` or `action`.
        feature: String,
        /// What is wrong.
        why: String,
    },
    /// The model config cannot build a network.
    #[error("model config: {0}")]
    Model(String),
    /// `model.bpk` is unreadable or truncated, or its tensors do not match the model
    /// (missing, unused, or wrongly shaped).
    #[error("{path}: {message}")]
    Weights {
        /// The weights file.
        path: PathBuf,
        /// burn's message, naming the tensors.
        message: String,
    },
}

/// A loaded network (boxed: the module structs are large).
#[derive(Debug)]
pub enum Policy {
    /// ACT.
    Act(Box<Act>),
    /// Diffusion Policy.
    Diffusion(Box<DiffusionPolicy>),
}

/// A loaded checkpoint: its config and its network.
#[derive(Debug)]
pub struct Checkpoint {
    /// `config.json`.
    pub meta: CheckpointMeta,
    /// The network with the stored weights.
    pub policy: Policy,
}

impl Checkpoint {
    /// The ACT network, or [`CheckpointError::WrongArch`].
    pub fn into_act(self) -> Result<(Act, CheckpointMeta), CheckpointError> {
        match self.policy {
            Policy::Act(model) => Ok((*model, self.meta)),
            Policy::Diffusion(_) => Err(CheckpointError::WrongArch {
                expected: "act",
                found: "diffusion",
            }),
        }
    }

    /// The Diffusion Policy network, or [`CheckpointError::WrongArch`].
    pub fn into_diffusion(self) -> Result<(DiffusionPolicy, CheckpointMeta), CheckpointError> {
        match self.policy {
            Policy::Diffusion(model) => Ok((*model, self.meta)),
            Policy::Act(_) => Err(CheckpointError::WrongArch {
                expected: "diffusion",
                found: "act",
            }),
        }
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Save `policy` with `meta` into `dir`, replacing an existing checkpoint there. The statistics
/// are validated and the arch must agree; [`save_act`] / [`save_diffusion`] also check that
/// `meta.policy` is the network's own config.
pub fn save(dir: &Path, meta: &CheckpointMeta, policy: &Policy) -> Result<(), CheckpointError> {
    meta.validate()?;
    let found = match policy {
        Policy::Act(_) => "act",
        Policy::Diffusion(_) => "diffusion",
    };
    if found != meta.policy.arch() {
        return Err(CheckpointError::WrongArch {
            expected: meta.policy.arch(),
            found,
        });
    }
    let tmp = atomic::sibling(dir, "tmp");
    std::fs::create_dir_all(&tmp).map_err(io_err(&tmp))?;
    let written = write_files(&tmp, meta, policy)
        .and_then(|()| atomic::replace_dir(&tmp, dir).map_err(io_err(dir)));
    if written.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    written
}

/// Save an ACT network (see [`save`]).
pub fn save_act(dir: &Path, meta: &CheckpointMeta, model: &Act) -> Result<(), CheckpointError> {
    if meta.policy != PolicyConfig::Act(model.config().clone()) {
        return Err(CheckpointError::Model(
            "meta.policy is not this ACT network's config".into(),
        ));
    }
    save(dir, meta, &Policy::Act(Box::new(model.clone())))
}

/// Save a Diffusion Policy network (see [`save`]).
pub fn save_diffusion(
    dir: &Path,
    meta: &CheckpointMeta,
    model: &DiffusionPolicy,
) -> Result<(), CheckpointError> {
    if meta.policy != PolicyConfig::Diffusion(model.config().clone()) {
        return Err(CheckpointError::Model(
            "meta.policy is not this Diffusion Policy network's config".into(),
        ));
    }
    save(dir, meta, &Policy::Diffusion(Box::new(model.clone())))
}

fn write_files(tmp: &Path, meta: &CheckpointMeta, policy: &Policy) -> Result<(), CheckpointError> {
    let config_path = tmp.join(CONFIG_FILE);
    let json = serde_json::to_string_pretty(meta).map_err(|source| CheckpointError::Json {
        path: config_path.clone(),
        source,
    })?;
    std::fs::write(&config_path, json).map_err(io_err(&config_path))?;
    let weights = tmp.join(WEIGHTS_FILE);
    let record = match policy {
        Policy::Act(m) => m.clone().into_record(),
        Policy::Diffusion(m) => m.clone().into_record(),
    };
    record.save(&weights).map_err(|e| CheckpointError::Weights {
        path: weights.clone(),
        message: e.to_string(),
    })
}

/// Read and check `<dir>/config.json` only.
pub fn read_meta(dir: &Path) -> Result<CheckpointMeta, CheckpointError> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    let version: VersionOnly =
        serde_json::from_str(&text).map_err(|source| CheckpointError::Json {
            path: path.clone(),
            source,
        })?;
    if version.format_version != FORMAT_VERSION {
        return Err(CheckpointError::Version {
            found: version.format_version,
        });
    }
    let meta: CheckpointMeta =
        serde_json::from_str(&text).map_err(|source| CheckpointError::Json { path, source })?;
    meta.validate()?;
    Ok(meta)
}

/// Parsed first so a newer format gets a version error rather than a field error.
#[derive(Deserialize)]
struct VersionOnly {
    format_version: u32,
}

/// Load a checkpoint onto `device`.
pub fn load(dir: &Path, device: &Device) -> Result<Checkpoint, CheckpointError> {
    let meta = read_meta(dir)?;
    let weights = dir.join(WEIGHTS_FILE);
    let weights_err = |e: burn::store::RecordError| CheckpointError::Weights {
        path: weights.clone(),
        message: e.to_string(),
    };
    let record = ModuleRecord::load(&weights).map_err(weights_err)?;
    let policy = match &meta.policy {
        PolicyConfig::Act(config) => {
            let model =
                Act::new(config, device).map_err(|e| CheckpointError::Model(e.to_string()))?;
            Policy::Act(Box::new(
                model.try_load_record(record).map_err(weights_err)?,
            ))
        }
        PolicyConfig::Diffusion(config) => {
            let model = DiffusionPolicy::new(config.clone(), device)
                .map_err(|e| CheckpointError::Model(e.to_string()))?;
            Policy::Diffusion(Box::new(
                model.try_load_record(record).map_err(weights_err)?,
            ))
        }
    };
    Ok(Checkpoint { meta, policy })
}

/// Load an ACT checkpoint, refusing another arch or (when given) another representation.
pub fn load_act(
    dir: &Path,
    device: &Device,
    representation: Option<ActionRepr>,
) -> Result<(Act, CheckpointMeta), CheckpointError> {
    let meta = read_meta(dir)?;
    if let PolicyConfig::Diffusion(_) = meta.policy {
        return Err(CheckpointError::WrongArch {
            expected: "act",
            found: "diffusion",
        });
    }
    if let Some(expected) = representation.filter(|r| *r != meta.action_representation) {
        return Err(CheckpointError::WrongRepresentation {
            expected,
            found: meta.action_representation,
        });
    }
    load(dir, device)?.into_act()
}
