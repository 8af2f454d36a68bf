//! The training configuration: every knob of a run, with the paper's settings as the default
//! (`TrainConfig::paper`) and a small preset for the embedded synthetic default
//! (`TrainConfig::small`). A user's TOML file is merged over the preset key by key, then the
//! command-line flags over that; the resolved result is written into the run's output folder.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use zm_core::action::ActionRepr;
use zm_model::act::ActConfig;
use zm_model::diffusion::{DiffusionConfig, EmaConfig};

pub use zm_model::Arch;

/// How the learning rate moves over the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// Linear warm-up, then constant (ACT's official setting is constant with no warm-up).
    Constant,
    /// Linear warm-up, then cosine decay to zero at the last step (Diffusion Policy's).
    Cosine,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimConfig {
    /// AdamW learning rate.
    pub lr: f64,
    /// Learning rate of the ResNet backbone(s) (`None` = `lr`; `0` freezes them: no gradients
    /// flow into the trunk, which makes a step much cheaper).
    pub backbone_lr: Option<f64>,
    pub weight_decay: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Clip the global gradient norm (over all parameters, as torch's `clip_grad_norm_`).
    pub grad_clip_norm: Option<f64>,
    pub schedule: Schedule,
    pub warmup_steps: u64,
}

impl OptimConfig {
    /// ACT (official code): AdamW lr 6e-5, weight decay 1e-4, constant; backbone 1e-5 as ACT's
    /// `lr_backbone`; grad-norm clip 10 as LeRobot.
    pub fn act() -> Self {
        Self {
            lr: 6e-5,
            backbone_lr: Some(1e-5),
            weight_decay: 1e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            grad_clip_norm: Some(10.0),
            schedule: Schedule::Constant,
            warmup_steps: 0,
        }
    }

    /// Diffusion Policy: AdamW lr 1e-4, betas (0.95, 0.999), weight decay 1e-6, cosine with
    /// 500 warm-up steps, grad-norm clip 10 (LeRobot's `diffusion` preset).
    pub fn diffusion() -> Self {
        Self {
            lr: 1e-4,
            backbone_lr: None,
            weight_decay: 1e-6,
            beta1: 0.95,
            beta2: 0.999,
            eps: 1e-8,
            grad_clip_norm: Some(10.0),
            schedule: Schedule::Cosine,
            warmup_steps: 500,
        }
    }
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self::act()
    }
}

/// Training-time image augmentation (never applied to validation batches).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugmentConfig {
    pub enabled: bool,
    /// Brightness factor drawn from `[1 − b, 1 + b]`.
    pub brightness: f32,
    /// Contrast factor drawn from `[1 − c, 1 + c]`.
    pub contrast: f32,
    /// Saturation factor drawn from `[1 − s, 1 + s]`.
    pub saturation: f32,
    /// Hue rotation drawn from `[−h, h]` turns (0.5 = 180°).
    pub hue: f32,
    /// Random shift of up to this fraction of the width / height, edges replicated (the
    /// "random crop" of DP / ACT pipelines, without changing the image size).
    pub max_shift: f32,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            brightness: 0.2,
            contrast: 0.2,
            saturation: 0.2,
            hue: 0.02,
            max_shift: 0.04,
        }
    }
}

/// Which validation number picks the `best` checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BestMetric {
    /// The policy's L1 in the original action space (what deployment sees).
    ValL1,
    /// The training objective on validation clips.
    ValLoss,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValidationConfig {
    /// Fraction of the clips held out (at least `min_clips`, and at least one clip stays for
    /// training).
    pub fraction: f64,
    pub min_clips: usize,
    /// Validation samples the loss and the policy's L1 are measured on each epoch (a fixed,
    /// seeded subset when the validation clips hold more).
    pub max_samples: usize,
    pub best_metric: BestMetric,
}

