//! A network from weights held in memory: the burnpack bytes an embedded build bakes into its
//! executable, viewed in place (burn-store's `BurnpackStore::from_static`), with no file system.

use alloc::boxed::Box;
use alloc::format;
use alloc::string::{String, ToString};

use burn::tensor::Device;
use burn_store::{BurnpackStore, ModuleSnapshot};

use super::{CheckpointError, CheckpointMeta, Network, NetworkConfig};
use crate::act::Act;
use crate::diffusion::DiffusionPolicy;

/// Alignment the weight bytes must have: the tensors are zero-copy `f32` views of them.
pub const WEIGHTS_ALIGN: usize = 16;

/// The network of `meta` with the burnpack `weights` (a checkpoint's `model.bpk`), all or
/// nothing: a missing, unused or misshapen tensor, a truncated buffer, or bytes not on a
/// [`WEIGHTS_ALIGN`] boundary is a [`CheckpointError::Weights`] naming `file`.
pub fn from_static(
    meta: &CheckpointMeta,
    weights: &'static [u8],
    file: &str,
    device: &Device,
) -> Result<Network, CheckpointError> {
    let model_err = |e: String| CheckpointError::Model(e);
    Ok(match &meta.network {
        NetworkConfig::Act(c) => {
            let mut model = Act::new(c, device).map_err(|e| model_err(e.to_string()))?;
            apply_static(&mut model, weights, file)?;
            Network::Act(Box::new(model))
        }
        NetworkConfig::Diffusion(c) => {
            let mut model =
                DiffusionPolicy::new(c.clone(), device).map_err(|e| model_err(e.to_string()))?;
            apply_static(&mut model, weights, file)?;
            Network::Diffusion(Box::new(model))
        }
    })
}

/// Load every tensor of `weights` into `module`.
fn apply_static<M: ModuleSnapshot>(
    module: &mut M,
    weights: &'static [u8],
    file: &str,
) -> Result<(), CheckpointError> {
    let weights_err = |message: String| CheckpointError::Weights {
        path: file.to_string(),
        message,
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
