//! The progress bar and the lines printed above it: the data and model announcements and one
//! line per finished epoch.

use burn::module::Module;
use indicatif::{ProgressBar, ProgressStyle};
use zm_model::checkpoint::NetworkConfig;

use super::{Session, Trainer};
use crate::data::TrainData;
use crate::metrics::EpochMetrics;

pub(super) fn progress_bar(visible: bool) -> ProgressBar {
    if !visible {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(0);
    let style =
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} {elapsed_precise} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
    bar.set_style(style);
    bar.enable_steady_tick(std::time::Duration::from_millis(250));
    bar
}

/// Prints `line` above the progress bar (or on stderr when it is hidden).
pub(super) fn say(bar: &ProgressBar, line: &str) {
    bar.suspend(|| eprintln!("{line}"));
}

pub(super) fn announce_data(bar: &ProgressBar, data: &TrainData, (w, h): (u32, u32)) {
    say(
        bar,
        &format!(
            "data: {} ({} {}, chunk {}): {} samples in {} clips; train {} clips / {} samples, validation {} clips / {} samples; images {w}×{h}",
            data.root.display(),
            data.manifest.skill,
            data.manifest.action_repr,
            data.manifest.chunk,
            data.rows.len(),
            data.split.train.len() + data.split.validation.len(),
            data.split.train.len(),
            data.train.len(),
            data.split.validation.len(),
            data.validation.len()
        ),
    );
    if let Some(first) = data.corrupt.first() {
        say(
            bar,
            &format!(
                "warning: {} unreadable frame(s) skipped ({} samples dropped), first: {}: {}",
                data.corrupt.len(),
                data.dropped_samples,
                first.path.display(),
                first.reason
            ),
        );
    }
}

impl Session<'_> {
    pub(super) fn announce_model(&self, t: &Trainer) {
        let c = self.config;
        let what = match &self.policy {
            NetworkConfig::Act(a) => format!(
                "ACT d{} ffn{} heads{} enc{} vae{} latent{}",
                a.dim_model,
                a.dim_feedforward,
                a.n_heads,
                a.n_encoder_layers,
                a.n_vae_encoder_layers,
                a.latent_dim
            ),
            NetworkConfig::Diffusion(d) => format!(
                "DP down_dims {:?} horizon {} keypoints {}",
                d.down_dims, d.horizon, d.spatial_softmax_num_keypoints
            ),
        };
        say(
            &self.progress,
            &format!(
                "model: {what}, {:.2} M parameters{}; {} epochs × {} steps, batch {}, lr {:.1e}, device {}",
                t.net.as_ref().map_or(0, |n| n.num_params()) as f64 / 1e6,
                if self.frozen_backbone() {
                    " (ResNet trunk frozen: optim.backbone_lr = 0)"
                } else {
                    ""
                },
                c.epochs,
                self.steps_per_epoch,
                c.batch_size,
                c.optim.lr,
                self.base_name()
            ),
        );
        self.progress.set_length(self.total_steps);
        self.progress.set_position(t.state.step);
    }
}

pub(super) fn epoch_line(row: &EpochMetrics, epochs: usize) -> String {
    let val = match (row.val_loss, row.val) {
        (Some(loss), Some(v)) => format!(
            " val loss {loss:.4}, val L1 {:.4} (zero-motion {:.4}; {:.1} mm / {:.2}°)",
            v.l1,
            v.baseline_l1,
            v.translation_m * 1e3,
            v.rotation_rad.to_degrees()
        ),
        _ => String::new(),
    };
    format!(
        "epoch {}/{epochs} step {}: train loss {:.4},{val}, {:.1} samples/s",
        row.epoch, row.step, row.train_loss, row.samples_per_s
    )
}
