//! [`run`]: one training run from start to end: the output folder checked, the data opened
//! (or the embedded default made), the trainer started or resumed, trained and summarized.

use std::path::PathBuf;
use std::time::Instant;

use indicatif::ProgressBar;
use zm_datasets::taxonomy::Skill;
use zm_model::checkpoint::NetworkConfig;
use zm_model::pretrained::TrunkWeights;

use super::error::io_err;
use super::plan::epoch_plan;
use super::progress::{announce_data, progress_bar, say};
use super::{RUN_CONFIG_FILE, RunConfig, RunOptions, SUMMARY_FILE, Session, TrainError};
use crate::checkpoint::{self as ckpt, CHECKPOINTS_DIR};
use crate::config::TrainConfig;
use crate::data::{self, BatchShape, FrameStore};
use crate::default_data::{self, DefaultData};
use crate::device;
use crate::policy::policy_config;
use crate::summary::RunSummary;
use zm_core::atomic::write_bytes;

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
    // Read before anything else is made, so a bad file costs no dataset build.
    let backbone = match (&config.backbone_weights, opts.resume) {
        (Some(path), false) => Some(TrunkWeights::read(path)?),
        _ => None,
    };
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
        // What the user named (a LeRobot dataset, not its import), so `--resume` compares and
        // reopens the same thing.
        data: match &opts.data {
            Some(given) if !embedded => given.clone(),
            _ => dir.clone(),
        },
        embedded_default: embedded,
        skill: opts.skill,
        device: opts.device,
    };
    let json = serde_json::to_vec_pretty(&run_config).map_err(|e| TrainError::Io {
        path: out.join(RUN_CONFIG_FILE),
        message: e.to_string(),
    })?;
    write_bytes(&out.join(RUN_CONFIG_FILE), &json).map_err(io_err(&out.join(RUN_CONFIG_FILE)))?;
    announce_data(&progress, &data, size);

    let policy = policy_config(&config, size);
    let horizon = match &policy {
        NetworkConfig::Act(c) => c.chunk_size,
        NetworkConfig::Diffusion(c) => c.horizon,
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
        backbone,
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
    write_bytes(&path, &json).map_err(io_err(&path))?;
    Ok(summary)
}

fn dataset_dir(
    config: &TrainConfig,
    opts: &RunOptions,
    progress: &ProgressBar,
) -> Result<(PathBuf, bool), TrainError> {
    if let Some(dir) = &opts.data {
        if zm_datasets::lerobot::is_lerobot_dataset(dir)
            && !dir.join(zm_datasets::format::MANIFEST_FILE).is_file()
        {
            let imported = super::lerobot_import::ensure(dir, &opts.out, progress)
                .map_err(data::DataError::from)?;
            return Ok((imported, false));
        }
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
