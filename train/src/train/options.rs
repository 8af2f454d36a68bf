//! What a run is told: the command line's [`RunOptions`], and the resolved [`RunConfig`] kept in
//! the output folder for `--resume`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use zm_datasets::taxonomy::Skill;

use super::{RUN_CONFIG_FILE, TrainError};
use crate::config::TrainConfig;
use crate::device::DeviceChoice;

/// What the command line decides besides the config.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// A curated dataset; `None` = the embedded synthetic default.
    pub data: Option<PathBuf>,
    pub skill: Option<Skill>,
    pub out: PathBuf,
    pub device: DeviceChoice,
    pub resume: bool,
    /// Start over in an `out` that already holds a run.
    pub overwrite: bool,
    /// Clips of the embedded default dataset.
    pub default_clips: usize,
    /// `data` is the cached embedded default (a resumed run of it).
    pub data_is_embedded: bool,
    /// Draw a progress bar (otherwise one line per epoch).
    pub progress: bool,
}

/// `config.json` of the output folder: the resolved config and where the data came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    pub train: TrainConfig,
    /// The dataset trained on (the cached default when no `--data` was given).
    pub data: PathBuf,
    pub embedded_default: bool,
    pub skill: Option<Skill>,
    pub device: DeviceChoice,
}

/// Reads the resolved config of the run in `out` (for `--resume`).
pub fn read_run_config(out: &Path) -> Result<RunConfig, TrainError> {
    let path = out.join(RUN_CONFIG_FILE);
    let text = std::fs::read_to_string(&path)
        .map_err(|_| TrainError::NothingToResume(out.to_path_buf()))?;
    serde_json::from_str(&text).map_err(|e| TrainError::Io {
        path,
        message: e.to_string(),
    })
}
