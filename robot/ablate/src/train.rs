//! Training the table's policies with `zm-train`'s library, one after another (each uses every
//! core), cached: a finished policy is reused, a killed one resumes from its last checkpoint.

use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};
use zm_train::config::TrainConfig;
use zm_train::device::DeviceChoice;
use zm_train::{RunOptions, run};

use super::AblateError;
use super::cells::TrainCell;
use super::data::VideoSpec;

/// How long each policy trains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainBudget {
    pub epochs: usize,
    /// A cap on optimizer steps (the quick version).
    pub max_steps: Option<u64>,
}

impl TrainBudget {
    /// The default table: 2 epochs of the small preset, where its validation L1 is best (the
    /// embedded default's 8-epoch runs on 40-clip sets peak at epoch 2, slide and hinge alike).
    pub fn default_table() -> Self {
        Self {
            epochs: 2,
            max_steps: None,
        }
    }

    /// `--quick`: a few steps, enough to produce loadable checkpoints.
    pub fn quick() -> Self {
        Self {
            epochs: 1,
            max_steps: Some(2),
        }
    }
}

/// A trained policy of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainedCell {
    pub skill: String,
    pub cell: TrainCell,
    pub checkpoint: PathBuf,
    /// Held-out L1 of the final policy, and of zero motion.
    pub val_l1: Option<f64>,
    pub baseline_l1: Option<f64>,
    pub train_s: Option<f64>,
    /// The `zm-train` command that trains it by hand.
    pub command: String,
}

/// The config a cell trains with: the small preset on the cell's representation.
pub fn cell_config(
    spec: &VideoSpec,
    cell: &TrainCell,
    budget: &TrainBudget,
    seed: u64,
) -> TrainConfig {
    let base = TrainConfig::small(cell.arch);
    let (w, h) = spec.image_size;
    TrainConfig {
        seed,
        epochs: budget.epochs,
        max_steps: budget.max_steps,
        image_size: Some([w, h]),
        action_repr: cell.data.repr,
        ..base
    }
}

/// Trains `cell` on `spec`'s skill unless it is trained already.
pub fn ensure_trained(
    root: &Path,
    spec: &VideoSpec,
    cell: &TrainCell,
    budget: &TrainBudget,
    seed: u64,
    progress: &ProgressBar,
) -> Result<TrainedCell, AblateError> {
    let out = root
        .join("policies")
        .join(spec.skill.name())
        .join(cell.name());
    let data = spec.dataset_dir(root, &cell.data);
    let config = cell_config(spec, cell, budget, seed);
    let config_file = out.join("train_config.json");
    let err = |reason: String| AblateError::Train {
        cell: format!("{} {}", spec.skill, cell.name()),
        reason,
    };
    let summary_file = out.join(zm_train::train::SUMMARY_FILE);
    if !summary_file.is_file() {
        progress.set_message(format!("{}: training {}", spec.skill, cell.name()));
        std::fs::create_dir_all(&out).map_err(|e| AblateError::Io {
            path: out.clone(),
            source: e,
        })?;
        let json = serde_json::to_vec_pretty(&config).map_err(|e| err(e.to_string()))?;
        zm_core::atomic::write_bytes(&config_file, &json).map_err(|e| AblateError::Io {
            path: config_file.clone(),
            source: e,
        })?;
        let resume = out.join("checkpoints").join("last").is_dir();
        let options = RunOptions {
            data: Some(data.clone()),
            skill: spec.skill.name().parse().ok(),
            out: out.clone(),
            device: DeviceChoice::Cpu,
            resume,
            overwrite: false,
            default_clips: spec.clips,
            data_is_embedded: false,
            progress: false,
        };
        run(config.clone(), &options).map_err(|e| err(e.to_string()))?;
    }
    let summary: serde_json::Value = std::fs::read(&summary_file)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .ok_or_else(|| err(format!("cannot read {}", summary_file.display())))?;
    let best = out.join("checkpoints").join("best");
    let checkpoint = if best.is_dir() {
        best
    } else {
        out.join("checkpoints").join("last")
    };
    let command = format!(
        "zm-train --arch {} --data {} --skill {} --config {} --seed {seed} --out {}",
        cell.arch.name(),
        data.display(),
        spec.skill.name(),
        config_file.display(),
        out.display()
    );
    Ok(TrainedCell {
        skill: spec.skill.name().to_string(),
        cell: *cell,
        checkpoint,
        val_l1: summary["val"]["l1"].as_f64(),
        baseline_l1: summary["val"]["baseline_l1"].as_f64(),
        train_s: summary["train_s"].as_f64(),
        command,
    })
}
