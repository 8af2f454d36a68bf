//! The network being trained, whichever arch: building it, its training loss on a batch, and
//! its prediction for validation.

use burn::module::Module;
use burn::tensor::{Bool, Device, Tensor, TensorData};
use rand::Rng;
use zm_model::act::{Act, ActObservation, act_loss};
use zm_model::checkpoint::{Network, NetworkConfig};
use zm_model::diffusion::noise::standard_normal;
use zm_model::diffusion::{DiffusionObservation, DiffusionPolicy, DiffusionTrainBatch};
use zm_model::pretrained::{TrunkLoad, TrunkWeights, TrunkWeightsError};

use crate::config::{Arch, TrainConfig};
use crate::data::{BatchShape, HostBatch};

/// The network (a `Module`, so the optimizer and gradient code see one type).
// One value lives per run; the size difference of the variants costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Net {
    Act(Act),
    Diffusion(DiffusionPolicy),
}

/// The network configs as the run resolves them for an image size.
pub fn policy_config(config: &TrainConfig, (w, h): (u32, u32)) -> NetworkConfig {
    match config.arch {
        Arch::Act => NetworkConfig::Act(config.act.clone()),
        Arch::Diffusion => {
            let mut c = config.diffusion.clone();
            c.image_shape = [3, h as usize, w as usize];
            NetworkConfig::Diffusion(c)
        }
    }
}

impl Net {
    /// A freshly initialized network on `device` (seed the device first for reproducibility).
    pub fn new(config: &NetworkConfig, device: &Device) -> Result<Self, String> {
        match config {
            NetworkConfig::Act(c) => Act::new(c, device).map(Net::Act).map_err(|e| e.to_string()),
            NetworkConfig::Diffusion(c) => DiffusionPolicy::new(c.clone(), device)
                .map(Net::Diffusion)
                .map_err(|e| format!("diffusion: {e}")),
        }
    }

    /// The ResNet trunk(s) started from `weights` (each DP camera encoder gets the same).
    pub fn with_backbone_weights(
        self,
        weights: &TrunkWeights,
    ) -> Result<(Self, TrunkLoad), TrunkWeightsError> {
        match self {
            Net::Act(mut m) => {
                let (trunk, report) = weights.load_into(m.backbone)?;
                m.backbone = trunk;
                Ok((Net::Act(m), report))
            }
            Net::Diffusion(mut m) => {
                let mut report = None;
                let mut encoders = Vec::with_capacity(m.rgb_encoders.len());
                for mut e in m.rgb_encoders {
                    let (trunk, r) = weights.load_into(e.backbone)?;
                    e.backbone = trunk;
                    encoders.push(e);
                    report = Some(r);
                }
                m.rgb_encoders = encoders;
                let report = report.ok_or_else(|| TrunkWeightsError::Apply {
                    path: weights.source.file.clone().into(),
                    message: "the policy has no camera encoder".into(),
                })?;
                Ok((Net::Diffusion(m), report))
            }
        }
    }

    /// Stops the ResNet trunk(s) from training (no gradients: the backward pass ends at the
    /// projection after them), as `optim.backbone_lr = 0` asks.
    pub fn freeze_backbone(self) -> Self {
        match self {
            Net::Act(mut m) => {
                m.backbone = m.backbone.no_grad();
                Net::Act(m)
            }
            Net::Diffusion(mut m) => {
                m.rgb_encoders = m
                    .rgb_encoders
                    .into_iter()
                    .map(|mut e| {
                        e.backbone = e.backbone.no_grad();
                        e
                    })
                    .collect();
                Net::Diffusion(m)
            }
        }
    }

    pub fn policy_config(&self) -> NetworkConfig {
        match self {
            Net::Act(m) => NetworkConfig::Act(m.config().clone()),
            Net::Diffusion(m) => NetworkConfig::Diffusion(m.config().clone()),
        }
    }

