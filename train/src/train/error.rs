//! [`TrainError`]: everything that stops a run, and the mapping of I/O errors onto it.

use std::path::{Path, PathBuf};

use crate::checkpoint as ckpt;
use crate::{data, default_data, device};

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Device(#[from] device::DeviceError),
    #[error(transparent)]
    Data(#[from] data::DataError),
    #[error(transparent)]
    DefaultData(#[from] default_data::DefaultDataError),
    #[error(transparent)]
    Checkpoint(#[from] ckpt::CheckpointError),
    #[error("{}: {message}", path.display())]
    Io { path: PathBuf, message: String },
    #[error("{}: already holds a training run (pass --resume to continue it, or --overwrite to start over)", .0.display())]
    RunExists(PathBuf),
    #[error("{}: nothing to resume (no checkpoints/last); run without --resume first", .0.display())]
    NothingToResume(PathBuf),
    #[error("--resume: {0}")]
    ResumeMismatch(String),
    #[error("model: {0}")]
    Model(String),
    #[error("backbone weights: {0}")]
    BackboneWeights(#[from] zm_model::pretrained::TrunkWeightsError),
    #[error("{what} became {value} at step {step} (epoch {epoch}); training stopped. {kept}")]
    Diverged {
        what: &'static str,
        value: f64,
        step: u64,
        epoch: usize,
        kept: String,
    },
}

pub(super) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |e| TrainError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}
