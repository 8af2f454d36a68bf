//! `zm-infer bench`: batch-1 latency of the network (what `torch_ref.py` times: inputs already
//! on the device, output read back) and of the whole `Policy::predict` (images → chunk), median
//! and p90 after warm-up, plus the process's peak RSS and what it ran on.

use std::time::Instant;

use burn::module::Module;
use burn::tensor::Device;
use image::{Rgb, RgbImage};
use nalgebra::{Translation3, UnitQuaternion};
use serde::Serialize;
use zm_core::action::ActionRepr;
use zm_core::pose::Pose;
use zm_model::act::{Act, ActConfig};
use zm_model::checkpoint::Normalization;
use zm_model::diffusion::{DiffusionConfig, DiffusionPolicy};
use zm_model::fill::{signed_values, unit_values};

use crate::bandwidth::{MemoryFloor, read_bandwidth_gb_s};
use crate::checkpoint::{Arch, CheckpointFormat, project_camera_keys};
use crate::error::InferError;
use crate::network::{Network, NormalizedInput, host_tensor};
use crate::policy::{LoadOptions, Policy, PolicyInfo};
use crate::preprocess::ImageNormalization;

/// Network sizes for a random-weight benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BenchSize {
    /// The paper's setting (ACT 51.6 M parameters; DP with one ResNet per camera).
    Zeromimic,
    /// What `torch_ref.py` builds at full size (ACT: as `zeromimic`; DP: LeRobot's defaults
    /// with one shared ResNet, 263 M parameters) — the size of the peer's measured figures.
    Lerobot,
    /// `torch_ref.py --small`.
    Small,
}

/// A random-weight network of `arch` at `size` (images of 256 × 456, the EPIC frame).
pub fn random_network(arch: Arch, size: BenchSize, device: &Device) -> Result<Network, InferError> {
    let model_err = |e: String| InferError::Usage(format!("model config: {e}"));
    Ok(match arch {
        Arch::Act => {
            let config = match size {
                BenchSize::Small => ActConfig::small(),
                BenchSize::Zeromimic | BenchSize::Lerobot => ActConfig::default(),
            };
            Network::act(Act::new(&config, device).map_err(|e| model_err(e.to_string()))?)
        }
        Arch::Diffusion => {
            let config = match size {
                BenchSize::Small => DiffusionConfig::small(),
                BenchSize::Zeromimic => DiffusionConfig::zeromimic(),
                BenchSize::Lerobot => DiffusionConfig::lerobot_reference(),
            };
            Network::Diffusion(Box::new(
                DiffusionPolicy::new(config, device).map_err(|e| model_err(e.to_string()))?,
            ))
        }
    })
}

/// Median, p90 and extremes of a set of timings, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Timing {
    /// Median.
    pub median_ms: f64,
    /// 90th percentile (nearest rank).
    pub p90_ms: f64,
    /// Fastest run.
    pub min_ms: f64,
    /// Slowest run.
    pub max_ms: f64,
}

impl Timing {
    /// Of `samples` (ms); all zero for none.
    pub fn of(samples: &[f64]) -> Self {
        let mut s = samples.to_vec();
        s.sort_by(f64::total_cmp);
        let rank = |q: f64| {
            let i = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len().max(1)) - 1;
            s.get(i).copied().unwrap_or(0.0)
        };
        let median = match s.len() {
            0 => 0.0,
            n if n % 2 == 1 => s[n / 2],
            n => (s[n / 2 - 1] + s[n / 2]) / 2.0,
        };
        Self {
            median_ms: median,
            p90_ms: rank(0.9),
            min_ms: s.first().copied().unwrap_or(0.0),
            max_ms: s.last().copied().unwrap_or(0.0),
        }
    }
}

