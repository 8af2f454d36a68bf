//! The training loop: a custom loop over burn's autodiff, AdamW and burnpack records, which is
//! the least code that gives exact resume (optimizer moments, schedule position, EMA and RNG
//! state), the project's checkpoint format and its metrics.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::Device;
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use zm_datasets::taxonomy::Skill;
use zm_model::checkpoint::{CheckpointMeta, ImageSize, Policy, PolicyConfig};
use zm_model::diffusion::{DiffusionPolicy, Ema};

use crate::checkpoint::{
    self as ckpt, BEST, Best, CHECKPOINTS_DIR, EpochSums, LAST, Resumable, STATE_VERSION,
    TrainState,
};
use crate::config::{Arch, BestMetric, TrainConfig};
use crate::data::batch::{BatchSource, SampleDraw, augment_seed};
use crate::data::{self, BatchShape, FrameStore, TrainData, loader};
use crate::default_data::{self, DefaultData};
use crate::device::{self, DeviceChoice};
use crate::fsutil::write_atomic;
use crate::metrics::{EpochMetrics, L1Report, L1Sums, write_csv};
use crate::optim::{adamw, clip_global_norm, learning_rates, schedule_factor};
use crate::plot::write_loss_png;
use crate::policy::{DeviceBatch, Net, policy_config};
use crate::summary::RunSummary;

/// The run's resolved configuration file in the output folder.
pub const RUN_CONFIG_FILE: &str = "config.json";
pub const METRICS_FILE: &str = "metrics.csv";
pub const LOSS_PNG: &str = "loss.png";
pub const SUMMARY_FILE: &str = "summary.json";

/// What the command line decides besides the config.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// A curated dataset; `None` = the embedded synthetic default.
    pub data: Option<PathBuf>,
    pub skill: Option<Skill>,
    pub out: PathBuf,
    pub device: DeviceChoice,
    pub resume: bool,
    /// Start over in an `out` that already holds a run.
    pub overwrite: bool,
    /// Clips of the embedded default dataset.
    pub default_clips: usize,
    /// `data` is the cached embedded default (a resumed run of it).
    pub data_is_embedded: bool,
    /// Draw a progress bar (otherwise one line per epoch).
    pub progress: bool,
}

