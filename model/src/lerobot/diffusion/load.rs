//! Loading a checkpoint directory: the network built from its config and filled from its
//! tensors, all or nothing, with the `pool.pos_grid` buffers checked against our own grids.

use std::collections::BTreeMap;
use std::path::Path;

use burn::tensor::Device;

use super::config::parse_diffusion_config;
use super::keys::{encoder_prefix, parameter_targets};
use crate::diffusion::DiffusionPolicy;
use crate::diffusion::config::DiffusionConfig;
use crate::fill::max_abs_diff;
use crate::lerobot::{
    LerobotImportError, MappedTensor, RawTensor, apply_tensors, read_safetensors,
};

/// What [`load_diffusion`] returns: the network and the facts of the checkpoint a caller needs
/// to feed it.
#[derive(Debug)]
pub struct ImportedDiffusion {
    /// The loaded network (parameters on the requested device), in normalized space.
    pub policy: DiffusionPolicy,
    /// LeRobot image feature keys, in the order the network stacks the cameras.
    pub camera_keys: Vec<String>,
}

/// Load `<dir>/config.json` and `<dir>/model.safetensors` onto `device`.
pub fn load_diffusion(
    dir: &Path,
    device: &Device,
) -> Result<ImportedDiffusion, LerobotImportError> {
    let config_path = dir.join("config.json");
    let text = std::fs::read_to_string(&config_path).map_err(|source| LerobotImportError::Io {
        path: config_path.clone(),
        source,
    })?;
    let parsed = parse_diffusion_config(&text, &config_path)?;
    let tensors = read_safetensors(&dir.join("model.safetensors"))?;
    let policy = diffusion_from_tensors(parsed.config, tensors, device)?;
    Ok(ImportedDiffusion {
        policy,
        camera_keys: parsed.camera_keys,
    })
}

/// Build a [`DiffusionPolicy`] of `config` and fill it from LeRobot state-dict tensors, all or
/// nothing. The `pool.pos_grid` buffers are checked against the grids the network computed.
pub fn diffusion_from_tensors(
    config: DiffusionConfig,
    tensors: impl IntoIterator<Item = (String, RawTensor)>,
    device: &Device,
) -> Result<DiffusionPolicy, LerobotImportError> {
    let policy = DiffusionPolicy::new(config, device)
        .map_err(|e| LerobotImportError::Model(e.to_string()))?;
    let targets = parameter_targets(&policy);
    let grids = pos_grids(&policy);
    let mut mapped = Vec::new();
    for (key, raw) in tensors {
        if let Some(ours) = grids.get(&key) {
            check_buffer(&key, &raw, ours)?;
            continue;
        }
        let data = match targets.get(&key) {
            Some(target) if target.linear_weight => raw.linear_weight(&key)?,
            _ => raw.into_data(),
        };
        // A key that maps nowhere keeps its own name as path, so `apply_tensors` reports it as
        // unused by that name.
        let path = targets
            .get(&key)
            .map_or_else(|| key.clone(), |t| t.path.clone());
        mapped.push(MappedTensor {
            path,
            source_key: key,
            data,
        });
    }
    apply_tensors(policy, mapped)
}

/// `pool.pos_grid` key → the grid our encoder computed (shape, values).
fn pos_grids(policy: &DiffusionPolicy) -> BTreeMap<String, (Vec<usize>, Vec<f32>)> {
    let shared = !policy.config().use_separate_rgb_encoder_per_camera;
    policy
        .rgb_encoders
        .iter()
        .enumerate()
        .map(|(i, encoder)| {
            let data = encoder.pool.pos_grid.to_data();
            let shape = data.shape().to_vec();
            let values = data.try_to_vec::<f32>().unwrap_or_default();
            (
                format!("{}.pool.pos_grid", encoder_prefix(i, shared)),
                (shape, values),
            )
        })
        .collect()
}

fn check_buffer(
    key: &str,
    raw: &RawTensor,
    (shape, ours): &(Vec<usize>, Vec<f32>),
) -> Result<(), LerobotImportError> {
    if &raw.shape != shape {
        return Err(LerobotImportError::Shape {
            key: key.to_owned(),
            shape: raw.shape.clone(),
            expected: format!("{shape:?} (the feature map's H·W × 2 grid)"),
        });
    }
    let max_abs_diff = max_abs_diff(&raw.values, ours);
    if max_abs_diff > 1e-6 {
        return Err(LerobotImportError::BufferMismatch {
            key: key.to_owned(),
            max_abs_diff,
        });
    }
    Ok(())
}
