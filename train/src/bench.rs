//! `zm-train --bench-step`: the median time of real training steps (forward, backward, global
//! gradient clipping, AdamW) at the ZeroMimic size on random data, and the process's peak RSS,
//! for the ratio against `torch_ref.py`'s train step on the same machine.

use std::time::Instant;

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Bool, Device, Distribution, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use zm_model::act::ActConfig;
use zm_model::checkpoint::NetworkConfig;
use zm_model::diffusion::DiffusionConfig;

use crate::config::{Arch, OptimConfig};
use crate::optim::{adamw, clip_global_norm, learning_rates};
use crate::policy::{DeviceBatch, Net};

/// Which network size to time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum BenchPreset {
    /// What `torch_ref.py` builds (ACT: LeRobot's ACT at ZeroMimic's setting; DP: LeRobot's
    /// defaults with one shared encoder, 100 train steps).
    #[default]
    Peer,
    /// The paper's DP (one encoder per camera, 50 train steps); ACT is the same as `Peer`.
    Zeromimic,
}

impl std::str::FromStr for BenchPreset {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "peer" => Ok(BenchPreset::Peer),
            "zeromimic" => Ok(BenchPreset::Zeromimic),
            other => Err(format!(
                "unknown bench preset '{other}' (expected peer or zeromimic)"
            )),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    pub arch: Arch,
    pub preset: BenchPreset,
    pub batch: usize,
    /// `[height, width]` of each of the two images.
    pub image: [usize; 2],
    pub params: usize,
    pub steps: usize,
    pub median_ms: f64,
    pub min_ms: f64,
    pub max_ms: f64,
    /// Median of the forward pass and loss.
    pub forward_ms: f64,
    /// Median of the backward pass.
    pub backward_ms: f64,
    /// Median of gradient clipping and the AdamW update.
    pub update_ms: f64,
    pub peak_rss_mb: Option<f64>,
    pub rayon_threads: usize,
    pub device: String,
    /// The ISA the owned kernels ran on (`avx512`, `avx2`, `neon`, `scalar`; `ZM_ISA` forces
    /// one).
    pub isa: String,
}

/// The process's peak resident set size (`VmHWM`), in MiB.
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Times `steps` training steps after one warm-up step.
pub fn bench_step(
    arch: Arch,
    preset: BenchPreset,
    batch: usize,
    steps: usize,
    base: &Device,
) -> Result<BenchResult, String> {
    let (policy, optim, horizon) = match arch {
        Arch::Act => {
            let c = ActConfig::default();
            let h = c.chunk_size;
            (NetworkConfig::Act(c), OptimConfig::act(), h)
        }
        Arch::Diffusion => {
            let c = match preset {
                BenchPreset::Peer => DiffusionConfig::lerobot_reference(),
                BenchPreset::Zeromimic => DiffusionConfig::zeromimic(),
            };
            let h = c.horizon;
            (NetworkConfig::Diffusion(c), OptimConfig::diffusion(), h)
        }
    };
    let [h, w] = [256usize, 456usize];
    let device = base.clone().autodiff();
    base.seed(0);
    let mut net = Some(Net::new(&policy, &device)?);
    let mut optimizer = adamw(&optim);
    let batch_data = DeviceBatch {
        len: batch,
        device: device.clone(),
        images: Tensor::random([batch, 2, 3, h, w], Distribution::Default, &device),
        state: Tensor::random([batch, 6], Distribution::Normal(0.0, 1.0), &device),
        action: Tensor::random([batch, horizon, 6], Distribution::Normal(0.0, 1.0), &device),
        is_pad: Tensor::<2, Bool>::full([batch, horizon], false, &device),
    };
    let params = net.as_ref().map_or(0, |n| n.num_params());
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut times = Vec::with_capacity(steps);
    let mut phases = [(); 3].map(|_| Vec::with_capacity(steps));
    let sync = || base.sync().map_err(|e| format!("device sync: {e:?}"));
    let ms = |since: Instant| since.elapsed().as_secs_f64() * 1e3;
    for i in 0..=steps {
        let began = Instant::now();
        let current = net.take().ok_or("internal: no network")?;
        let loss = current.loss(&batch_data, &mut rng).total;
        sync()?;
        let forward_done = Instant::now();
        let mut grads = GradientsParams::from_grads(loss.backward(), &current);
        sync()?;
        let backward_done = Instant::now();
        clip_global_norm(&current, &mut grads, optim.grad_clip_norm);
        let updated = optimizer.step(learning_rates(&optim, 1.0), current, grads);
        // Make sure the step's work is done before the clock stops.
        sync()?;
        net = Some(updated);
        if i > 0 {
            times.push(ms(began));
            phases[0].push((forward_done - began).as_secs_f64() * 1e3);
            phases[1].push((backward_done - forward_done).as_secs_f64() * 1e3);
            phases[2].push(ms(backward_done));
        }
    }
    times.sort_by(f64::total_cmp);
    let [forward_ms, backward_ms, update_ms] = phases.map(|mut p| {
        p.sort_by(f64::total_cmp);
        p.get(p.len() / 2).copied().unwrap_or(f64::NAN)
    });
    Ok(BenchResult {
        arch,
        preset,
        batch,
        image: [h, w],
        params,
        steps,
        median_ms: times.get(times.len() / 2).copied().unwrap_or(f64::NAN),
        min_ms: times.first().copied().unwrap_or(f64::NAN),
        max_ms: times.last().copied().unwrap_or(f64::NAN),
        forward_ms,
        backward_ms,
        update_ms,
        peak_rss_mb: peak_rss_mb(),
        rayon_threads: rayon::current_num_threads(),
        device: format!("{base:?}"),
        isa: zm_sgemm::active_isa().name().into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_rss_is_read_on_linux() {
        if std::path::Path::new("/proc/self/status").exists() {
            assert!(peak_rss_mb().is_some_and(|m| m > 1.0));
        }
    }
}