/// `config.json` of the output folder: the resolved config and where the data came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    pub train: TrainConfig,
    /// The dataset trained on (the cached default when no `--data` was given).
    pub data: PathBuf,
    pub embedded_default: bool,
    pub skill: Option<Skill>,
    pub device: DeviceChoice,
}

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Device(#[from] device::DeviceError),
    #[error(transparent)]
    Data(#[from] data::DataError),
    #[error(transparent)]
    DefaultData(#[from] default_data::DefaultDataError),
    #[error(transparent)]
    Checkpoint(#[from] ckpt::CheckpointError),
    #[error("{}: {message}", path.display())]
    Io { path: PathBuf, message: String },
    #[error("{}: already holds a training run (pass --resume to continue it, or --overwrite to start over)", .0.display())]
    RunExists(PathBuf),
    #[error("{}: nothing to resume (no checkpoints/last); run without --resume first", .0.display())]
    NothingToResume(PathBuf),
    #[error("--resume: {0}")]
    ResumeMismatch(String),
    #[error("model: {0}")]
    Model(String),
    #[error("{what} became {value} at step {step} (epoch {epoch}); training stopped. {kept}")]
    Diverged {
        what: &'static str,
        value: f64,
        step: u64,
        epoch: usize,
        kept: String,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |e| TrainError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Reads the resolved config of the run in `out` (for `--resume`).
pub fn read_run_config(out: &Path) -> Result<RunConfig, TrainError> {
    let path = out.join(RUN_CONFIG_FILE);
    let text = std::fs::read_to_string(&path)
        .map_err(|_| TrainError::NothingToResume(out.to_path_buf()))?;
    serde_json::from_str(&text).map_err(|e| TrainError::Io {
        path,
        message: e.to_string(),
    })
}

/// Everything the loop works on.
struct Session<'a> {
    config: &'a TrainConfig,
    out: PathBuf,
    data: &'a TrainData,
    frames: &'a FrameStore,
    shape: BatchShape,
    base: Device,
    train_device: Device,
    policy: PolicyConfig,
    /// Where the run stops (`max_steps` may stop it early).
    total_steps: u64,
    /// Steps of all epochs: what the learning-rate schedule spans.
    schedule_steps: u64,
    steps_per_epoch: usize,
    progress: ProgressBar,
}

/// Trains per `config` and `opts`; returns the summary (also printed by the binary).
pub fn run(config: TrainConfig, opts: &RunOptions) -> Result<RunSummary, TrainError> {
    let started = Instant::now();
    let out = opts.out.clone();
    let ckpt_root = out.join(CHECKPOINTS_DIR);
    let last = ckpt::last_dir(&out)?;
    match (&last, opts.resume, opts.overwrite) {
        (None, true, _) => return Err(TrainError::NothingToResume(out)),
        (Some(_), false, false) => return Err(TrainError::RunExists(out)),
        (Some(_), false, true) => {
            std::fs::remove_dir_all(&ckpt_root).map_err(io_err(&ckpt_root))?
        }
        _ => {}
    }
    config.validate()?;
    let base = device::open(opts.device)?;
    let train_device = base.clone().autodiff();
    std::fs::create_dir_all(&out).map_err(io_err(&out))?;

    let progress = progress_bar(opts.progress);
    let (dir, embedded) = dataset_dir(&config, opts, &progress)?;
    if !dir.join(zm_datasets::format::MANIFEST_FILE).is_file() {
        return Err(data::DataError::Missing(dir).into());
    }
    let manifest = zm_datasets::format::Manifest::read(&dir).map_err(data::DataError::from)?;
    let size = config
        .image_size
        .map(|[w, h]| (w, h))
        .unwrap_or((manifest.image_width, manifest.image_height));
    let frames = FrameStore::new(size, config.loader.cache_mb << 20);
    progress.set_message("checking frames");
    let data = data::open(&dir, &config, opts.skill, &frames)?;
    let run_config = RunConfig {
        train: config.clone(),
        data: dir.clone(),
        embedded_default: embedded,
        skill: opts.skill,
        device: opts.device,
    };
    let json = serde_json::to_vec_pretty(&run_config).map_err(|e| TrainError::Io {
        path: out.join(RUN_CONFIG_FILE),
        message: e.to_string(),
    })?;
    write_atomic(&out.join(RUN_CONFIG_FILE), &json).map_err(io_err(&out.join(RUN_CONFIG_FILE)))?;
    announce_data(&progress, &data, size);

    let policy = policy_config(&config, size);
    let horizon = match &policy {
        PolicyConfig::Act(c) => c.chunk_size,
        PolicyConfig::Diffusion(c) => c.horizon,
    };
    let shape = BatchShape {
        image: size,
        horizon,
        chunk: data.manifest.chunk,
    };
    let steps_per_epoch = epoch_plan(&data.train, config.batch_size, config.seed, 0).len();
    let planned = steps_per_epoch as u64 * config.epochs as u64;
    let total_steps = config.max_steps.map_or(planned, |m| m.min(planned));
    let session = Session {
        config: &config,
        out: out.clone(),
        data: &data,
        frames: &frames,
        shape,
        base,
        train_device,
        policy,
        total_steps,
        schedule_steps: planned,
        steps_per_epoch,
        progress,
    };
    let mut trainer = match last {
        Some(dir) if opts.resume => session.resume(&dir)?,
        _ => session.fresh()?,
    };
    session.announce_model(&trainer);
    session.train(&mut trainer)?;
    let final_val = match trainer.state.history.last() {
        Some(row) if row.step == trainer.state.step => row.val,
        _ => session.validate(&trainer)?.1,
    };
    session.progress.finish_and_clear();
    let summary = session.summarize(
        &trainer,
        final_val,
        embedded,
        started.elapsed().as_secs_f64(),
    );
    let path = out.join(SUMMARY_FILE);
    let json = serde_json::to_vec_pretty(&summary).map_err(|e| TrainError::Io {
        path: path.clone(),
        message: e.to_string(),
    })?;
    write_atomic(&path, &json).map_err(io_err(&path))?;
    Ok(summary)
}

fn progress_bar(visible: bool) -> ProgressBar {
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
fn say(bar: &ProgressBar, line: &str) {
    bar.suspend(|| eprintln!("{line}"));
}

fn dataset_dir(
    config: &TrainConfig,
    opts: &RunOptions,
    progress: &ProgressBar,
) -> Result<(PathBuf, bool), TrainError> {
    if let Some(dir) = &opts.data {
        return Ok((dir.clone(), opts.data_is_embedded));
    }
    let image_size = config
        .image_size
        .map(|[w, h]| (w, h))
        .unwrap_or(zm_datasets::format::DEFAULT_IMAGE_SIZE);
    let spec = DefaultData {
        skill: opts.skill.unwrap_or(Skill::SlideOpening),
        clips: opts.default_clips,
        seed: config.seed,
        image_size,
    };
    let cached = spec.cache_dir(&opts.out).join("dataset").is_dir();
    if !cached {
        say(
            progress,
            &format!(
                "no --data: making the embedded default ({} synthetic {} clips, seed {}, {}×{}) in {}",
                spec.clips,
                spec.skill,
                spec.seed,
                image_size.0,
                image_size.1,
                spec.cache_dir(&opts.out).display()
            ),
        );
    }
    Ok((default_data::ensure(&opts.out, &spec, progress)?, true))
}

fn announce_data(bar: &ProgressBar, data: &TrainData, (w, h): (u32, u32)) {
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

/// The shuffled batches of epoch `epoch`: a seeded permutation of the training rows, cut into
/// batches (a trailing partial batch is dropped unless it is the only one).
pub fn epoch_plan(
    train: &[usize],
    batch_size: usize,
    seed: u64,
    epoch: usize,
) -> Vec<Vec<SampleDraw>> {
    let mut order = train.to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0E90_C45E);
    rng.set_stream(epoch as u64);
    order.shuffle(&mut rng);
    let mut batches: Vec<Vec<SampleDraw>> = order
        .chunks(batch_size)
        .enumerate()
        .map(|(b, rows)| {
            rows.iter()
                .enumerate()
                .map(|(i, &row)| SampleDraw {
                    row,
                    augment_seed: Some(augment_seed(seed, epoch, b * batch_size + i)),
                })
                .collect()
        })
        .collect();
    if batches.len() > 1 && batches.last().is_some_and(|b| b.len() < batch_size) {
        batches.pop();
    }
    batches
}

/// The random generator of optimizer step `step` (CVAE ε, diffusion noise and timesteps).
fn step_rng(seed: u64, step: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x57E9_0000);
    rng.set_stream(step);
    rng
}

/// The device seed of step `step` (dropout draws), one per step so a resume replays it.
fn device_seed(seed: u64, step: u64) -> u64 {
    let mut z = seed.wrapping_add(step.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The mutable side of a run.
pub(crate) struct Trainer {
    /// Always `Some` between steps; taken for the instant the optimizer owns the network.
    net: Option<Net>,
    optimizer: ModuleOptimizer,
    ema: Option<Ema<DiffusionPolicy>>,
    pub(crate) state: TrainState,
    last_save: Instant,
}

impl Session<'_> {
    fn fresh(&self) -> Result<Trainer, TrainError> {
        self.base.seed(self.config.seed);
        let net = self
            .maybe_freeze(Net::new(&self.policy, &self.train_device).map_err(TrainError::Model)?);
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
        })
    }

    fn resume(&self, dir: &Path) -> Result<Trainer, TrainError> {
        let r = ckpt::load(
            dir,
            &self.train_device,
            adamw(&self.config.optim),
            self.config.ema,
        )?;
        if r.meta.policy != self.policy {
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
        Ok(Trainer {
            net: Some(self.maybe_freeze(r.net)),
            optimizer: r.optimizer,
            ema: r.ema,
            state: r.state,
            last_save: Instant::now(),
        })
    }

    fn frozen_backbone(&self) -> bool {
        self.config.optim.backbone_lr == Some(0.0)
    }

    fn maybe_freeze(&self, net: Net) -> Net {
        if self.frozen_backbone() {
            net.freeze_backbone()
        } else {
            net
        }
    }

    fn announce_model(&self, t: &Trainer) {
        let c = self.config;
        let what = match &self.policy {
            PolicyConfig::Act(a) => format!(
                "ACT d{} ffn{} heads{} enc{} vae{} latent{}",
                a.dim_model,
                a.dim_feedforward,
                a.n_heads,
                a.n_encoder_layers,
                a.n_vae_encoder_layers,
                a.latent_dim
            ),
            PolicyConfig::Diffusion(d) => format!(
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

    fn base_name(&self) -> String {
        format!("{:?}", self.base)
    }

    fn train(&self, t: &mut Trainer) -> Result<(), TrainError> {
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

    /// The network validation and checkpoints use: the EMA for DP, the weights for ACT.
    fn eval_net(&self, t: &Trainer) -> Result<Net, TrainError> {
        match (&t.net, &t.ema) {
            (Some(Net::Diffusion(_)), Some(ema)) => Ok(Net::Diffusion(ema.shadow().clone())),
            (Some(net), _) => Ok(net.valid()),
            (None, _) => Err(TrainError::Model("internal: the network is missing".into())),
        }
    }

    fn meta(&self, t: &Trainer) -> CheckpointMeta {
        let (w, h) = self.shape.image;
        let mut metadata = std::collections::BTreeMap::new();
        let s = &t.state;
        metadata.insert("skill".into(), serde_json::json!(self.data.manifest.skill));
        metadata.insert(
            "dataset".into(),
            serde_json::json!(self.data.root.display().to_string()),
        );
        metadata.insert("epoch".into(), serde_json::json!(s.history.len()));
        metadata.insert("step".into(), serde_json::json!(s.step));
        metadata.insert("seed".into(), serde_json::json!(self.config.seed));
        metadata.insert("chunk".into(), serde_json::json!(self.data.manifest.chunk));
        metadata.insert(
            "image_normalization".into(),
            serde_json::json!("rgb/255 then ImageNet mean/std"),
        );
        metadata.insert(
            "tool".into(),
            serde_json::json!(concat!("zm-train ", env!("CARGO_PKG_VERSION"))),
        );
        if let Some(v) = s.history.last().and_then(|r| r.val) {
            metadata.insert("val_l1".into(), serde_json::json!(v.l1));
        }
        CheckpointMeta {
            format_version: zm_model::checkpoint::FORMAT_VERSION,
            policy: self.policy.clone(),
            action_representation: self.data.manifest.action_repr,
            normalization: self.data.normalizer.normalization(),
            image_size: ImageSize {
                height: h as usize,
                width: w as usize,
            },
            metadata,
        }
    }

    fn save_policy(&self, t: &Trainer, dir: &Path) -> Result<(), TrainError> {
        let policy = self.eval_net(t)?.into_policy();
        ckpt::save(dir, &self.meta(t), &policy, None)?;
        Ok(())
    }

    fn save_last(&self, t: &mut Trainer) -> Result<(), TrainError> {
        let policy = self.eval_net(t)?.into_policy();
        let raw = match &t.net {
            Some(Net::Diffusion(m)) => Some(m),
            _ => None,
        };
        let dir = self.out.join(CHECKPOINTS_DIR).join(LAST);
        ckpt::save(
            &dir,
            &self.meta(t),
            &policy,
            Some(Resumable {
                state: &t.state,
                optimizer: &t.optimizer,
                raw,
            }),
        )?;
        t.last_save = Instant::now();
        Ok(())
    }

    /// The validation loss (same objective, fixed randomness, no dropout or augmentation) and
    /// the policy's L1 in the original action space against the zero-motion baseline.
    fn validate(&self, t: &Trainer) -> Result<(Option<f64>, Option<L1Report>), TrainError> {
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

fn epoch_line(row: &EpochMetrics, epochs: usize) -> String {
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

impl Net {
    pub fn into_policy(self) -> Policy {
        match self {
            Net::Act(m) => Policy::Act(Box::new(m)),
            Net::Diffusion(m) => Policy::Diffusion(Box::new(m)),
        }
    }
}

impl Session<'_> {
    fn summarize(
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
