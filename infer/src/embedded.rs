//! A policy from a checkpoint baked into the executable: `config.json` as a string and
//! `model.bpk` as static bytes, loaded zero-copy with burn-store's
//! `BurnpackStore::from_static` (the tensors are windows into `.rodata`).
//!
//! The `zm-infer-embedded` binary (feature `embedded`) bakes the project checkpoint named by the
//! `ZM_EMBED_CHECKPOINT` environment variable at build time (see `build.rs`).

use std::path::PathBuf;

use burn::tensor::Device;
use burn_store::{BurnpackStore, ModuleSnapshot};
use zm_model::act::Act;
use zm_model::checkpoint::{CheckpointError, CheckpointMeta, FORMAT_VERSION, PolicyConfig};
use zm_model::diffusion::DiffusionPolicy;

use crate::checkpoint::{CheckpointFormat, project_camera_keys};
use crate::error::InferError;
use crate::network::Network;
use crate::policy::{LoadOptions, Policy, PolicyInfo};
use crate::preprocess::ImageNormalization;

/// What error messages call the baked files.
const EMBEDDED: &str = "<embedded model.bpk>";

/// Alignment the weight bytes must have: the tensors are zero-copy views of them.
pub const WEIGHTS_ALIGN: usize = 16;

/// Build the policy of a project checkpoint held in memory. `weights` must start on a
/// [`WEIGHTS_ALIGN`]-byte boundary (heap buffers do; `include_bytes!` needs an aligned wrapper,
/// as `build.rs` writes).
pub fn policy_from_static(
    config_json: &str,
    weights: &'static [u8],
    options: &LoadOptions,
) -> Result<Policy, InferError> {
    let meta: CheckpointMeta =
        serde_json::from_str(config_json).map_err(|source| CheckpointError::Json {
            path: PathBuf::from("<embedded config.json>"),
            source,
        })?;
    if meta.format_version != FORMAT_VERSION {
        return Err(CheckpointError::Version {
            found: meta.format_version,
        }
        .into());
    }
    meta.validate()?;
    let device = Device::flex();
    let network = network_from_static(&meta.policy, weights, &device)?;
    let n_cameras = network.n_cameras();
    let arch = network.arch();
    if let Some(expected) = options.expect_arch.filter(|a| *a != arch) {
        return Err(InferError::WrongArch {
            expected: expected.name(),
            found: arch.name(),
        });
    }
    let info = PolicyInfo {
        arch,
        format: CheckpointFormat::Project,
        representation: meta.action_representation,
        normalization: meta.normalization.clone(),
        image_normalization: vec![ImageNormalization::ImageNet; n_cameras],
        image_size: (meta.image_size.width as u32, meta.image_size.height as u32),
        camera_keys: project_camera_keys(n_cameras),
        chunk_len: network.executed_steps().1,
    };
    Policy::from_network(network, device, info, options)
}

/// The network of `config` with the burnpack `weights`, all or nothing.
pub fn network_from_static(
    config: &PolicyConfig,
    weights: &'static [u8],
    device: &Device,
) -> Result<Network, InferError> {
    let model_err = |e: String| InferError::Checkpoint(CheckpointError::Model(e));
    Ok(match config {
        PolicyConfig::Act(c) => {
            let mut model = Act::new(c, device).map_err(|e| model_err(e.to_string()))?;
            apply_static(&mut model, weights)?;
            Network::act(model)
        }
        PolicyConfig::Diffusion(c) => {
            let mut model =
                DiffusionPolicy::new(c.clone(), device).map_err(|e| model_err(e.to_string()))?;
            apply_static(&mut model, weights)?;
            Network::Diffusion(Box::new(model))
        }
    })
}

/// Load every tensor of `weights` into `module`; a missing, unused or misshapen tensor (or a
/// truncated buffer) is an error.
fn apply_static<M: ModuleSnapshot>(
    module: &mut M,
    weights: &'static [u8],
) -> Result<(), InferError> {
    let weights_err = |message: String| {
        InferError::Checkpoint(CheckpointError::Weights {
            path: PathBuf::from(EMBEDDED),
            message,
        })
    };
    if !(weights.as_ptr() as usize).is_multiple_of(WEIGHTS_ALIGN) {
        return Err(weights_err(format!(
            "the weight bytes must be {WEIGHTS_ALIGN}-byte aligned (they are viewed as f32 in place)"
        )));
    }
    let mut store = BurnpackStore::from_static(weights);
    let result = module
        .load_from(&mut store)
        .map_err(|e| weights_err(e.to_string()))?;
    if !result.unused.is_empty() {
        return Err(weights_err(format!(
            "tensors the model does not use: {:?}",
            result.unused
        )));
    }
    Ok(())
}
