//! A policy from a checkpoint baked into the executable: `config.json` as a string and
//! `model.bpk` as static bytes, loaded zero-copy with burn-store's
//! `BurnpackStore::from_static` (the tensors are windows into `.rodata`).
//!
//! The `zm-infer-embedded` binary (feature `embedded`) bakes the project checkpoint named by the
//! `ZM_EMBED_CHECKPOINT` environment variable at build time (see `build.rs`).

use burn::tensor::Device;
use zm_model::checkpoint::{self, Network as ModelNetwork};

use crate::checkpoint::{CheckpointFormat, project_camera_keys};
use crate::error::InferError;
use crate::network::Network;
use crate::policy::{LoadOptions, Policy, PolicyInfo};
use crate::preprocess::ImageNormalization;

/// Alignment the weight bytes must have: the tensors are zero-copy views of them.
pub use zm_model::checkpoint::WEIGHTS_ALIGN;

/// Build the policy of a project checkpoint held in memory. `weights` must start on a
/// [`WEIGHTS_ALIGN`]-byte boundary (heap buffers do; `include_bytes!` needs an aligned wrapper,
/// as `build.rs` writes).
pub fn policy_from_static(
    config_json: &str,
    weights: &'static [u8],
    options: &LoadOptions,
) -> Result<Policy, InferError> {
    let meta = checkpoint::parse_meta(config_json, "<embedded config.json>")?;
    let device = Device::flex();
    let network = match checkpoint::from_static(&meta, weights, "<embedded model.bpk>", &device)? {
        ModelNetwork::Act(model) => Network::act(*model),
        ModelNetwork::Diffusion(model) => Network::Diffusion(model),
    };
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
