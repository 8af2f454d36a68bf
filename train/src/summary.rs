//! The one-screen summary printed at the end of a run (and saved as `summary.json`).

use std::fmt;
use std::path::PathBuf;

use serde::Serialize;

use crate::checkpoint::Best;
use crate::config::Arch;
use crate::metrics::L1Report;

#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    pub arch: Arch,
    pub skill: String,
    pub dataset: PathBuf,
    pub embedded_default: bool,
    pub out: PathBuf,
    pub device: String,
    /// `[width, height]`.
    pub image_size: [u32; 2],
    pub params: usize,
    pub train_clips: usize,
    pub val_clips: usize,
    pub train_samples: usize,
    pub val_samples: usize,
    pub corrupt_frames: usize,
    pub skipped_samples: u64,
    pub epochs_done: usize,
    pub epochs: usize,
    pub steps: u64,
    /// Wall time of this process, data preparation included.
    pub wall_s: f64,
    /// Training time over all sessions of the run (resumes included).
    pub train_s: f64,
    pub samples_per_s: Option<f64>,
    pub train_loss: Option<f64>,
    pub val_loss: Option<f64>,
    /// The final policy's validation L1 in the original action space, with the zero-motion
    /// baseline.
    pub val: Option<L1Report>,
    pub best: Option<Best>,
    pub last_checkpoint: PathBuf,
    pub best_checkpoint: Option<PathBuf>,
}

impl fmt::Display for RunSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let rule = "─".repeat(72);
        writeln!(f, "{rule}")?;
        writeln!(
            f,
            "zm-train {} · {} · {}",
            self.arch,
            self.skill,
            if self.embedded_default {
                "embedded synthetic default"
            } else {
                "dataset"
            }
        )?;
        writeln!(f, "  data      {}", self.dataset.display())?;
        writeln!(
            f,
            "  split     train {} clips / {} samples, validation {} clips / {} samples",
            self.train_clips, self.train_samples, self.val_clips, self.val_samples
        )?;
        if self.corrupt_frames > 0 || self.skipped_samples > 0 {
            writeln!(
                f,
                "  skipped   {} unreadable frames before training, {} samples during",
                self.corrupt_frames, self.skipped_samples
            )?;
        }
        writeln!(
            f,
            "  model     {:.2} M parameters, images {}×{}, device {}",
            self.params as f64 / 1e6,
            self.image_size[0],
            self.image_size[1],
            self.device
        )?;
        writeln!(
            f,
            "  trained   {}/{} epochs, {} steps, {:.1} s training ({:.1} s wall this run){}",
            self.epochs_done,
            self.epochs,
            self.steps,
            self.train_s,
            self.wall_s,
            self.samples_per_s
                .map(|r| format!(", {r:.1} samples/s"))
                .unwrap_or_default()
        )?;
        let opt = |v: Option<f64>| v.map(|v| format!("{v:.5}")).unwrap_or_else(|| "-".into());
        writeln!(
            f,
            "  loss      train {}, validation {}",
            opt(self.train_loss),
            opt(self.val_loss)
        )?;
        match &self.val {
            Some(v) => {
                writeln!(
                    f,
                    "  val L1 (original units, {} held-out samples)        policy   zero-motion",
                    v.samples
                )?;
                writeln!(
                    f,
                    "    all components (m + rad)                     {:>8.5}   {:>8.5}",
                    v.l1, v.baseline_l1
                )?;
                writeln!(
                    f,
                    "    translation (mm)                             {:>8.2}   {:>8.2}",
                    v.translation_m * 1e3,
                    v.baseline_translation_m * 1e3
                )?;
                writeln!(
                    f,
                    "    rotation (deg)                               {:>8.3}   {:>8.3}",
                    v.rotation_rad.to_degrees(),
                    v.baseline_rotation_rad.to_degrees()
                )?;
                let ratio = v.l1 / v.baseline_l1.max(1e-12);
                let verdict = if ratio < 0.9 {
                    "beats the zero-motion baseline"
                } else if ratio < 1.0 {
                    "about level with the zero-motion baseline"
                } else {
                    "does NOT beat the zero-motion baseline"
                };
                writeln!(f, "    policy / baseline = {ratio:.3} ({verdict})")?;
            }
            None => writeln!(f, "  val L1    - (no validation clips)")?,
        }
        if let Some(b) = &self.best {
            writeln!(
                f,
                "  best      {:.5} at epoch {} (step {})",
                b.value, b.epoch, b.step
            )?;
        }
        writeln!(f, "  output    {}", self.out.display())?;
        writeln!(
            f,
            "            checkpoints/last{}, metrics.csv, loss.png, config.json",
            if self.best_checkpoint.is_some() {
                ", checkpoints/best"
            } else {
                ""
            }
        )?;
        write!(f, "{rule}")
    }
}
