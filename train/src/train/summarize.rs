//! The [`RunSummary`] written to `summary.json` at the end of a run.

use burn::module::Module;

use super::{Session, Trainer};
use crate::checkpoint::{BEST, CHECKPOINTS_DIR, LAST};
use crate::metrics::L1Report;
use crate::summary::RunSummary;

impl Session<'_> {
    pub(super) fn summarize(
        &self,
        t: &Trainer,
        val: Option<L1Report>,
        embedded: bool,
        wall_s: f64,
    ) -> RunSummary {
        let s = &t.state;
        let d = self.data;
        let last_row = s.history.last();
        let best_dir = self.out.join(CHECKPOINTS_DIR).join(BEST);
        RunSummary {
            arch: self.config.arch,
            skill: d.manifest.skill.to_string(),
            dataset: d.root.clone(),
            embedded_default: embedded,
            out: self.out.clone(),
            device: self.base_name(),
            image_size: [self.shape.image.0, self.shape.image.1],
            params: t.net.as_ref().map_or(0, |n| n.num_params()),
            train_clips: d.split.train.len(),
            val_clips: d.split.validation.len(),
            train_samples: d.train.len(),
            val_samples: d.validation.len(),
            corrupt_frames: d.corrupt.len(),
            skipped_samples: s.skipped_samples,
            epochs_done: s.history.len(),
            epochs: self.config.epochs,
            steps: s.step,
            wall_s,
            train_s: s.elapsed_s + s.partial.seconds,
            samples_per_s: last_row.map(|r| r.samples_per_s),
            train_loss: last_row.map(|r| r.train_loss),
            val_loss: last_row.and_then(|r| r.val_loss),
            val,
            best: s.best,
            last_checkpoint: self.out.join(CHECKPOINTS_DIR).join(LAST),
            best_checkpoint: best_dir.is_dir().then_some(best_dir),
        }
    }
}