/// What a benchmark measured.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// `act` or `diffusion`.
    pub arch: Arch,
    /// The checkpoint directory, or `random <size>`.
    pub source: String,
    /// Parameters of the network.
    pub params: usize,
    /// `[H, W]` of each of the two images.
    pub image_hw: [usize; 2],
    /// DP: denoising steps per prediction.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub denoising_steps: Option<usize>,
    /// Always 1.
    pub batch: usize,
    /// Untimed runs first.
    pub warmup: usize,
    /// Timed runs.
    pub runs: usize,
    /// The network on normalized device tensors, output read back (as `torch_ref.py`).
    pub network: Timing,
    /// `Policy::predict`: two `RgbImage`s + a pose → decoded chunk.
    pub predict: Timing,
    /// Peak resident set of the process (`VmHWM`), MiB.
    pub peak_rss_mib: f64,
    /// Backend and build facts.
    pub backend: Backend,
    /// Which of the network's parts left burn's modules for the deploy path's own kernels.
    pub deploy_path: String,
    /// The weights one prediction streams over the measured read bandwidth, and how close
    /// the network's median came to that floor.
    pub memory_floor: MemoryFloor,
    /// `/proc/loadavg` 1-minute load before and after (a loaded machine slows every figure).
    pub load_average: [f64; 2],
}

/// What the numbers ran on.
#[derive(Debug, Clone, Serialize)]
pub struct Backend {
    /// `burn flex (CPU)`.
    pub name: String,
    /// Rayon worker threads.
    pub threads: usize,
    /// `release` or `debug`.
    pub profile: String,
    /// CPU model.
    pub cpu: String,
    /// The ISA the owned kernels ran on (`avx512`, `avx2`, `neon`, `scalar`; `ZM_ISA` forces
    /// one).
    pub isa: String,
}

/// Benchmark `network` (with `[H, W]` images) for `runs` timed calls after `warmup`.
pub fn bench_network(
    network: Network,
    image_hw: [usize; 2],
    source: String,
    warmup: usize,
    runs: usize,
) -> Result<BenchReport, InferError> {
    let device = network.device();
    let load_before = load_average();
    let arch = network.arch();
    let params = match &network {
        Network::Act(m) => m.num_params(),
        Network::Diffusion(m) => m.num_params(),
    };
    let denoising_steps = match &network {
        Network::Act(_) => None,
        Network::Diffusion(m) => Some(m.sampler().timesteps().len()),
    };
    let deploy_path = deploy_path(&network);
    let streamed = streamed_bytes(&network);
    let [h, w] = image_hw;
    let steps = network.n_obs_steps();
    let input = || NormalizedInput {
        state: Some(host_tensor(
            signed_values("bench.state", steps * network.state_dim()),
            [1, steps, network.state_dim()],
            &device,
        )),
        images: host_tensor(
            unit_values("bench.images", steps * 2 * 3 * h * w),
            [1, steps, 2, 3, h, w],
            &device,
        ),
        noise: None,
        seed: 0,
    };
    let network_times = time(warmup, runs, || {
        let out = network.forward(input())?;
        out.into_data()
            .try_into_vec::<f32>()
            .map(drop)
            .map_err(|e| InferError::Usage(format!("{e:?}")))
    })?;
    let network_timing = Timing::of(&network_times);
    let policy = bench_policy(network, image_hw, device.clone())?;
    let (current, goal, pose) = bench_frames(image_hw);
    let predict_times = time(warmup, runs, || {
        policy.predict(&current, &goal, &pose).map(drop)
    })?;
    // Read before the bandwidth probe, whose buffer (twice the last-level cache) would
    // otherwise be the process's peak.
    let peak_rss = peak_rss_mib().unwrap_or(f64::NAN);
    let bandwidth = read_bandwidth_gb_s();
    Ok(BenchReport {
        arch,
        source,
        params,
        image_hw,
        denoising_steps,
        batch: 1,
        warmup,
        runs,
        network: network_timing,
        predict: Timing::of(&predict_times),
        peak_rss_mib: peak_rss,
        backend: backend(&device),
        deploy_path,
        memory_floor: MemoryFloor::new(streamed, bandwidth, network_timing.median_ms),
        load_average: [load_before, load_average()],
    })
}

/// Weight bytes one batch-1 prediction reads: ACT each parameter once; DP its image encoders
/// once and its U-Net once per denoising step.
fn streamed_bytes(network: &Network) -> f64 {
    let bytes = |params: usize| params as f64 * std::mem::size_of::<f32>() as f64;
    match network {
        Network::Act(m) => bytes(m.num_params()),
        Network::Diffusion(m) => {
            let encoders: usize = m.rgb_encoders.iter().map(Module::num_params).sum();
            let steps = m.sampler().timesteps().len();
            bytes(encoders) + bytes(m.unet.num_params()) * steps as f64
        }
    }
}

