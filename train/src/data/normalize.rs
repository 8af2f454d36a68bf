//! Normalization statistics, fitted on the training split only and stored in the checkpoint:
//! the state z-scored per component; ACT actions z-scored per chunk step (`[chunk, 6]`
//! statistics, as the official code); Diffusion Policy actions min-max to `[−1, 1]` per
//! component (`[6]`, as LeRobot). Padded chunk steps never count.

use zm_datasets::format::{SampleRow, StatsAccumulator};
use zm_model::checkpoint::{FeatureStats, Normalization};

use crate::config::Arch;

/// Smallest standard deviation / half-range used, so a constant component stays finite.
pub const MIN_SCALE: f64 = 1e-6;

/// The fitted statistics and the chunk they apply to.
#[derive(Debug, Clone, PartialEq)]
pub struct Normalizer {
    pub state: FeatureStats,
    pub action: FeatureStats,
    pub chunk: usize,
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum StatsError {
    #[error("the training split has no samples")]
    Empty,
    #[error("chunk step {step} is padded in every training sample: no statistics for it")]
    AllPadded { step: usize },
}

impl Normalizer {
    /// Fits the statistics on `rows` (the training split).
    pub fn fit<'a>(
        rows: impl Iterator<Item = &'a SampleRow>,
        arch: Arch,
        chunk: usize,
    ) -> Result<Self, StatsError> {
        let mut state = StatsAccumulator::new(6);
        let mut per_step: Vec<StatsAccumulator> =
            (0..chunk).map(|_| StatsAccumulator::new(6)).collect();
        let mut any = false;
        for row in rows {
            any = true;
            state.push(&row.state.map(f64::from));
            for (k, acc) in per_step.iter_mut().enumerate() {
                if !row.action_is_pad[k] {
                    let a: Vec<f64> = row.action[k * 6..k * 6 + 6]
                        .iter()
                        .map(|&v| f64::from(v))
                        .collect();
                    acc.push(&a);
                }
            }
        }
        if !any {
            return Err(StatsError::Empty);
        }
        let s = state.finish();
        let state = FeatureStats::MeanStd {
            shape: vec![6],
            mean: s.mean,
            std: floor(&s.std),
        };
        let steps: Vec<_> = per_step.iter().map(|a| a.finish()).collect();
        if let Some(step) = steps.iter().position(|s| s.count == 0) {
            return Err(StatsError::AllPadded { step });
        }
        let action = match arch {
            Arch::Act => FeatureStats::MeanStd {
                shape: vec![chunk, 6],
                mean: steps.iter().flat_map(|s| s.mean.clone()).collect(),
                std: steps.iter().flat_map(|s| floor(&s.std)).collect(),
            },
            Arch::Diffusion => {
                let min: Vec<f64> = (0..6)
                    .map(|i| steps.iter().map(|s| s.min[i]).fold(f64::INFINITY, f64::min))
                    .collect();
                let max: Vec<f64> = (0..6)
                    .map(|i| {
                        steps
                            .iter()
                            .map(|s| s.max[i])
                            .fold(f64::NEG_INFINITY, f64::max)
                    })
                    .collect();
                let (min, max) = widen(min, max);
                FeatureStats::MinMax {
                    shape: vec![6],
                    min,
                    max,
                }
            }
        };
        Ok(Self {
            state,
            action,
            chunk,
        })
    }

    /// The statistics as the checkpoint stores them.
    pub fn normalization(&self) -> Normalization {
        Normalization {
            state: Some(self.state.clone()),
            action: Some(self.action.clone()),
        }
    }

    pub fn normalize_state(&self, state: &[f32; 6]) -> [f32; 6] {
        let v = self.state.normalize(&state.map(f64::from));
        std::array::from_fn(|i| v[i] as f32)
    }

    /// `chunk × 6` raw actions → normalized.
    pub fn normalize_action(&self, action: &[f32]) -> Vec<f32> {
        let raw: Vec<f64> = action.iter().map(|&v| f64::from(v)).collect();
        self.action
            .normalize(&raw)
            .into_iter()
            .map(|v| v as f32)
            .collect()
    }

    /// Normalized network output (any whole number of steps) → original units.
    pub fn denormalize_action(&self, action: &[f32]) -> Vec<f64> {
        let v: Vec<f64> = action.iter().map(|&v| f64::from(v)).collect();
        self.action.denormalize(&v)
    }
}

fn floor(std: &[f64]) -> Vec<f64> {
    std.iter().map(|s| s.max(MIN_SCALE)).collect()
}

/// Makes every `max − min` at least `2 · MIN_SCALE` (a component that never moves).
fn widen(min: Vec<f64>, max: Vec<f64>) -> (Vec<f64>, Vec<f64>) {
    min.into_iter()
        .zip(max)
        .map(|(lo, hi)| {
            if hi - lo < 2.0 * MIN_SCALE {
                let mid = (lo + hi) / 2.0;
                (mid - MIN_SCALE, mid + MIN_SCALE)
            } else {
                (lo, hi)
            }
        })
        .unzip()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(state: f32, steps: &[f32], pad: &[bool]) -> SampleRow {
        SampleRow {
            clip: 0,
            frame: 0,
            state: [state; 6],
            action: steps.iter().flat_map(|&v| [v; 6]).collect(),
            action_is_pad: pad.to_vec(),
            image: String::new(),
        }
    }

    #[test]
    fn act_statistics_are_per_step_and_skip_padding() {
        let rows = [
            row(1.0, &[1.0, 10.0], &[false, false]),
            row(3.0, &[3.0, 99.0], &[false, true]),
        ];
        let n = Normalizer::fit(rows.iter(), Arch::Act, 2).unwrap();
        let FeatureStats::MeanStd { shape, mean, std } = &n.action else {
            panic!()
        };
        assert_eq!(shape, &[2, 6]);
        assert_eq!(
            (mean[0], mean[6]),
            (2.0, 10.0),
            "step 2 ignores the padded 99"
        );
        assert_eq!((std[0], std[6]), (1.0, MIN_SCALE));
        let FeatureStats::MeanStd { mean, .. } = &n.state else {
            panic!()
        };
        assert_eq!(mean[0], 2.0);
        let back = n.denormalize_action(&n.normalize_action(&rows[0].action));
        assert!(
            back.iter()
                .zip(&rows[0].action)
                .all(|(a, &b)| (a - f64::from(b)).abs() < 1e-5)
        );
    }

    #[test]
    fn diffusion_actions_map_to_minus_one_one() {
        let rows = [
            row(0.0, &[-2.0, 4.0], &[false, false]),
            row(0.0, &[0.0, 1.0], &[false, false]),
        ];
        let n = Normalizer::fit(rows.iter(), Arch::Diffusion, 2).unwrap();
        let v = n.normalize_action(&rows[0].action);
        assert_eq!((v[0], v[6]), (-1.0, 1.0));
        assert_eq!(n.normalization().action.unwrap().shape(), &[6]);
    }

    #[test]
    fn empty_or_all_padded_splits_are_errors() {
        assert_eq!(
            Normalizer::fit([].iter(), Arch::Act, 2),
            Err(StatsError::Empty)
        );
        let rows = [row(0.0, &[1.0, 1.0], &[false, true])];
        assert_eq!(
            Normalizer::fit(rows.iter(), Arch::Act, 2),
            Err(StatsError::AllPadded { step: 1 })
        );
    }
}
