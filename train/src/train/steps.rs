//! The training loop proper: epochs of prefetched batches, one optimizer step per batch
//! (stopping on a non-finite loss or gradient), and the end-of-epoch metrics, best-model
//! tracking, checkpoints and plots.

use std::time::Instant;

use burn::optim::GradientsParams;

use super::error::io_err;
use super::plan::{device_seed, epoch_plan, step_rng};
use super::progress::{epoch_line, say};
use super::{LOSS_PNG, METRICS_FILE, Session, TrainError, Trainer};
use crate::checkpoint::{self as ckpt, BEST, Best, CHECKPOINTS_DIR, LAST, TrainState};
use crate::config::{Arch, BestMetric};
use crate::data::{self, batch::BatchSource, loader};
use crate::metrics::{EpochMetrics, write_csv};
use crate::optim::{clip_global_norm, learning_rates, schedule_factor};
use crate::plot::write_loss_png;
use crate::policy::{DeviceBatch, Net};

impl Session<'_> {
    pub(super) fn train(&self, t: &mut Trainer) -> Result<(), TrainError> {
        while t.state.epoch < self.config.epochs && t.state.step < self.total_steps {
            let plan = epoch_plan(
                &self.data.train,
                self.config.batch_size,
                self.config.seed,
                t.state.epoch,
            );
            let remaining = plan[t.state.batch_in_epoch.min(plan.len())..].to_vec();
            let source = BatchSource {
                data: self.data,
                frames: self.frames,
                shape: self.shape,
            };
            std::thread::scope(|scope| -> Result<(), TrainError> {
                let batches = loader::spawn(
                    scope,
                    &source,
                    &self.config.augment,
                    remaining,
                    self.config.loader.prefetch,
                );
                for host in batches {
                    let began = Instant::now();
                    self.step(t, &host)?;
                    t.state.partial.seconds += began.elapsed().as_secs_f64();
                    if t.state.step >= self.total_steps {
                        break;
                    }
                    let every = self.config.checkpoint.save_every_secs;
                    if every > 0.0
                        && t.last_save.elapsed().as_secs_f64() >= every
                        && t.state.batch_in_epoch < self.steps_per_epoch
                    {
                        self.save_last(t)?;
                    }
                }
                Ok(())
            })?;
            if t.state.batch_in_epoch >= self.steps_per_epoch {
                self.finish_epoch(t)?;
            } else {
                // Stopped by max_steps mid-epoch: keep the position.
                self.save_last(t)?;
                break;
            }
        }
        Ok(())
    }

    fn step(&self, t: &mut Trainer, host: &data::HostBatch) -> Result<(), TrainError> {
        let state = &mut t.state;
        if host.skipped > 0 {
            state.skipped_samples += host.skipped as u64;
            if let Some(reason) = &host.skipped_reason {
                say(
                    &self.progress,
                    &format!(
                        "warning: skipped {} sample(s) at step {}: {reason}",
                        host.skipped, state.step
                    ),
                );
            }
        }
        if host.len == 0 {
            state.batch_in_epoch += 1;
            return Ok(());
        }
        let o = &self.config.optim;
        let factor = schedule_factor(o, state.step, self.schedule_steps);
        self.base.seed(device_seed(self.config.seed, state.step));
        let batch = DeviceBatch::new(host, self.shape, &self.train_device);
        let net = t
            .net
            .take()
            .ok_or_else(|| TrainError::Model("internal: the network is missing".into()))?;
        let parts = net.loss(&batch, &mut step_rng(self.config.seed, state.step));
        let loss = f64::from(parts.total.clone().into_scalar::<f32>());
        if !loss.is_finite() {
            t.net = Some(net);
            return Err(self.diverged("the loss", loss, state));
        }
        let l1 = parts.l1.map(|v| f64::from(v.into_scalar::<f32>()));
        let kld = parts.kld.map(|v| f64::from(v.into_scalar::<f32>()));
        let mut grads = GradientsParams::from_grads(parts.total.backward(), &net);
        let norm = clip_global_norm(&net, &mut grads, o.grad_clip_norm);
        if !norm.is_finite() {
            t.net = Some(net);
            return Err(self.diverged("the gradient norm", norm, state));
        }
        let net = t.optimizer.step(learning_rates(o, factor), net, grads);
        if let (Net::Diffusion(m), Some(ema)) = (&net, t.ema.as_mut()) {
            ema.update(m)
                .map_err(|e| TrainError::Model(e.to_string()))?;
            state.ema_step = Some(ema.optimization_step());
        }
        t.net = Some(net);
        state.step += 1;
        state.batch_in_epoch += 1;
        let p = &mut state.partial;
        p.loss += loss;
        p.l1 += l1.unwrap_or(0.0);
        p.kld += kld.unwrap_or(0.0);
        p.batches += 1;
        p.samples += host.len as u64;
        let rate = p.samples as f64 / p.seconds.max(1e-9);
        self.progress.set_position(state.step);
        self.progress.set_message(format!(
            "epoch {}/{} loss {:.4} lr {:.2e} {:.1} samples/s",
            state.epoch + 1,
            self.config.epochs,
            loss,
            o.lr * factor,
            rate
        ));
        Ok(())
    }

    fn diverged(&self, what: &'static str, value: f64, state: &TrainState) -> TrainError {
        let last = self.out.join(CHECKPOINTS_DIR).join(LAST);
        let kept = match ckpt::last_dir(&self.out) {
            Ok(Some(_)) => format!(
                "The last good checkpoint is {} (its step is in train/state.json).",
                last.display()
            ),
            _ => "No checkpoint had been written yet.".to_string(),
        };
        TrainError::Diverged {
            what,
            value,
            step: state.step,
            epoch: state.epoch + 1,
            kept,
        }
    }

    fn finish_epoch(&self, t: &mut Trainer) -> Result<(), TrainError> {
        let (val_loss, val) = self.validate(t)?;
        let s = &mut t.state;
        let p = std::mem::take(&mut s.partial);
        let batches = p.batches.max(1) as f64;
        let is_act = self.config.arch == Arch::Act;
        let row = EpochMetrics {
            epoch: s.epoch + 1,
            step: s.step,
            train_loss: p.loss / batches,
            train_l1: is_act.then_some(p.l1 / batches),
            train_kld: is_act.then_some(p.kld / batches),
            val_loss,
            val,
            lr: self.config.optim.lr
                * schedule_factor(
                    &self.config.optim,
                    s.step.saturating_sub(1),
                    self.schedule_steps,
                ),
            samples_per_s: p.samples as f64 / p.seconds.max(1e-9),
            elapsed_s: s.elapsed_s + p.seconds,
        };
        s.elapsed_s += p.seconds;
        say(&self.progress, &epoch_line(&row, self.config.epochs));
        s.history.push(row.clone());
        s.epoch += 1;
        s.batch_in_epoch = 0;
        let metric = match self.config.validation.best_metric {
            BestMetric::ValL1 => row.val.map(|v| v.l1),
            BestMetric::ValLoss => row.val_loss,
        };
        let improved = metric
            .filter(|m| m.is_finite())
            .filter(|m| s.best.is_none_or(|b| *m < b.value));
        if let Some(value) = improved {
            s.best = Some(Best {
                value,
                epoch: row.epoch,
                step: row.step,
            });
        }
        let root = self.out.join(CHECKPOINTS_DIR);
        if improved.is_some() {
            self.save_policy(t, &root.join(BEST))?;
        }
        let every = self.config.checkpoint.every_epochs;
        if every > 0 && row.epoch.is_multiple_of(every) {
            self.save_policy(t, &root.join(format!("epoch-{:04}", row.epoch)))?;
        }
        self.save_last(t)?;
        let csv = self.out.join(METRICS_FILE);
        write_csv(&csv, &t.state.history).map_err(io_err(&csv))?;
        let title = format!(
            "zm-train {} on {}",
            self.config.arch, self.data.manifest.skill
        );
        let png = self.out.join(LOSS_PNG);
        write_loss_png(&png, &t.state.history, &title)
            .map_err(|message| TrainError::Io { path: png, message })?;
        Ok(())
    }
}