impl Default for ValidationConfig {
    fn default() -> Self {
        Self {
            fraction: 0.1,
            min_clips: 1,
            max_samples: 512,
            best_metric: BestMetric::ValL1,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CheckpointConfig {
    /// Keep a checkpoint every this many epochs (`epoch-NNNN`); 0 = none.
    pub every_epochs: usize,
    /// Also refresh `last` mid-epoch when this many seconds passed since the last save, so a
    /// killed run loses at most this much work; 0 = only at epoch ends.
    pub save_every_secs: f64,
}

impl Default for CheckpointConfig {
    fn default() -> Self {
        Self {
            every_epochs: 50,
            save_every_secs: 300.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoaderConfig {
    /// Batches decoded ahead of the one being trained on.
    pub prefetch: usize,
    /// Decoded frames kept in memory (MiB), so small datasets decode each JPEG once.
    pub cache_mb: usize,
}

impl Default for LoaderConfig {
    fn default() -> Self {
        Self {
            prefetch: 2,
            cache_mb: 1024,
        }
    }
}

/// Everything a run needs besides the data and the device.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub arch: Arch,
    pub seed: u64,
    pub epochs: usize,
    pub batch_size: usize,
    /// Stop after this many optimizer steps in total (smoke tests, benchmarks); `None` = all
    /// epochs.
    pub max_steps: Option<u64>,
    /// `[width, height]` the network sees; `None` = the dataset's own frame size.
    pub image_size: Option<[u32; 2]>,
    /// The action representation the dataset must have been curated with.
    pub action_repr: ActionRepr,
    pub optim: OptimConfig,
    pub augment: AugmentConfig,
    pub validation: ValidationConfig,
    pub checkpoint: CheckpointConfig,
    pub loader: LoaderConfig,
    /// ACT network sizes (used with `arch = "act"`).
    pub act: ActConfig,
    /// Diffusion Policy network (used with `arch = "diffusion"`; `image_shape` follows
    /// `image_size`).
    pub diffusion: DiffusionConfig,
    /// EMA of the Diffusion Policy weights (validation and checkpoints use the average).
    pub ema: EmaConfig,
    /// ResNet-18 ImageNet weights for the trunk(s) (`.pth` or safetensors); `None`: random init.
    pub backbone_weights: Option<PathBuf>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self::paper(Arch::Act)
    }
}

impl TrainConfig {
    /// The paper's settings for real data: full-size networks at the dataset's frame size,
    /// 1000 epochs, batch 8 (ACT) / 64 (DP, as LeRobot).
    pub fn paper(arch: Arch) -> Self {
        let (optim, batch_size) = match arch {
            Arch::Act => (OptimConfig::act(), 8),
            Arch::Diffusion => (OptimConfig::diffusion(), 64),
        };
        Self {
            arch,
            seed: 0,
            epochs: 1000,
            batch_size,
            max_steps: None,
            image_size: None,
            action_repr: ActionRepr::RelTRelO,
            optim,
            augment: AugmentConfig::default(),
            validation: ValidationConfig::default(),
            checkpoint: CheckpointConfig::default(),
            loader: LoaderConfig::default(),
            act: ActConfig::default(),
            diffusion: DiffusionConfig::default(),
            ema: EmaConfig::default(),
            backbone_weights: None,
        }
    }

    /// The embedded default's preset: 128×72 images, small networks with the ResNet trunk frozen
    /// (training it does not fit minutes on 2 cores) at `backbone_weights` or its random init,
    /// 8 epochs: a 2-core CPU trains it in well under 15 minutes. Learning rates suit the widths.
    pub fn small(arch: Arch) -> Self {
        let base = Self::paper(arch);
        let act = ActConfig {
            dim_model: 128,
            n_heads: 4,
            dim_feedforward: 256,
            n_encoder_layers: 2,
            n_vae_encoder_layers: 2,
            latent_dim: 16,
            ..ActConfig::default()
        };
        let diffusion = DiffusionConfig {
            down_dims: vec![64, 128, 256],
            diffusion_step_embed_dim: 64,
            spatial_softmax_num_keypoints: 16,
            ..DiffusionConfig::default()
        };
        let optim = match arch {
            Arch::Act => OptimConfig {
                lr: 3e-4,
                backbone_lr: Some(0.0),
                schedule: Schedule::Cosine,
                warmup_steps: 50,
                ..OptimConfig::act()
            },
            Arch::Diffusion => OptimConfig {
                lr: 1e-3,
                backbone_lr: Some(0.0),
                warmup_steps: 50,
                ..OptimConfig::diffusion()
            },
        };
        Self {
            epochs: 8,
            batch_size: 16,
            image_size: Some([128, 72]),
            optim,
            validation: ValidationConfig {
                fraction: 0.2,
                min_clips: 2,
                max_samples: 160,
                ..ValidationConfig::default()
            },
            checkpoint: CheckpointConfig {
                every_epochs: 10,
                save_every_secs: 120.0,
            },
            act,
            diffusion,
            ..base
        }
    }

    /// The preset with `file` (TOML, or JSON by extension) merged over it, key by key.
    pub fn with_file(self, file: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(file).map_err(|e| ConfigError::Read {
            path: file.display().to_string(),
            message: e.to_string(),
        })?;
        let overlay: serde_json::Value = if file.extension().is_some_and(|e| e == "json") {
            serde_json::from_str(&text).map_err(|e| ConfigError::Parse {
                path: file.display().to_string(),
                message: e.to_string(),
            })?
        } else {
            let value: toml::Value = toml::from_str(&text).map_err(|e| ConfigError::Parse {
                path: file.display().to_string(),
                message: e.to_string(),
            })?;
            // JSON has no NaN or infinity: converted, they would turn into `null`, which an
            // optional key reads as "unset". Refuse them here, by name.
            if let Some(field) = non_finite_float(&value, "") {
                return Err(ConfigError::Parse {
                    path: file.display().to_string(),
                    message: format!("field '{field}': must be a finite number"),
                });
            }
            serde_json::to_value(value).map_err(|e| ConfigError::Parse {
                path: file.display().to_string(),
                message: e.to_string(),
            })?
        };
        let base = serde_json::to_value(&self).map_err(|e| ConfigError::Invalid(e.to_string()))?;
        let mut merged = base.clone();
        merge(&mut merged, overlay.clone());
        serde_json::from_value(merged).map_err(|e| {
            // serde_json's message names no key: find the first key that fails on its own.
            let field = leaves(&overlay, "").into_iter().find(|(_, one)| {
                let mut alone = base.clone();
                merge(&mut alone, one.clone());
                serde_json::from_value::<TrainConfig>(alone).is_err()
            });
            let message = match field {
                Some((key, _)) => format!("field '{key}': {e}"),
                None => e.to_string(),
            };
            ConfigError::Parse {
                path: file.display().to_string(),
                message,
            }
        })
    }

    /// Checks what no network config checks: sizes of the run itself.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: &str| Err(ConfigError::Invalid(m.to_string()));
        if self.epochs == 0 {
            return bad("epochs must be at least 1");
        }
        if self.batch_size == 0 {
            return bad("batch_size must be at least 1");
        }
        if let Some([w, h]) = self.image_size
            && (w < 32 || h < 32)
        {
            return bad("image_size: each side must be at least 32 pixels");
        }
        // Sizes that decide allocations are bounded here, so an absurd value is refused by name
        // rather than as an allocation failure when the network or the first batch is built.
        if let Some([w, h]) = self.image_size
            && (w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE)
        {
            return Err(ConfigError::Invalid(format!(
                "image_size: each side must be at most {MAX_IMAGE_SIDE} pixels"
            )));
        }
        if self.batch_size > MAX_BATCH {
            return Err(ConfigError::Invalid(format!(
                "batch_size must be at most {MAX_BATCH}"
            )));
        }
        let c = &self.checkpoint;
        if !(c.save_every_secs.is_finite() && c.save_every_secs >= 0.0) {
            return bad("checkpoint.save_every_secs must be finite and >= 0");
        }
        let a = &self.augment;
        if [a.brightness, a.contrast, a.saturation, a.hue, a.max_shift]
            .iter()
            .any(|v| !(0.0..=1.0).contains(v))
        {
            return bad("augment: brightness, contrast, saturation, hue, max_shift in [0, 1]");
        }
        let o = &self.optim;
        let lrs = [Some(o.lr), o.backbone_lr];
        if lrs
            .iter()
            .flatten()
            .any(|lr| !(lr.is_finite() && *lr >= 0.0))
        {
            return bad("optim: learning rates must be finite and >= 0");
        }
        if !(0.0..1.0).contains(&o.beta1)
            || !(0.0..1.0).contains(&o.beta2)
            || o.eps <= 0.0
            || o.weight_decay < 0.0
        {
            return bad("optim: betas in [0, 1), eps > 0, weight_decay >= 0");
        }
        if o.grad_clip_norm.is_some_and(|c| c.is_nan() || c <= 0.0) {
            return bad("optim.grad_clip_norm must be > 0 (or left out)");
        }
        let v = &self.validation;
        if !(0.0..1.0).contains(&v.fraction) || v.max_samples == 0 {
            return bad("validation: fraction in [0, 1), max_samples >= 1");
        }
        if self.loader.prefetch == 0 {
            return bad("loader.prefetch must be at least 1");
        }
        match self.arch {
            Arch::Act => {
                let act = &self.act;
                let sizes = [
                    ("act.dim_model", act.dim_model),
                    ("act.dim_feedforward", act.dim_feedforward),
                    ("act.latent_dim", act.latent_dim),
                    ("act.chunk_size", act.chunk_size),
                    ("act.n_heads", act.n_heads),
                    ("act.n_encoder_layers", act.n_encoder_layers),
                    ("act.n_decoder_layers", act.n_decoder_layers),
                    ("act.n_vae_encoder_layers", act.n_vae_encoder_layers),
                    ("act.state_dim", act.state_dim),
                    ("act.action_dim", act.action_dim),
                    ("act.n_cameras", act.n_cameras),
                ];
                if let Some((name, _)) = sizes.iter().find(|(_, v)| *v > MAX_NETWORK_SIZE) {
                    return Err(ConfigError::Invalid(format!(
                        "{name} must be at most {MAX_NETWORK_SIZE}"
                    )));
                }
                if !(act.kl_weight.is_finite() && act.kl_weight >= 0.0) {
                    return bad("act.kl_weight must be finite and >= 0");
                }
                act.validate()
                    .map_err(|e| ConfigError::Invalid(e.to_string()))
            }
            Arch::Diffusion => {
                let d = &self.diffusion;
                let widest = d.down_dims.iter().copied().max().unwrap_or(0);
                let sizes = [
                    ("diffusion.down_dims", widest),
                    ("diffusion.down_dims (levels)", d.down_dims.len()),
                    (
                        "diffusion.diffusion_step_embed_dim",
                        d.diffusion_step_embed_dim,
                    ),
                    (
                        "diffusion.spatial_softmax_num_keypoints",
                        d.spatial_softmax_num_keypoints,
                    ),
                    ("diffusion.horizon", d.horizon),
                    ("diffusion.n_obs_steps", d.n_obs_steps),
                    ("diffusion.kernel_size", d.kernel_size),
                    ("diffusion.num_train_timesteps", d.num_train_timesteps),
                    ("diffusion.state_dim", d.state_dim),
                    ("diffusion.action_dim", d.action_dim),
                    ("diffusion.num_cameras", d.num_cameras),
                ];
                if let Some((name, _)) = sizes.iter().find(|(_, v)| *v > MAX_NETWORK_SIZE) {
                    return Err(ConfigError::Invalid(format!(
                        "{name} must be at most {MAX_NETWORK_SIZE}"
                    )));
                }
                d.validate()
                    .map_err(|e| ConfigError::Invalid(format!("diffusion: {e}")))
            }
        }
    }
}

/// The widest image side a config may ask for.
pub const MAX_IMAGE_SIDE: u32 = 8192;
/// The largest batch a config may ask for.
pub const MAX_BATCH: usize = 1 << 16;
/// The largest width, depth or count of a network a config may ask for: far above any
/// trained policy, low enough that no product of two of them overflows or fits no memory.
pub const MAX_NETWORK_SIZE: usize = 1 << 16;

/// The dotted key of the first NaN or infinite float in `value`, if any.
fn non_finite_float(value: &toml::Value, prefix: &str) -> Option<String> {
    match value {
        toml::Value::Float(f) if !f.is_finite() => Some(prefix.to_string()),
        toml::Value::Table(t) => t
            .iter()
            .find_map(|(k, v)| non_finite_float(v, &join_key(prefix, k))),
        toml::Value::Array(items) => items
            .iter()
            .enumerate()
            .find_map(|(i, v)| non_finite_float(v, &format!("{prefix}[{i}]"))),
        _ => None,
    }
}

/// Each leaf of `value` (a non-table value) with its dotted key, as a one-key overlay.
fn leaves(value: &serde_json::Value, prefix: &str) -> Vec<(String, serde_json::Value)> {
    match value {
        serde_json::Value::Object(map) => map
            .iter()
            .flat_map(|(k, v)| {
                leaves(v, &join_key(prefix, k))
                    .into_iter()
                    .map(move |(key, inner)| {
                        let mut one = serde_json::Map::new();
                        one.insert(k.clone(), inner);
                        (key, serde_json::Value::Object(one))
                    })
            })
            .collect(),
        leaf => vec![(prefix.to_string(), leaf.clone())],
    }
}

fn join_key(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

/// Recursively overlays `overlay` on `base`: tables merge, everything else replaces.
fn merge(base: &mut serde_json::Value, overlay: serde_json::Value) {
    match (base, overlay) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (key, value) in o {
                match b.get_mut(&key) {
                    Some(slot) => merge(slot, value),
                    None => {
                        b.insert(key, value);
                    }
                }
            }
        }
        (slot, value) => *slot = value,
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {message}")]
    Read { path: String, message: String },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("invalid training config: {0}")]
    Invalid(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate() {
        for arch in [Arch::Act, Arch::Diffusion] {
            TrainConfig::paper(arch).validate().unwrap();
            TrainConfig::small(arch).validate().unwrap();
        }
    }

    #[test]
    fn a_file_overrides_single_keys_and_rejects_unknown_ones() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        std::fs::write(
            &path,
            "epochs = 3\n[act]\ndim_model = 64\n[optim]\nlr = 0.001\n",
        )
        .unwrap();
        let c = TrainConfig::small(Arch::Act).with_file(&path).unwrap();
        assert_eq!(c.epochs, 3);
        assert_eq!(c.act.dim_model, 64);
        assert_eq!(c.act.n_heads, 4, "untouched keys keep the preset");
        assert_eq!(c.optim.lr, 0.001);
        assert_eq!(c.image_size, Some([128, 72]));
        std::fs::write(&path, "epoch = 3\n").unwrap();
        let err = TrainConfig::small(Arch::Act)
            .with_file(&path)
            .unwrap_err()
            .to_string();
        assert!(err.contains("epoch"), "{err}");
    }

    #[test]
    fn the_resolved_config_round_trips_through_json() {
        let c = TrainConfig::small(Arch::Diffusion);
        let back: TrainConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }
}
