//! LeRobot-style batch files for `zm-infer predict`: inputs named as LeRobot batch keys, in the
//! network's normalized space, and the `action` output.
//!
//! Inputs (`IN.safetensors`, any float dtype), each with or without LeRobot Diffusion Policy's
//! observation-history axis `T` after the batch axis (`T` must then be the policy's
//! `n_obs_steps`, 1 for ACT; without it the tensor is one step, which only a policy with
//! `n_obs_steps` = 1 takes):
//! - `observation.state` `[B, state_dim]` or `[B, T, state_dim]`;
//! - one `observation.images.<camera>` `[B, 3, H, W]` or `[B, T, 3, H, W]` per camera the
//!   checkpoint names, or the stacked `observation.images` `[B, n_cameras, 3, H, W]` or
//!   `[B, T, n_cameras, 3, H, W]`;
//! - DP only, optional: `noise` `[B, horizon, action_dim]`, the prior sample (otherwise drawn
//!   from the seed).

use std::collections::BTreeMap;
use std::path::Path;

use burn::tensor::{Device, Tensor};
use zm_model::lerobot::{RawTensor, read_safetensors};

use crate::error::InferError;
use crate::network::{NormalizedInput, host_tensor};

/// Read a batch file into the network's input, cameras in `camera_keys` order, for a network
/// observing `n_obs_steps` steps. Errors about a tensor name the file.
pub fn read_inputs(
    path: &Path,
    camera_keys: &[String],
    n_obs_steps: usize,
    seed: u64,
    device: &Device,
) -> Result<NormalizedInput, InferError> {
    let tensors = read_safetensors(path)?;
    inputs_from_tensors(&tensors, camera_keys, n_obs_steps, seed, device).map_err(in_file(path))
}

/// An error about one tensor of the batch file `path`, with the file named.
pub fn in_file(path: &Path) -> impl FnOnce(InferError) -> InferError {
    let path = path.to_owned();
    move |e| match e {
        InferError::Batch { .. } => e,
        e => InferError::Batch {
            path,
            source: Box::new(e),
        },
    }
}

/// [`read_inputs`] on already read tensors.
pub fn inputs_from_tensors(
    tensors: &BTreeMap<String, RawTensor>,
    camera_keys: &[String],
    n_obs_steps: usize,
    seed: u64,
    device: &Device,
) -> Result<NormalizedInput, InferError> {
    let images = images(tensors, camera_keys, n_obs_steps, device)?;
    let state = match tensors.get("observation.state") {
        None => None,
        Some(raw) => Some(state(raw, n_obs_steps, device)?),
    };
    let noise = match tensors.get("noise") {
        None => None,
        Some(raw) => Some(host_tensor(
            raw.values.clone(),
            dims::<3>("noise", raw)?,
            device,
        )),
    };
    Ok(NormalizedInput {
        state,
        images,
        noise,
        seed,
    })
}

fn state(raw: &RawTensor, n_obs_steps: usize, device: &Device) -> Result<Tensor<3>, InferError> {
    let name = "observation.state";
    let shape = with_history(name, raw, 1, "state_dim", n_obs_steps)?;
    Ok(host_tensor(raw.values.clone(), shape, device))
}

fn images(
    tensors: &BTreeMap<String, RawTensor>,
    camera_keys: &[String],
    n_obs_steps: usize,
    device: &Device,
) -> Result<Tensor<6>, InferError> {
    if let Some(raw) = tensors.get("observation.images") {
        let name = "observation.images";
        let shape = with_history(name, raw, 4, "n_cameras, 3, H, W", n_obs_steps)?;
        return Ok(host_tensor(raw.values.clone(), shape, device));
    }
    let per_camera = camera_keys
        .iter()
        .map(|key| {
            let raw = tensors
                .get(key)
                .ok_or_else(|| InferError::MissingInput(key.clone()))?;
            let shape = with_history(key, raw, 3, "3, H, W", n_obs_steps)?;
            Ok(host_tensor(raw.values.clone(), shape, device))
        })
        .collect::<Result<Vec<Tensor<5>>, InferError>>()?;
    let Some(first) = per_camera.first().map(Tensor::dims) else {
        return Err(InferError::MissingInput("observation.images".into()));
    };
    if let Some((key, t)) = camera_keys
        .iter()
        .zip(&per_camera)
        .find(|(_, t)| t.dims() != first)
    {
        return Err(InferError::InputShape {
            name: key.clone(),
            shape: t.dims().to_vec(),
            expected: format!("{first:?}, the shape of {}", camera_keys[0]),
        });
    }
    // `[B, T, 3, H, W]` per camera → `[B, T, n_cameras, 3, H, W]`, LeRobot's stacking.
    Ok(Tensor::stack(per_camera, 2))
}

/// `raw`'s shape as `[B, T, ...]` for a tensor whose one step has `step_rank` dimensions
/// (`step_layout` in messages): `[B, ...]` is one step (`T` = 1), `[B, T, ...]` carries the
/// history axis. Either way `T` must be `n_obs_steps`: a shorter or longer history would be
/// reshaped into the network's conditioning as if it were another observation.
fn with_history<const D: usize>(
    name: &str,
    raw: &RawTensor,
    step_rank: usize,
    step_layout: &str,
    n_obs_steps: usize,
) -> Result<[usize; D], InferError> {
    let layout = if n_obs_steps == 1 {
        format!("[B, {step_layout}] or [B, 1, {step_layout}]")
    } else {
        format!("[B, {n_obs_steps}, {step_layout}]")
    };
    let shape = &raw.shape;
    let full: Vec<usize> = match shape.len() {
        r if r == step_rank + 1 => [&shape[..1], &[1], &shape[1..]].concat(),
        r if r == step_rank + 2 => shape.clone(),
        _ => return Err(shape_err(name, raw, &layout)),
    };
    if full[1] != n_obs_steps {
        return Err(InferError::ObservationSteps {
            name: name.to_owned(),
            shape: shape.clone(),
            steps: full[1],
            expected: n_obs_steps,
            layout,
        });
    }
    <[usize; D]>::try_from(full.as_slice()).map_err(|_| shape_err(name, raw, &layout))
}

fn dims<const D: usize>(name: &str, raw: &RawTensor) -> Result<[usize; D], InferError> {
    <[usize; D]>::try_from(raw.shape.as_slice())
        .map_err(|_| shape_err(name, raw, &format!("{D} dimensions")))
}

fn shape_err(name: &str, raw: &RawTensor, expected: &str) -> InferError {
    InferError::InputShape {
        name: name.to_owned(),
        shape: raw.shape.clone(),
        expected: expected.to_owned(),
    }
}

/// Write f32 tensors (`name → (shape, values)`) as a safetensors file.
pub fn write_outputs<N: AsRef<str>>(
    path: &Path,
    outputs: &[(N, Vec<usize>, Vec<f32>)],
) -> Result<(), InferError> {
    let bytes: Vec<Vec<u8>> = outputs
        .iter()
        .map(|(_, _, values)| values.iter().flat_map(|v| v.to_le_bytes()).collect())
        .collect();
    let err = |e: safetensors::SafeTensorError| InferError::Safetensors {
        path: path.to_owned(),
        message: e.to_string(),
    };
    let views = outputs
        .iter()
        .zip(&bytes)
        .map(|((name, shape, _), data)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), data)
                .map(|view| (name.as_ref().to_owned(), view))
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(err)?;
    safetensors::serialize_to_file(views, None, path).map_err(err)
}
