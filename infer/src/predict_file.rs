//! `zm-infer predict --inputs`: one batch file in, the network's `action` out, all in
//! normalized space.

use std::path::Path;

use burn::tensor::Device;

use crate::batch_io::{in_file, read_inputs, write_outputs};
use crate::checkpoint::{LoadedNetwork, load_network};
use crate::error::InferError;

/// What [`predict_batch_file`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchPrediction {
    /// `[B, steps, action_dim]` of `action`: ACT's chunk; DP's whole sampled horizon (what
    /// LeRobot's `conditional_sample` returns), or only the executed steps with `executed_only`.
    pub shape: Vec<usize>,
    /// Row-major values of `action`.
    pub values: Vec<f32>,
}

/// Load `checkpoint` (either format), run it on the batch in `inputs` and write `action` to
/// `output`. `seed` draws DP's prior sample when the inputs have no `noise`.
pub fn predict_batch_file(
    checkpoint: &Path,
    inputs: &Path,
    output: &Path,
    seed: u64,
    executed_only: bool,
    device: &Device,
) -> Result<BatchPrediction, InferError> {
    let device = device.clone();
    let loaded = load_network(checkpoint, &device)?;
    let prediction = predict_batch(&loaded, inputs, seed, executed_only, &device)?;
    write_outputs(
        output,
        &[(
            "action",
            prediction.shape.clone(),
            prediction.values.clone(),
        )],
    )?;
    Ok(prediction)
}

/// [`predict_batch_file`] with a loaded network and without writing.
pub fn predict_batch(
    loaded: &LoadedNetwork,
    inputs: &Path,
    seed: u64,
    executed_only: bool,
    device: &Device,
) -> Result<BatchPrediction, InferError> {
    let network = &loaded.network;
    let input = read_inputs(
        inputs,
        &loaded.camera_keys,
        network.n_obs_steps(),
        seed,
        device,
    )?;
    // Checked here as well as in `forward` so that a refused tensor names the file.
    network.check(&input).map_err(in_file(inputs))?;
    let mut action = network.forward(input)?;
    if executed_only {
        let (first, count) = loaded.network.executed_steps();
        action = action.narrow(1, first, count);
    }
    let shape = action.dims().to_vec();
    let values = action
        .into_data()
        .try_into_vec::<f32>()
        .map_err(|e| InferError::Usage(format!("network output is not f32: {e:?}")))?;
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        let per_step = shape[2];
        return Err(InferError::NonFiniteOutput {
            step: (i / per_step) % shape[1],
            component: i % per_step,
        });
    }
    Ok(BatchPrediction { shape, values })
}
