//! Starting the trainer: a fresh network, optimizer and state, or all of them resumed from
//! `checkpoints/last` after checking that it belongs to this config and data.

use std::path::Path;
use std::time::Instant;

use zm_model::diffusion::Ema;
use zm_model::pretrained::WeightsSource;

use super::progress::say;
use super::{BACKBONE_WEIGHTS_KEY, Session, TrainError, Trainer};
use crate::checkpoint::{self as ckpt, EpochSums, STATE_VERSION, TrainState};
use crate::optim::adamw;
use crate::policy::Net;

impl Session<'_> {
    pub(super) fn fresh(&self) -> Result<Trainer, TrainError> {
        self.base.seed(self.config.seed);
        let mut net = Net::new(&self.policy, &self.train_device).map_err(TrainError::Model)?;
        if let Some(weights) = &self.backbone {
            let (loaded, report) = net.with_backbone_weights(weights)?;
            net = loaded;
            say(
                &self.progress,
                &format!(
                    "backbone: {} (sha256 {}): {report}",
                    weights.source.file,
                    &weights.source.sha256[..12]
                ),
            );
        }
        let net = self.maybe_freeze(net);
        let ema = match &net {
            Net::Diffusion(m) => Some(Ema::new(m, self.config.ema)),
            Net::Act(_) => None,
        };
        let state = TrainState {
            version: STATE_VERSION,
            arch: self.config.arch,
            step: 0,
            epoch: 0,
            batch_in_epoch: 0,
            steps_per_epoch: self.steps_per_epoch,
            partial: EpochSums::default(),
            best: None,
            history: Vec::new(),
            seed: self.config.seed,
            ema_step: ema.as_ref().map(|e| e.optimization_step()),
            skipped_samples: 0,
            elapsed_s: 0.0,
        };
        Ok(Trainer {
            net: Some(net),
            optimizer: adamw(&self.config.optim),
            ema,
            state,
            last_save: Instant::now(),
            backbone_source: self.backbone.as_ref().map(|w| w.source.clone()),
        })
    }

    pub(super) fn resume(&self, dir: &Path) -> Result<Trainer, TrainError> {
        let r = ckpt::load(
            dir,
            &self.train_device,
            adamw(&self.config.optim),
            self.config.ema,
        )?;
        if r.meta.network != self.policy {
            return Err(TrainError::ResumeMismatch(format!(
                "{} holds another network than the config builds",
                dir.display()
            )));
        }
        if r.meta.normalization != self.data.normalizer.normalization() {
            return Err(TrainError::ResumeMismatch(format!(
                "the dataset's training split has other statistics than {} (the data changed)",
                dir.display()
            )));
        }
        if r.state.steps_per_epoch != self.steps_per_epoch || r.state.seed != self.config.seed {
            return Err(TrainError::ResumeMismatch(format!(
                "{} was made with {} steps per epoch and seed {}, this run has {} and {}",
                dir.display(),
                r.state.steps_per_epoch,
                r.state.seed,
                self.steps_per_epoch,
                self.config.seed
            )));
        }
        say(
            &self.progress,
            &format!(
                "resuming from {}: epoch {}, batch {} of {}, step {}",
                dir.display(),
                r.state.epoch + 1,
                r.state.batch_in_epoch,
                self.steps_per_epoch,
                r.state.step
            ),
        );
        // The trunk's weights are in the checkpoint; only the record of their source carries on.
        let backbone_source = r
            .meta
            .metadata
            .get(BACKBONE_WEIGHTS_KEY)
            .and_then(|v| serde_json::from_value::<WeightsSource>(v.clone()).ok());
        Ok(Trainer {
            net: Some(self.maybe_freeze(r.net)),
            optimizer: r.optimizer,
            ema: r.ema,
            state: r.state,
            last_save: Instant::now(),
            backbone_source,
        })
    }

    fn maybe_freeze(&self, net: Net) -> Net {
        if self.frozen_backbone() {
            net.freeze_backbone()
        } else {
            net
        }
    }
}
