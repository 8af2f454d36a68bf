//! LeRobot-style batch files for `zm-infer predict`: inputs named as LeRobot batch keys, in the
//! network's normalized space, and the `action` output.
//!
//! Inputs (`IN.safetensors`, any float dtype):
//! - `observation.state` `[B, state_dim]` (or `[B, 1, state_dim]`);
//! - one `observation.images.<camera>` `[B, 3, H, W]` per camera the checkpoint names, or the
//!   stacked `observation.images` `[B, n_cameras, 3, H, W]`;
//! - DP only, optional: `noise` `[B, horizon, action_dim]`, the prior sample (otherwise drawn
//!   from the seed).

use std::collections::BTreeMap;
use std::path::Path;

use burn::tensor::{Device, Tensor};
use zm_model::lerobot::{RawTensor, read_safetensors};

use crate::error::InferError;
use crate::network::{NormalizedInput, host_tensor};

/// Read a batch file into the network's input, cameras in `camera_keys` order.
pub fn read_inputs(
    path: &Path,
    camera_keys: &[String],
    seed: u64,
    device: &Device,
) -> Result<NormalizedInput, InferError> {
    let tensors = read_safetensors(path)?;
    inputs_from_tensors(&tensors, camera_keys, seed, device)
}

/// [`read_inputs`] on already read tensors.
pub fn inputs_from_tensors(
    tensors: &BTreeMap<String, RawTensor>,
    camera_keys: &[String],
    seed: u64,
    device: &Device,
) -> Result<NormalizedInput, InferError> {
    let images = images(tensors, camera_keys, device)?;
    let state = match tensors.get("observation.state") {
        None => None,
        Some(raw) => Some(state(raw, device)?),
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

fn state(raw: &RawTensor, device: &Device) -> Result<Tensor<2>, InferError> {
    let shape = match raw.shape[..] {
        [b, n] | [b, 1, n] => [b, n],
        _ => {
            return Err(shape_err(
                "observation.state",
                raw,
                "[B, state_dim] or [B, 1, state_dim]",
            ));
        }
    };
    Ok(host_tensor(raw.values.clone(), shape, device))
}

fn images(
    tensors: &BTreeMap<String, RawTensor>,
    camera_keys: &[String],
    device: &Device,
) -> Result<Tensor<5>, InferError> {
    if let Some(raw) = tensors.get("observation.images") {
        return Ok(host_tensor(
            raw.values.clone(),
            dims::<5>("observation.images", raw)?,
            device,
        ));
    }
    let per_camera = camera_keys
        .iter()
        .map(|key| {
            let raw = tensors
                .get(key)
                .ok_or_else(|| InferError::MissingInput(key.clone()))?;
            Ok(host_tensor(
                raw.values.clone(),
                dims::<4>(key, raw)?,
                device,
            ))
        })
        .collect::<Result<Vec<Tensor<4>>, InferError>>()?;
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
    Ok(Tensor::stack(per_camera, 1))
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
