//! `zm-infer bench`.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use zm_infer::bench::{BenchSize, bench_network, random_network};
use zm_infer::checkpoint::load_network;
use zm_infer::{Arch, InferError, Network};
use zm_model::checkpoint::{
    CheckpointMeta, FORMAT_VERSION, ImageSize, NetworkConfig, save_act, save_diffusion,
};

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ArchArg {
    Act,
    Diffusion,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SizeArg {
    /// The paper's setting.
    Zeromimic,
    /// torch_ref.py's full size (DP: LeRobot defaults, one shared ResNet).
    Lerobot,
    /// torch_ref.py --small.
    Small,
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Checkpoint directory (either format).
    #[arg(long, conflicts_with = "arch", required_unless_present = "arch")]
    checkpoint: Option<PathBuf>,
    /// Random weights of this network instead of a checkpoint.
    #[arg(long, value_enum)]
    arch: Option<ArchArg>,
    /// Size of the random network.
    #[arg(long, value_enum, default_value = "zeromimic", requires = "arch")]
    size: SizeArg,
    /// Timed runs.
    #[arg(long, default_value_t = 20)]
    runs: usize,
    /// Untimed runs first.
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// With --arch: also save the random network as a project checkpoint here (identity
    /// statistics, relT+relO), e.g. to bake it into `zm-infer-embedded`.
    #[arg(long, requires = "arch")]
    save: Option<PathBuf>,
    /// Run burn's own modules only (no folded fast trunk): the before/after reference.
    #[arg(long)]
    reference: bool,
    /// Print the report as JSON (otherwise a summary).
    #[arg(long)]
    json: bool,
    /// Where the network runs: cpu (burn flex), wgpu or cuda (need the binary's feature).
    #[arg(long, default_value = "cpu")]
    device: zm_model::device::DeviceChoice,
}

pub fn run(args: BenchArgs) -> Result<(), InferError> {
    if args.runs == 0 {
        return Err(InferError::Usage("--runs must be at least 1".into()));
    }
    let device = zm_model::device::open(args.device)?;
    let (network, image_hw, source) = match (&args.checkpoint, args.arch) {
        (Some(dir), _) => {
            let loaded = load_network(dir, &device)?;
            (loaded.network, loaded.image_hw, dir.display().to_string())
        }
        (None, Some(arch)) => {
            let arch = match arch {
                ArchArg::Act => Arch::Act,
                ArchArg::Diffusion => Arch::Diffusion,
            };
            let size = match args.size {
                SizeArg::Zeromimic => BenchSize::Zeromimic,
                SizeArg::Lerobot => BenchSize::Lerobot,
                SizeArg::Small => BenchSize::Small,
            };
            let network = random_network(arch, size, &device)?;
            let hw = network.required_image_hw().unwrap_or([256, 456]);
            let name = format!("random {:?}", args.size).to_lowercase();
            if let Some(dir) = &args.save {
                save_random(&network, hw, dir)?;
            }
            (network, hw, name)
        }
        (None, None) => return Err(InferError::Usage("give --checkpoint or --arch".into())),
    };
    let (network, source) = if args.reference {
        (
            network.into_reference(),
            format!("{source} (burn modules only)"),
        )
    } else {
        (network, source)
    };
    let report = bench_network(network, image_hw, source, args.warmup, args.runs)?;
    if args.json {
        let text =
            serde_json::to_string_pretty(&report).map_err(|e| InferError::Usage(e.to_string()))?;
        println!("{text}");
    } else {
        println!(
            "{} ({}, {} params, {}×{} images): network median {:.1} ms p90 {:.1} ms; \
             predict median {:.1} ms p90 {:.1} ms; peak RSS {:.0} MiB; {} threads; load {:.1}→{:.1}",
            report.arch.name(),
            report.source,
            report.params,
            image_hw[0],
            image_hw[1],
            report.network.median_ms,
            report.network.p90_ms,
            report.predict.median_ms,
            report.predict.p90_ms,
            report.peak_rss_mib,
            report.backend.threads,
            report.load_average[0],
            report.load_average[1],
        );
        println!(
            "deploy path: {}; kernels' ISA: {}",
            report.deploy_path, report.backend.isa
        );
        let floor = &report.memory_floor;
        println!(
            "memory floor: {:.1} ms ({:.2} GB of weights per prediction at {:.1} GB/s read \
             bandwidth); the network ran at {:.2}× the floor",
            floor.floor_ms,
            floor.bytes_per_prediction / 1e9,
            floor.bandwidth_gb_s,
            floor.times_floor
        );
    }
    Ok(())
}

fn save_random(
    network: &Network,
    [height, width]: [usize; 2],
    dir: &Path,
) -> Result<(), InferError> {
    let meta = |network| CheckpointMeta {
        format_version: FORMAT_VERSION,
        network,
        action_representation: Default::default(),
        normalization: Default::default(),
        image_size: ImageSize { height, width },
        metadata: Default::default(),
    };
    match network {
        Network::Act(m) => save_act(dir, &meta(NetworkConfig::Act(m.config().clone())), m),
        Network::Diffusion(m) => {
            save_diffusion(dir, &meta(NetworkConfig::Diffusion(m.config().clone())), m)
        }
    }?;
    eprintln!("saved the random network to {}", dir.display());
    Ok(())
}
