//! `config.json`: which network, its sizes, the action representation and the normalization
//! statistics, with the checks that the statistics fit the network.

use alloc::borrow::ToOwned;
use alloc::collections::BTreeMap;
use alloc::format;
use alloc::string::{String, ToString};
use alloc::vec;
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
        let bad = |why: String| CheckpointError::Stats {
            feature: name.to_owned(),
            why,
        };
        // A declared shape is never trusted to multiply without overflow.
        let n = shape_len(self.shape())
            .ok_or_else(|| bad(format!("shape {:?} is too large", self.shape())))?;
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
        self.network.validate()?;
        for (field, v) in [
            ("image_size.height", self.image_size.height),
            ("image_size.width", self.image_size.width),
        ] {
            bounded(field, v, MAX_IMAGE_SIDE)?;
        }
        let (state_dim, action_dim, steps) = self.network.io_sizes();
        // Each statistic's own `validate` runs first and refuses a shape that overflows.
        let stats_len = |s: &FeatureStats| shape_len(s.shape()).unwrap_or(usize::MAX);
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
            if n != action_dim && Some(n) != action_dim.checked_mul(steps) {
                return Err(stats_err(
                    "action",
                    &format!("{n} values, want {action_dim} or {steps} × {action_dim}"),
                ));
            }
        }
        Ok(())
    }
}

/// The largest size any one field of a network config may declare (a width, a count, a chunk):
/// far above every real network, far below one that cannot be allocated.
pub const MAX_CONFIG_SIZE: usize = 1 << 16;
/// The largest layer or block count a network config may declare.
pub const MAX_CONFIG_DEPTH: usize = 64;
/// The largest image side, in pixels, a checkpoint may declare.
pub const MAX_IMAGE_SIDE: usize = 1 << 14;

fn bounded(field: &str, value: usize, max: usize) -> Result<(), CheckpointError> {
    if value > max {
        return Err(CheckpointError::Model(format!(
            "`{field}` = {value} is more than {max}"
        )));
    }
    Ok(())
}

/// The number of elements of `shape`, or `None` when it overflows.
fn shape_len(shape: &[usize]) -> Option<usize> {
    shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d))
}

impl NetworkConfig {
    /// Refuse sizes no network can be built with, before one is: every declared size within
    /// [`MAX_CONFIG_SIZE`] (layer counts within [`MAX_CONFIG_DEPTH`]), then the network's own
    /// checks. [`CheckpointMeta::validate`] and the LeRobot importers run it.
    pub fn validate(&self) -> Result<(), CheckpointError> {
        let model = |e: &dyn core::fmt::Display| CheckpointError::Model(e.to_string());
        match self {
            Self::Act(c) => {
                let sizes = [
                    ("model.dim_model", c.dim_model),
                    ("model.n_heads", c.n_heads),
                    ("model.dim_feedforward", c.dim_feedforward),
                    ("model.latent_dim", c.latent_dim),
                    ("model.chunk_size", c.chunk_size),
                    ("model.state_dim", c.state_dim),
                    ("model.action_dim", c.action_dim),
                ];
                let depths = [
                    ("model.n_encoder_layers", c.n_encoder_layers),
                    ("model.n_decoder_layers", c.n_decoder_layers),
                    ("model.n_vae_encoder_layers", c.n_vae_encoder_layers),
                    ("model.n_cameras", c.n_cameras),
                ];
                check_all(&sizes, &depths)?;
                c.validate().map_err(|e| model(&e))
            }
            Self::Diffusion(c) => {
                let [channels, height, width] = c.image_shape;
                let [crop_h, crop_w] = c.crop_shape.unwrap_or([0, 0]);
                let mut sizes = vec![
                    ("model.state_dim", c.state_dim),
                    ("model.action_dim", c.action_dim),
                    ("model.image_shape", channels.max(height).max(width)),
                    ("model.crop_shape", crop_h.max(crop_w)),
                    ("model.n_obs_steps", c.n_obs_steps),
                    ("model.horizon", c.horizon),
                    ("model.n_action_steps", c.n_action_steps),
                    (
                        "model.spatial_softmax_num_keypoints",
                        c.spatial_softmax_num_keypoints,
                    ),
                    ("model.kernel_size", c.kernel_size),
                    ("model.n_groups", c.n_groups),
                    ("model.diffusion_step_embed_dim", c.diffusion_step_embed_dim),
                    ("model.num_train_timesteps", c.num_train_timesteps),
                    (
                        "model.num_inference_steps",
                        c.num_inference_steps.unwrap_or(0),
                    ),
                ];
                sizes.extend(c.down_dims.iter().map(|&d| ("model.down_dims", d)));
                let depths = [
                    ("model.down_dims", c.down_dims.len()),
                    ("model.num_cameras", c.num_cameras),
                ];
                check_all(&sizes, &depths)?;
                c.validate().map_err(|e| model(&e))
            }
        }
    }
}

fn check_all(sizes: &[(&str, usize)], depths: &[(&str, usize)]) -> Result<(), CheckpointError> {
    for &(field, v) in sizes {
        bounded(field, v, MAX_CONFIG_SIZE)?;
    }
    for &(field, v) in depths {
        bounded(field, v, MAX_CONFIG_DEPTH)?;
    }
    Ok(())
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
        }
        .in_file(file));
    }
    let meta: CheckpointMeta = serde_json::from_str(text).map_err(json_err)?;
    meta.validate().map_err(|e| e.in_file(file))?;
    Ok(meta)
}

#[derive(Deserialize)]
struct VersionOnly {
    format_version: u32,
}
