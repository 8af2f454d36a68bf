//! `zm-train`: train a ZeroMimic post-grasp skill policy.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use zm_datasets::taxonomy::Skill;
use zm_train::bench::{BenchPreset, bench_step};
use zm_train::config::{Arch, TrainConfig};
use zm_train::device::{self, DeviceChoice};
use zm_train::train::{RunOptions, read_run_config, run};

#[derive(Parser, Debug)]
#[command(
    name = "zm-train",
    version,
    about = "Train a ZeroMimic post-grasp skill policy (ACT or Diffusion Policy) on a curated wrist dataset",
    long_about = "Train a ZeroMimic post-grasp skill policy (ACT or Diffusion Policy) on a curated wrist dataset.\n\n\
        With --data, the paper's settings are the defaults (full-size networks at the dataset's frame size, 1000 epochs).\n\
        Without --data, it trains on an embedded default: synthetic slide-opening clips made and curated on the fly\n\
        (deterministic in --seed, cached under --out) with a small preset (128×72 images, small networks) that trains\n\
        on a 2-core CPU in minutes. Settings layer as: preset < --config file < flags."
)]
struct Cli {
    /// Policy architecture.
    #[arg(long, value_enum, default_value = "act")]
    arch: ArchArg,
    /// A curated dataset (made by `zm-data curate`), or a LeRobot v3.0 dataset made by
    /// `zm-data export-lerobot` (imported once into OUT/lerobot-import). Default: the embedded
    /// synthetic dataset.
    #[arg(long)]
    data: Option<PathBuf>,
    /// Skill: checked against the dataset with --data; chooses the synthetic skill without it
    /// (slide_opening, slide_closing, hinge_opening, hinge_closing, pouring, picking, placing,
    /// cutting, stirring). Default: slide_opening.
    #[arg(long)]
    skill: Option<Skill>,
    /// Output folder: checkpoints/{last,best,epoch-N}, metrics.csv, loss.png, config.json, summary.json.
    /// Default: out/train/<arch>.
    #[arg(long)]
    out: Option<PathBuf>,
    /// A TOML (or .json) file merged over the preset, key by key (see config.json of a run for every key).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Where to train: cpu (burn flex), wgpu or cuda (need the binary's `wgpu` / `cuda` feature).
    #[arg(long, default_value = "cpu")]
    device: DeviceChoice,
    /// Epochs (paper: 1000; embedded default: 8). With --resume, extends or shortens the run.
    #[arg(long)]
    epochs: Option<usize>,
    /// Batch size (paper: 8 for ACT, 64 for DP; embedded default: 16).
    #[arg(long)]
    batch_size: Option<usize>,
    /// Seed of every random draw (initialization, split, shuffling, augmentation, noise, dropout). Default: 0.
    #[arg(long)]
    seed: Option<u64>,
    /// ResNet-18 ImageNet weights to start the trunk(s) from: torchvision's
    /// resnet18-f37072fd.pth or a timm / Hugging Face model.safetensors. ACT takes the
    /// BatchNorm statistics too; DP's GroupNorm trunk takes the convolutions only. The
    /// checkpoints record the file's name and SHA-256.
    #[arg(long, value_name = "FILE")]
    backbone_weights: Option<PathBuf>,
    /// Continue the run in --out from checkpoints/last (optimizer, schedule, EMA and RNG state).
    #[arg(long)]
    resume: bool,
    /// Start over in an --out that already holds a run.
    #[arg(long)]
    overwrite: bool,
    /// Stop after this many optimizer steps in total (smoke tests).
    #[arg(long)]
    max_steps: Option<u64>,
    /// Clips of the embedded synthetic dataset.
    #[arg(long, default_value_t = 40)]
    clips: usize,
    /// No progress bar; one line per epoch.
    #[arg(long)]
    no_progress: bool,
    /// Instead of training: time real training steps at the ZeroMimic size (2 images 256×456) on
    /// random data and print median ms and peak RSS as JSON. Batch: --batch-size (default 8 ACT, 4 DP).
    #[arg(long)]
    bench_step: bool,
    /// Timed steps of --bench-step (after one warm-up step).
    #[arg(long, default_value_t = 5)]
    bench_steps: usize,
    /// Network of --bench-step: peer (what torch_ref.py builds) or zeromimic (DP with one encoder per camera).
    #[arg(long, default_value = "peer")]
    bench_preset: BenchPreset,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum ArchArg {
    Act,
    Diffusion,
}

impl From<ArchArg> for Arch {
    fn from(a: ArchArg) -> Self {
        match a {
            ArchArg::Act => Arch::Act,
            ArchArg::Diffusion => Arch::Diffusion,
        }
    }
}

fn main() {
    zm_train::allocator::keep_freed_memory();
    let cli = Cli::parse();
    // A forced ISA the CPU lacks (`ZM_ISA`) is refused here, before any kernel runs.
    if let Err(e) = zm_sgemm::init_isa() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
    if let Err(e) = dispatch(&cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn dispatch(cli: &Cli) -> Result<()> {
    let arch = Arch::from(cli.arch);
    if cli.bench_step {
        let base = device::open(cli.device)?;
        let batch = cli.batch_size.unwrap_or(match arch {
            Arch::Act => 8,
            Arch::Diffusion => 4,
        });
        let result = bench_step(arch, cli.bench_preset, batch, cli.bench_steps.max(1), &base)
            .map_err(anyhow::Error::msg)?;
        println!("{}", serde_json::to_string(&result)?);
        return Ok(());
    }
    let out = cli
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/train").join(arch.name()));
    let (config, data, data_is_embedded) = if cli.resume {
        resumed_config(cli, arch, &out)?
    } else {
        (fresh_config(cli, arch, true)?, cli.data.clone(), false)
    };
    let opts = RunOptions {
        data,
        skill: cli.skill,
        out,
        device: cli.device,
        resume: cli.resume,
        overwrite: cli.overwrite,
        default_clips: cli.clips,
        data_is_embedded,
        progress: !cli.no_progress,
    };
    let summary = run(config, &opts)?;
    println!("{summary}");
    Ok(())
}

/// Preset (paper with --data, small without) < --config < flags.
fn fresh_config(cli: &Cli, arch: Arch, announce: bool) -> Result<TrainConfig> {
    let (mut config, preset) = match cli.data {
        Some(_) => (
            TrainConfig::paper(arch),
            "paper (full-size networks, dataset frame size)",
        ),
        None => (TrainConfig::small(arch), "small, for the embedded default"),
    };
    if let Some(file) = &cli.config {
        config = config.with_file(file)?;
    }
    if let Some(e) = cli.epochs {
        config.epochs = e;
    }
    if let Some(b) = cli.batch_size {
        config.batch_size = b;
    }
    if let Some(s) = cli.seed {
        config.seed = s;
    }
    if cli.max_steps.is_some() {
        config.max_steps = cli.max_steps;
    }
    if cli.backbone_weights.is_some() {
        config.backbone_weights = cli.backbone_weights.clone();
    }
    config.arch = arch;
    let size = config
        .image_size
        .map(|[w, h]| format!("{w}×{h}"))
        .unwrap_or_else(|| "dataset size".into());
    if announce {
        eprintln!(
            "preset: {preset}{}: {arch}, images {size}, {} epochs, batch {}, seed {}",
            if cli.config.is_some() {
                " + --config"
            } else {
                ""
            },
            config.epochs,
            config.batch_size,
            config.seed
        );
    }
    Ok(config)
}

/// The saved config of the run in `out`; only --epochs and --max-steps may change it.
fn resumed_config(
    cli: &Cli,
    arch: Arch,
    out: &std::path::Path,
) -> Result<(TrainConfig, Option<PathBuf>, bool)> {
    let saved = read_run_config(out).with_context(|| format!("--resume {}", out.display()))?;
    let mut config = saved.train;
    if config.arch != arch {
        bail!(
            "--resume: the run in {} trains {}, not {arch}",
            out.display(),
            config.arch
        );
    }
    let changed = |what: &str, differs: bool| {
        if differs {
            Err(anyhow::anyhow!(
                "--resume: {what} cannot change in a resumed run"
            ))
        } else {
            Ok(())
        }
    };
    changed(
        "--batch-size",
        cli.batch_size.is_some_and(|b| b != config.batch_size),
    )?;
    changed("--seed", cli.seed.is_some_and(|s| s != config.seed))?;
    changed(
        "--backbone-weights",
        cli.backbone_weights.is_some() && cli.backbone_weights != config.backbone_weights,
    )?;
    if cli.config.is_some() {
        // Accepted when it resolves to the run's own settings (epochs and max_steps aside).
        let mut given = fresh_config(cli, arch, false)?;
        given.epochs = config.epochs;
        given.max_steps = config.max_steps;
        // Checked on its own below, so that message names the flag.
        given.backbone_weights.clone_from(&config.backbone_weights);
        changed("--config", given != config)?;
    }
    changed(
        "--data",
        cli.data.as_ref().is_some_and(|d| *d != saved.data),
    )?;
    if let Some(e) = cli.epochs {
        config.epochs = e;
    }
    // A step limit belongs to one invocation, not to the run.
    config.max_steps = cli.max_steps;
    eprintln!(
        "resume: {} with its saved config ({} epochs)",
        out.display(),
        config.epochs
    );
    Ok((config, Some(saved.data), saved.embedded_default))
}
