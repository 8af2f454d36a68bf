//! ZeroMimic inference with no standard library: the project's own ACT and Diffusion Policy
//! networks (zm-model) on burn's flex backend, a checkpoint baked into the executable, and the
//! action decode of zm-core. One call maps a current frame, a goal frame and the wrist pose to
//! the chunk of wrist poses the arm should follow:
//!
//! ```text
//! x     = ImageNet-normalized CHW pixels of [current, goal]
//! s     = normalize(state(pose))                      (when the network takes a state)
//! a     = network(x, s)                               ACT: z = 0; DP: seeded DDPM sampling
//! poses = decode(pose, denormalize(a)[executed steps])
//! ```
//!
//! It is `#![no_std]` + `alloc` and builds for `aarch64-unknown-none`; the caller's global
//! allocator holds the activations, and the weights stay in place in `.rodata`.

#![no_std]

extern crate alloc;
#[cfg(test)]
extern crate std;

mod error;
mod input;

use alloc::vec::Vec;

use burn::tensor::{Device, Tensor, TensorData};
use zm_core::pose::Pose;
use zm_model::act::ActObservation;
use zm_model::checkpoint::{self, CheckpointMeta, Network};
use zm_model::diffusion::DiffusionObservation;

pub use error::BareError;
pub use input::RgbFrame;

/// What error messages call the baked files.
const CONFIG_NAME: &str = "<embedded config.json>";
const WEIGHTS_NAME: &str = "<embedded model.bpk>";

/// A checkpoint baked into the executable, ready to predict.
#[derive(Debug)]
pub struct BarePolicy {
    meta: CheckpointMeta,
    network: Network,
    device: Device,
    seed: u64,
}

impl BarePolicy {
    /// Parse `config_json`, check it, and build its network on the weights `weights` (the
    /// checkpoint's `model.bpk`, [`checkpoint::WEIGHTS_ALIGN`]-byte aligned), all or nothing.
    pub fn from_static(config_json: &str, weights: &'static [u8]) -> Result<Self, BareError> {
        let meta = checkpoint::parse_meta(config_json, CONFIG_NAME)?;
        let device = Device::flex();
        let network = checkpoint::from_static(&meta, weights, WEIGHTS_NAME, &device)?;
        Ok(Self {
            meta,
            network,
            device,
            seed: 0,
        })
    }

    /// The seed of Diffusion Policy's sampling (ACT is deterministic); 0 unless set.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// The checkpoint's `config.json`.
    pub fn meta(&self) -> &CheckpointMeta {
        &self.meta
    }

    /// The network's whole output for one observation, `steps × action_dim` values in
    /// normalized space, checked finite.
    pub fn normalized_actions(
        &self,
        current: RgbFrame<'_>,
        goal: RgbFrame<'_>,
        pose_in_camera: &Pose,
    ) -> Result<Vec<f32>, BareError> {
        let size = self.meta.image_size;
        let mut pixels = Vec::with_capacity(2 * 3 * size.height * size.width);
        current.write_chw("current", size, &mut pixels)?;
        goal.write_chw("goal", size, &mut pixels)?;
        let images = tensor(pixels, [1, 2, 3, size.height, size.width], &self.device);
        let state = self.state(pose_in_camera);
        let output = match &self.network {
            Network::Act(m) => {
                let state = state.map(|s| {
                    let n = s.len();
                    tensor(s, [1, n], &self.device)
                });
                let obs = ActObservation { state, images };
                m.check_observation(&obs)
                    .map_err(|e| BareError::Input(alloc::format!("{e}")))?;
                m.forward_inference(obs)
            }
            Network::Diffusion(m) => {
                let state = state.ok_or(BareError::Input("DP needs the wrist state".into()))?;
                let n = state.len();
                let obs = DiffusionObservation {
                    state: tensor(state, [1, 1, n], &self.device),
                    images: images.reshape([1, 1, 2, 3, size.height, size.width]),
                };
                let cond = m.global_conditioning(&obs, &[]);
                m.conditional_sample_seeded(cond, self.seed)
            }
        };
        let values = output
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| BareError::Input(alloc::format!("network output is not f32: {e:?}")))?;
        match values.iter().position(|v| !v.is_finite()) {
            Some(i) => Err(BareError::NonFinite { index: i }),
            None => Ok(values),
        }
    }

    /// The wrist poses to follow, in the current camera frame: the executed steps of the
    /// network's output, denormalized and decoded from `pose_in_camera`.
    pub fn predict(
        &self,
        current: RgbFrame<'_>,
        goal: RgbFrame<'_>,
        pose_in_camera: &Pose,
    ) -> Result<Vec<Pose>, BareError> {
        let normalized = self.normalized_actions(current, goal, pose_in_camera)?;
        let raw: Vec<f64> = normalized.iter().map(|&v| f64::from(v)).collect();
        let actions = match &self.meta.normalization.action {
            Some(stats) => stats.denormalize(&raw),
            None => raw,
        };
        let (first, count) = self.executed_steps();
        let actions: Vec<[f64; 6]> = actions
            .chunks_exact(6)
            .skip(first)
            .take(count)
            .map(|a| core::array::from_fn(|i| a[i]))
            .collect();
        Ok(self
            .meta
            .action_representation
            .decode_chunk(pose_in_camera, &actions))
    }

    /// `(first, count)` of the output steps that are executed: ACT's whole chunk; DP's
    /// `n_action_steps` from step `n_obs_steps − 1`.
    pub fn executed_steps(&self) -> (usize, usize) {
        match &self.network {
            Network::Act(m) => (0, m.config().chunk_size),
            Network::Diffusion(m) => (m.config().n_obs_steps - 1, m.config().n_action_steps),
        }
    }

    /// The normalized state input, or `None` when the network takes none.
    fn state(&self, pose_in_camera: &Pose) -> Option<Vec<f32>> {
        let state_dim = match &self.network {
            Network::Act(m) => m.config().state_dim,
            Network::Diffusion(m) => m.config().state_dim,
        };
        (state_dim > 0).then(|| {
            let raw = self.meta.action_representation.state(pose_in_camera);
            let values = match &self.meta.normalization.state {
                Some(stats) => stats.normalize(&raw),
                None => raw.to_vec(),
            };
            values.iter().map(|&v| v as f32).collect()
        })
    }
}

fn tensor<const D: usize>(values: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values, shape), device)
}