fn time(
    warmup: usize,
    runs: usize,
    mut f: impl FnMut() -> Result<(), InferError>,
) -> Result<Vec<f64>, InferError> {
    for _ in 0..warmup {
        f()?;
    }
    (0..runs)
        .map(|_| {
            let start = Instant::now();
            f()?;
            Ok(start.elapsed().as_secs_f64() * 1e3)
        })
        .collect()
}

/// A policy around a random network: identity statistics, ImageNet images.
fn bench_policy(
    network: Network,
    [h, w]: [usize; 2],
    device: Device,
) -> Result<Policy, InferError> {
    let info = PolicyInfo {
        arch: network.arch(),
        format: CheckpointFormat::Project,
        representation: ActionRepr::default(),
        normalization: Normalization::default(),
        image_normalization: vec![ImageNormalization::ImageNet; 2],
        image_size: (w as u32, h as u32),
        camera_keys: project_camera_keys(2),
        chunk_len: network.executed_steps().1,
    };
    Policy::from_network(network, device, info, &LoadOptions::default())
}

fn bench_frames([h, w]: [usize; 2]) -> (RgbImage, RgbImage, Pose) {
    let frame = |k: u32| {
        RgbImage::from_fn(w as u32, h as u32, |x, y| {
            Rgb([(x * 3 + k) as u8, (y * 5) as u8, ((x ^ y) + k) as u8])
        })
    };
    let pose = Pose::from_parts(
        Translation3::new(0.05, -0.02, 0.45),
        UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
    );
    (frame(1), frame(2), pose)
}

/// `VmHWM` of this process, MiB (Linux).
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

fn load_average() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
}

fn deploy_path(network: &Network) -> String {
    let Network::Act(act) = network else {
        return "burn modules".into();
    };
    let mut parts = Vec::new();
    if act.is_fast() {
        parts.push(if zm_sgemm::packed_available() {
            "folded channels-last trunk (3×3 stride-1 by Winograd F(2×2, 3×3))"
        } else {
            "folded channels-last trunk"
        });
    }
    if act.has_fast_transformer() {
        parts.push("packed transformer");
    }
    match (parts.is_empty(), zm_sgemm::packed_available()) {
        (true, _) => "burn modules".into(),
        (false, true) => format!(
            "{} on zm-sgemm ({})",
            parts.join(" + "),
            zm_sgemm::active_isa()
        ),
        (false, false) => format!("{} on the gemm crate", parts.join(" + ")),
    }
}

fn backend(device: &Device) -> Backend {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown".into());
    Backend {
        // The workspace's one burn feature set: flex with simd, rayon and the run-time chosen
        // AVX-512 gemm kernels (x86-v4); or the GPU device the network was loaded on.
        name: if zm_model::ops::on_flex(device) {
            "burn flex (CPU: simd, rayon, x86-v4)".into()
        } else {
            format!("burn {device:?}")
        },
        threads: rayon::current_num_threads(),
        profile: if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        }
        .into(),
        cpu,
        isa: zm_sgemm::active_isa().name().into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timing_statistics() {
        let t = Timing::of(&[5.0, 1.0, 3.0, 2.0, 4.0, 6.0, 7.0, 8.0, 9.0, 10.0]);
        assert_eq!(t.median_ms, 5.5);
        assert_eq!(t.p90_ms, 9.0);
        assert_eq!((t.min_ms, t.max_ms), (1.0, 10.0));
        assert!(peak_rss_mib().is_some_and(|m| m > 1.0));
    }

    #[test]
    fn small_random_act_bench_runs() {
        let device = Device::flex();
        let net = random_network(Arch::Act, BenchSize::Small, &device).unwrap();
        let r = bench_network(net, [64, 96], "random small".into(), 1, 2).unwrap();
        assert_eq!(r.runs, 2);
        assert!(r.network.median_ms > 0.0 && r.predict.median_ms > 0.0);
        assert!(r.params > 1_000_000);
    }
}
