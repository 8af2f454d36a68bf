//! The run's checkpoints. Each is a directory in the model crate's format (`config.json` +
//! `model.bpk`, loadable by `zm_model::checkpoint::load`); `last` also carries what a resume
//! needs under `train/`:
//!
//! ```text
//! checkpoints/last/train/state.json      TrainState: step, epoch position, history, best, RNG
//! checkpoints/last/train/optimizer.bpk   AdamW moments (burn's OptimizerRecord, burnpack)
//! checkpoints/last/train/raw_model.bpk   DP only: the raw weights (model.bpk holds the EMA)
//! ```
//!
//! Every checkpoint is written beside its target and swapped in (see [`zm_core::atomic`]).

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::{ModuleOptimizer, OptimizerRecord};
use burn::store::ModuleRecord;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use zm_model::checkpoint::{CheckpointMeta, Network, NetworkConfig};
use zm_model::diffusion::{DiffusionPolicy, Ema};

use crate::config::Arch;
use crate::metrics::EpochMetrics;
use crate::policy::Net;
use zm_core::atomic::{recover_dir, write_dir_atomic};

pub const CHECKPOINTS_DIR: &str = "checkpoints";
pub const LAST: &str = "last";
pub const BEST: &str = "best";
const TRAIN_DIR: &str = "train";
const STATE_FILE: &str = "state.json";
const OPTIMIZER_FILE: &str = "optimizer.bpk";
const RAW_MODEL_FILE: &str = "raw_model.bpk";
/// Bumped when `state.json` changes meaning.
pub const STATE_VERSION: u32 = 1;

