//! The training loop: a custom loop over burn's autodiff, AdamW and burnpack records, which is
//! the least code that gives exact resume (optimizer moments, schedule position, EMA and RNG
//! state), the project's checkpoint format and its metrics.

use std::path::PathBuf;
use std::time::Instant;

use burn::optim::ModuleOptimizer;
use burn::tensor::Device;
use indicatif::ProgressBar;
use zm_model::checkpoint::NetworkConfig;
use zm_model::diffusion::{DiffusionPolicy, Ema};
use zm_model::pretrained::{TrunkWeights, WeightsSource};

use crate::checkpoint::TrainState;
use crate::config::TrainConfig;
use crate::data::{BatchShape, FrameStore, TrainData};
use crate::policy::Net;

mod checkpoints;
mod error;
mod lerobot_import;
mod options;
mod plan;
mod progress;
mod resume;
mod run;
mod steps;
mod summarize;
mod validate;

pub use error::TrainError;
pub use options::{RunConfig, RunOptions, read_run_config};
pub use plan::epoch_plan;
pub use run::run;

/// The run's resolved configuration file in the output folder.
pub const RUN_CONFIG_FILE: &str = "config.json";
pub const METRICS_FILE: &str = "metrics.csv";
pub const LOSS_PNG: &str = "loss.png";
pub const SUMMARY_FILE: &str = "summary.json";
/// The checkpoint metadata key recording the trunk's starting weights ([`WeightsSource`]).
pub const BACKBONE_WEIGHTS_KEY: &str = "backbone_weights";

/// Everything the loop works on.
struct Session<'a> {
    config: &'a TrainConfig,
    out: PathBuf,
    data: &'a TrainData,
    frames: &'a FrameStore,
    shape: BatchShape,
    base: Device,
    train_device: Device,
    policy: NetworkConfig,
    /// Where the run stops (`max_steps` may stop it early).
    total_steps: u64,
    /// Steps of all epochs: what the learning-rate schedule spans.
    schedule_steps: u64,
    steps_per_epoch: usize,
    progress: ProgressBar,
    /// The trunk weights a fresh run starts from (not read for a resumed one).
    backbone: Option<TrunkWeights>,
}

/// The mutable side of a run.
pub(crate) struct Trainer {
    /// Always `Some` between steps; taken for the instant the optimizer owns the network.
    net: Option<Net>,
    optimizer: ModuleOptimizer,
    ema: Option<Ema<DiffusionPolicy>>,
    pub(crate) state: TrainState,
    last_save: Instant,
    /// Where the trunk started, as every checkpoint records it.
    backbone_source: Option<WeightsSource>,
}

impl Session<'_> {
    fn frozen_backbone(&self) -> bool {
        self.config.optim.backbone_lr == Some(0.0)
    }

    fn base_name(&self) -> String {
        format!("{:?}", self.base)
    }
}