    /// The network in the model crate's checkpoint form.
    pub fn to_network(&self) -> Network {
        match self {
            Net::Act(m) => Network::Act(Box::new(m.valid())),
            Net::Diffusion(m) => Network::Diffusion(Box::new(m.valid())),
        }
    }

    /// The training loss of `batch` (`[total, reconstruction, kl]`, the last two ACT only),
    /// with the step's randomness (CVAE ε, diffusion noise and timesteps) from `rng`.
    pub fn loss(&self, batch: &DeviceBatch, rng: &mut impl Rng) -> LossParts {
        match self {
            Net::Act(m) => {
                let c = m.config();
                let eps = standard_normal(rng, [batch.len, c.latent_dim], &batch.device);
                let out = m.forward_train(
                    batch.act_observation(),
                    batch.action.clone(),
                    batch.is_pad.clone(),
                    eps,
                );
                let loss = act_loss(
                    out.actions,
                    batch.action.clone(),
                    batch.is_pad.clone(),
                    out.latent.as_ref(),
                    c.kl_weight,
                );
                LossParts {
                    total: loss.total,
                    l1: Some(loss.l1),
                    kld: loss.kld,
                }
            }
            Net::Diffusion(m) => {
                let total = m.compute_loss(&batch.diffusion_batch(), rng);
                LossParts {
                    total,
                    l1: None,
                    kld: None,
                }
            }
        }
    }

    /// Predicted normalized actions `[B, steps, 6]`: ACT with z = 0, DP sampled from `seed`.
    pub fn predict(&self, batch: &DeviceBatch, seed: u64) -> Tensor<3> {
        match self {
            Net::Act(m) => m.forward_inference(batch.act_observation()),
            Net::Diffusion(m) => {
                let obs = batch.diffusion_observation();
                let cond = m.global_conditioning(&obs, &[]);
                m.executed_actions(m.conditional_sample_seeded(cond, seed))
            }
        }
    }
}

/// A loss and its parts, as one-element tensors.
pub struct LossParts {
    pub total: Tensor<1>,
    pub l1: Option<Tensor<1>>,
    pub kld: Option<Tensor<1>>,
}

/// A host batch on a device.
#[derive(Debug, Clone)]
pub struct DeviceBatch {
    pub len: usize,
    pub device: Device,
    /// `[B, 2, 3, H, W]`.
    pub images: Tensor<5>,
    /// `[B, 6]`.
    pub state: Tensor<2>,
    /// `[B, T, 6]`.
    pub action: Tensor<3>,
    /// `[B, T]`.
    pub is_pad: Tensor<2, Bool>,
}

impl DeviceBatch {
    pub fn new(host: &HostBatch, shape: BatchShape, device: &Device) -> Self {
        let b = host.len;
        let (w, h) = shape.image;
        let t = shape.horizon;
        let f = |v: &[f32], s: Vec<usize>| TensorData::new(v.to_vec(), s);
        Self {
            len: b,
            device: device.clone(),
            images: Tensor::from_data(
                f(&host.images, vec![b, 2, 3, h as usize, w as usize]),
                device,
            ),
            state: Tensor::from_data(f(&host.state, vec![b, 6]), device),
            action: Tensor::from_data(f(&host.action, vec![b, t, 6]), device),
            is_pad: Tensor::from_bool(TensorData::new(host.is_pad.clone(), [b, t]), device),
        }
    }

    fn act_observation(&self) -> ActObservation {
        ActObservation {
            state: Some(self.state.clone()),
            images: self.images.clone(),
        }
    }

    fn diffusion_observation(&self) -> DiffusionObservation {
        let [b, n, c, h, w] = self.images.dims();
        DiffusionObservation {
            state: self.state.clone().reshape([b, 1, 6]),
            images: self.images.clone().reshape([b, 1, n, c, h, w]),
        }
    }

    fn diffusion_batch(&self) -> DiffusionTrainBatch {
        DiffusionTrainBatch {
            observation: self.diffusion_observation(),
            action: self.action.clone(),
            action_is_pad: Some(self.is_pad.clone()),
        }
    }
}