/// Where a run stands, saved with `last`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    pub version: u32,
    pub arch: Arch,
    /// Optimizer steps done: the schedule position, and the key of every step's random draws.
    pub step: u64,
    /// The epoch in progress (0-based) and how many of its batches are done.
    pub epoch: usize,
    pub batch_in_epoch: usize,
    pub steps_per_epoch: usize,
    /// Running sums of the epoch in progress.
    pub partial: EpochSums,
    pub best: Option<Best>,
    pub history: Vec<EpochMetrics>,
    /// The run's seed. Every random draw is a pure function of (seed, epoch, step, sample
    /// position) through seeded ChaCha streams, so (seed, step, epoch) *is* the RNG state.
    pub seed: u64,
    /// EMA updates done (DP).
    pub ema_step: Option<u64>,
    /// Samples skipped because a frame did not decode during training.
    pub skipped_samples: u64,
    /// Training seconds before this process (for the summary's wall time).
    pub elapsed_s: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpochSums {
    pub loss: f64,
    pub l1: f64,
    pub kld: f64,
    pub batches: u64,
    pub samples: u64,
    pub seconds: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Best {
    pub value: f64,
    pub epoch: usize,
    pub step: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Model(#[from] zm_model::checkpoint::CheckpointError),
    #[error("{}: {message}", path.display())]
    Record { path: PathBuf, message: String },
    #[error("{}: {message}", path.display())]
    State { path: PathBuf, message: String },
}

impl From<std::io::Error> for CheckpointError {
    fn from(source: std::io::Error) -> Self {
        CheckpointError::Io {
            path: PathBuf::new(),
            source,
        }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn record_err(path: &Path) -> impl FnOnce(burn::store::RecordError) -> CheckpointError + '_ {
    move |e| CheckpointError::Record {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// What a `last` checkpoint holds besides the policy.
pub struct Resumable<'a> {
    pub state: &'a TrainState,
    pub optimizer: &'a ModuleOptimizer,
    /// DP: the raw network (the policy saved is the EMA).
    pub raw: Option<&'a DiffusionPolicy>,
}

/// Writes a checkpoint of `policy` at `dir`; with `resumable`, the training state too.
pub fn save(
    dir: &Path,
    meta: &CheckpointMeta,
    policy: &Network,
    resumable: Option<Resumable>,
) -> Result<(), CheckpointError> {
    write_dir_atomic(dir, |tmp| -> Result<(), CheckpointError> {
        zm_model::checkpoint::save(tmp, meta, policy)?;
        let Some(r) = resumable else { return Ok(()) };
        let train = tmp.join(TRAIN_DIR);
        std::fs::create_dir_all(&train).map_err(io(&train))?;
        let opt_path = train.join(OPTIMIZER_FILE);
        r.optimizer
            .to_record()
            .save(&opt_path)
            .map_err(record_err(&opt_path))?;
        if let Some(raw) = r.raw {
            let raw_path = train.join(RAW_MODEL_FILE);
            raw.valid()
                .into_record()
                .save(&raw_path)
                .map_err(record_err(&raw_path))?;
        }
        let state_path = train.join(STATE_FILE);
        let json = serde_json::to_vec_pretty(r.state).map_err(|e| CheckpointError::State {
            path: state_path.clone(),
            message: e.to_string(),
        })?;
        std::fs::write(&state_path, json).map_err(io(&state_path))
    })
}

/// Everything a resume restores.
pub struct Resumed {
    pub meta: CheckpointMeta,
    pub net: Net,
    pub optimizer: ModuleOptimizer,
    pub ema: Option<Ema<DiffusionPolicy>>,
    pub state: TrainState,
    pub dir: PathBuf,
}

/// The `last` checkpoint of the run in `out` (after repairing an interrupted swap).
pub fn last_dir(out: &Path) -> Result<Option<PathBuf>, CheckpointError> {
    let root = out.join(CHECKPOINTS_DIR);
    let last = root.join(LAST);
    for name in [LAST, BEST] {
        let dir = root.join(name);
        recover_dir(&dir).map_err(io(&dir))?;
    }
    Ok(last
        .join(TRAIN_DIR)
        .join(STATE_FILE)
        .is_file()
        .then_some(last))
}

/// Loads `dir` (a `last` checkpoint) onto `device` (the autodiff training device), with a
/// fresh `optimizer` to load the moments into.
pub fn load(
    dir: &Path,
    device: &Device,
    optimizer: ModuleOptimizer,
    ema: zm_model::diffusion::EmaConfig,
) -> Result<Resumed, CheckpointError> {
    let state_path = dir.join(TRAIN_DIR).join(STATE_FILE);
    let text = std::fs::read_to_string(&state_path).map_err(io(&state_path))?;
    let state: TrainState = serde_json::from_str(&text).map_err(|e| CheckpointError::State {
        path: state_path.clone(),
        message: e.to_string(),
    })?;
    if state.version != STATE_VERSION {
        return Err(CheckpointError::State {
            path: state_path,
            message: format!(
                "state version {}, this build reads {STATE_VERSION}",
                state.version
            ),
        });
    }
    let checkpoint = zm_model::checkpoint::load(dir, device)?;
    let meta = checkpoint.meta;
    let opt_path = dir.join(TRAIN_DIR).join(OPTIMIZER_FILE);
    let optimizer =
        optimizer.load_record(OptimizerRecord::load(&opt_path).map_err(record_err(&opt_path))?);
    let (net, ema) = match (checkpoint.network, &meta.network) {
        (Network::Act(act), _) => (Net::Act(*act), None),
        (Network::Diffusion(shadow), NetworkConfig::Diffusion(config)) => {
            let raw_path = dir.join(TRAIN_DIR).join(RAW_MODEL_FILE);
            let record = ModuleRecord::load(&raw_path).map_err(record_err(&raw_path))?;
            let raw = DiffusionPolicy::new(config.clone(), device)
                .map_err(|e| CheckpointError::State {
                    path: raw_path.clone(),
                    message: e.to_string(),
                })?
                .try_load_record(record)
                .map_err(record_err(&raw_path))?;
            let ema = Ema::from_state(shadow.valid(), state.ema_step.unwrap_or(0), ema);
            (Net::Diffusion(raw), Some(ema))
        }
        (Network::Diffusion(_), _) => {
            return Err(CheckpointError::State {
                path: dir.to_path_buf(),
                message: "policy and config disagree".into(),
            });
        }
    };
    Ok(Resumed {
        meta,
        net,
        optimizer,
        ema,
        state,
        dir: dir.to_path_buf(),
    })
}
