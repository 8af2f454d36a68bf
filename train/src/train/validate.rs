//! Validation: the loss on the held-out clips under fixed randomness, and the policy's L1 in the
//! original action space against the zero-motion baseline.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::plan::step_rng;
use super::{Session, TrainError, Trainer};
use crate::data::batch::{BatchSource, SampleDraw};
use crate::data::{self, TrainData, loader};
use crate::metrics::{L1Report, L1Sums};
use crate::policy::DeviceBatch;

impl Session<'_> {
    /// The validation loss (same objective, fixed randomness, no dropout or augmentation) and
    /// the policy's L1 in the original action space against the zero-motion baseline.
    pub(super) fn validate(
        &self,
        t: &Trainer,
    ) -> Result<(Option<f64>, Option<L1Report>), TrainError> {
        if self.data.validation.is_empty() {
            return Ok((None, None));
        }
        let net = self.eval_net(t)?;
        let seed = self.config.seed;
        let mut rows = self.data.validation.clone();
        if rows.len() > self.config.validation.max_samples {
            rows.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x7A11));
            rows.truncate(self.config.validation.max_samples);
            rows.sort_unstable();
        }
        let source = BatchSource {
            data: self.data,
            frames: self.frames,
            shape: self.shape,
        };
        let (mut loss_sum, mut loss_n) = (0.0, 0usize);
        let mut sums = L1Sums::default();
        std::thread::scope(|scope| {
            let plan = batches_of(&rows, self.config.batch_size);
            let batches = loader::spawn(
                scope,
                &source,
                &self.config.augment,
                plan,
                self.config.loader.prefetch,
            );
            for (i, host) in batches.into_iter().enumerate().filter(|(_, h)| h.len > 0) {
                let batch = DeviceBatch::new(&host, self.shape, &self.base);
                let mut rng = step_rng(seed ^ 0x7A11_DA7E, i as u64);
                loss_sum += f64::from(net.loss(&batch, &mut rng).total.into_scalar::<f32>())
                    * host.len as f64;
                loss_n += host.len;
                let predicted = net.predict(&batch, seed ^ (i as u64).wrapping_mul(0x9E37_79B9));
                accumulate_l1(&mut sums, &host, predicted, self.data, self.shape.chunk);
            }
        });
        Ok((
            (loss_n > 0).then(|| loss_sum / loss_n as f64),
            sums.report(),
        ))
    }
}

/// Un-augmented batches of `rows`, in order.
fn batches_of(rows: &[usize], batch_size: usize) -> Vec<Vec<SampleDraw>> {
    rows.chunks(batch_size)
        .map(|c| {
            c.iter()
                .map(|&row| SampleDraw {
                    row,
                    augment_seed: None,
                })
                .collect()
        })
        .collect()
}

/// Adds a batch's predictions (normalized `[B, steps, 6]`) to the L1 sums, against the raw
/// chunk and the zero-motion baseline (the current pose held, encoded in the dataset's
/// representation: zero for relative actions).
fn accumulate_l1(
    sums: &mut L1Sums,
    host: &data::HostBatch,
    predicted: burn::tensor::Tensor<3>,
    data: &TrainData,
    chunk: usize,
) {
    let [b, steps, _] = predicted.dims();
    let Ok(values) = predicted.into_data().convert::<f32>().try_into_vec::<f32>() else {
        return;
    };
    let repr = data.manifest.action_repr;
    for i in 0..b {
        let state: [f64; 6] = std::array::from_fn(|k| f64::from(host.raw_state[i * 6 + k]));
        let current = repr.pose_from_state(&state);
        let baseline = repr.encode(&current, &current);
        let denorm = data
            .normalizer
            .denormalize_action(&values[i * steps * 6..(i + 1) * steps * 6]);
        sums.add_sample();
        for k in 0..steps.min(chunk) {
            if host.raw_pad[i * chunk + k] {
                continue;
            }
            let target = &host.raw_action[(i * chunk + k) * 6..(i * chunk + k) * 6 + 6];
            sums.add_step(&denorm[k * 6..k * 6 + 6], target, &baseline);
        }
    }
}
