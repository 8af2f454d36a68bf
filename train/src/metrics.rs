//! Per-epoch metrics, the validation L1 bookkeeping, and `metrics.csv`.

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use zm_core::atomic::write_bytes;

/// One row of `metrics.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    /// 1-based epoch number.
    pub epoch: usize,
    /// Optimizer steps done at the end of the epoch.
    pub step: u64,
    pub train_loss: f64,
    /// ACT's reconstruction and KL terms (normalized space); `None` for DP.
    pub train_l1: Option<f64>,
    pub train_kld: Option<f64>,
    pub val_loss: Option<f64>,
    pub val: Option<L1Report>,
    /// The base learning rate at the epoch's last step.
    pub lr: f64,
    pub samples_per_s: f64,
    pub elapsed_s: f64,
}

/// Mean absolute error of predicted chunks in the original action space (metres for the
/// translation components, radians for the rotation components), over non-padded steps,
/// against the zero-motion baseline (the current pose held: for relative actions, zero).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct L1Report {
    pub samples: usize,
    pub l1: f64,
    pub translation_m: f64,
    pub rotation_rad: f64,
    pub baseline_l1: f64,
    pub baseline_translation_m: f64,
    pub baseline_rotation_rad: f64,
}

/// Sums toward an [`L1Report`].
#[derive(Debug, Clone, Default)]
pub struct L1Sums {
    samples: usize,
    sum: [f64; 2],
    baseline: [f64; 2],
    count: [u64; 2],
}

impl L1Sums {
    /// Adds one sample's step: predicted, target and baseline 6-vectors.
    pub fn add_step(&mut self, predicted: &[f64], target: &[f32], baseline: &[f64; 6]) {
        for i in 0..6 {
            let part = usize::from(i >= 3);
            let t = f64::from(target[i]);
            self.sum[part] += (predicted[i] - t).abs();
            self.baseline[part] += (baseline[i] - t).abs();
            self.count[part] += 1;
        }
    }

    pub fn add_sample(&mut self) {
        self.samples += 1;
    }

    pub fn report(&self) -> Option<L1Report> {
        let n = self.count[0] + self.count[1];
        if n == 0 {
            return None;
        }
        let mean = |s: f64, c: u64| s / c.max(1) as f64;
        Some(L1Report {
            samples: self.samples,
            l1: (self.sum[0] + self.sum[1]) / n as f64,
            translation_m: mean(self.sum[0], self.count[0]),
            rotation_rad: mean(self.sum[1], self.count[1]),
            baseline_l1: (self.baseline[0] + self.baseline[1]) / n as f64,
            baseline_translation_m: mean(self.baseline[0], self.count[0]),
            baseline_rotation_rad: mean(self.baseline[1], self.count[1]),
        })
    }
}

const HEADER: &str = "epoch,step,train_loss,train_l1,train_kld,val_loss,val_l1,val_l1_translation_m,val_l1_rotation_rad,baseline_l1,baseline_translation_m,baseline_rotation_rad,lr,samples_per_s,elapsed_s";

/// Writes every row to `path` atomically (the history is small; rewriting it keeps the file
/// consistent with the checkpoint a resumed run starts from).
pub fn write_csv(path: &Path, rows: &[EpochMetrics]) -> std::io::Result<()> {
    let mut out = String::from(HEADER);
    out.push('\n');
    let opt = |v: Option<f64>| v.map(|v| format!("{v:.6e}")).unwrap_or_default();
    for r in rows {
        let v = r.val;
        let _ = writeln!(
            out,
            "{},{},{:.6e},{},{},{},{},{},{},{},{},{},{:.3e},{:.2},{:.1}",
            r.epoch,
            r.step,
            r.train_loss,
            opt(r.train_l1),
            opt(r.train_kld),
            opt(r.val_loss),
            opt(v.map(|v| v.l1)),
            opt(v.map(|v| v.translation_m)),
            opt(v.map(|v| v.rotation_rad)),
            opt(v.map(|v| v.baseline_l1)),
            opt(v.map(|v| v.baseline_translation_m)),
            opt(v.map(|v| v.baseline_rotation_rad)),
            r.lr,
            r.samples_per_s,
            r.elapsed_s
        );
    }
    write_bytes(path, out.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn l1_splits_translation_and_rotation() {
        let mut s = L1Sums::default();
        s.add_sample();
        s.add_step(&[1.0, 0.0, 0.0, 0.0, 0.0, 2.0], &[0.0; 6], &[0.0; 6]);
        let r = s.report().unwrap();
        assert_eq!(r.translation_m, 1.0 / 3.0);
        assert_eq!(r.rotation_rad, 2.0 / 3.0);
        assert_eq!(r.l1, 0.5);
        assert_eq!(r.baseline_l1, 0.0);
        assert!(L1Sums::default().report().is_none());
    }

    #[test]
    fn csv_has_a_header_and_one_line_per_epoch() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.csv");
        let row = EpochMetrics {
            epoch: 1,
            step: 5,
            train_loss: 0.5,
            train_l1: None,
            train_kld: None,
            val_loss: Some(0.25),
            val: None,
            lr: 1e-4,
            samples_per_s: 3.0,
            elapsed_s: 1.0,
        };
        write_csv(&path, &[row.clone(), EpochMetrics { epoch: 2, ..row }]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[0].split(',').count(), lines[1].split(',').count());
        assert!(lines[2].starts_with("2,5,"));
    }
}
