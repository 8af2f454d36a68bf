//! [`Network`]: ACT or Diffusion Policy behind one inference call in normalized space, with
//! every input shape checked first (burn's modules panic on a shape they cannot use).

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};

use zm_model::diffusion::{DiffusionObservation, DiffusionPolicy};

use crate::checkpoint::Arch;
use crate::error::InferError;
use crate::fast::ActNetwork;

/// A loaded network (boxed: the module structs are large).
#[derive(Debug, Clone)]
pub enum Network {
    /// ACT (inference with the latent at zero), with its folded fast trunk when it has one.
    Act(Box<ActNetwork>),
    /// Diffusion Policy (DDIM / DDPM sampling from a prior sample).
    Diffusion(Box<DiffusionPolicy>),
}

/// One batch in the network's normalized space, with the observation-history axis `T` of
/// LeRobot's Diffusion Policy batches (`T` = [`Network::n_obs_steps`]: 1 for ACT).
#[derive(Debug, Clone)]
pub struct NormalizedInput {
    /// `[B, T, state_dim]`; `None` only for an ACT without a state input.
    pub state: Option<Tensor<3>>,
    /// `[B, T, n_cameras, 3, H, W]`, cameras in the network's order, already normalized the
    /// way the network was trained (ImageNet statistics for this project's checkpoints).
    pub images: Tensor<6>,
    /// DP only: the prior sample `[B, horizon, action_dim]`; `None` draws it from the seed.
    pub noise: Option<Tensor<3>>,
    /// DP only: the seed of every random draw when `noise` is `None` (and of DDPM's per-step
    /// noise); ignored by ACT.
    pub seed: u64,
}

impl Network {
    /// ACT, wrapped for inference (its trunk folded when it uses frozen batch norm).
    pub fn act(model: zm_model::act::Act) -> Self {
        Self::Act(Box::new(ActNetwork::new(model)))
    }

    /// The same network on burn's own modules only (no folded fast path).
    pub fn into_reference(self) -> Self {
        match self {
            Self::Act(m) => Self::Act(Box::new(ActNetwork::reference(m.model().clone()))),
            other => other,
        }
    }

    /// Which network this is.
    pub fn arch(&self) -> Arch {
        match self {
            Self::Act(_) => Arch::Act,
            Self::Diffusion(_) => Arch::Diffusion,
        }
    }

    /// Size of the state input (0: none).
    pub fn state_dim(&self) -> usize {
        match self {
            Self::Act(m) => m.config().state_dim,
            Self::Diffusion(m) => m.config().state_dim,
        }
    }

    /// Size of one action.
    pub fn action_dim(&self) -> usize {
        match self {
            Self::Act(m) => m.config().action_dim,
            Self::Diffusion(m) => m.config().action_dim,
        }
    }

    /// Images per observation.
    pub fn n_cameras(&self) -> usize {
        match self {
            Self::Act(m) => m.config().n_cameras,
            Self::Diffusion(m) => m.config().num_cameras,
        }
    }

    /// Observations per input, oldest first: DP's `n_obs_steps` (its global conditioning is
    /// sized for that many), 1 for ACT.
    pub fn n_obs_steps(&self) -> usize {
        match self {
            Self::Act(_) => 1,
            Self::Diffusion(m) => m.config().n_obs_steps,
        }
    }

    /// The device the weights live on (inputs go there too).
    pub fn device(&self) -> Device {
        let devices = match self {
            Self::Act(m) => m.model().devices(),
            Self::Diffusion(m) => m.devices(),
        };
        devices.into_iter().next().unwrap_or_else(Device::flex)
    }

    /// Steps of [`forward`](Self::forward)'s output: ACT's chunk, DP's whole horizon.
    pub fn output_steps(&self) -> usize {
        match self {
            Self::Act(m) => m.config().chunk_size,
            Self::Diffusion(m) => m.config().horizon,
        }
    }

    /// The steps of the output that are executed: `(first, count)`. ACT: the whole chunk. DP:
    /// `n_action_steps` from step `n_obs_steps − 1` (LeRobot's `generate_actions`).
    pub fn executed_steps(&self) -> (usize, usize) {
        match self {
            Self::Act(m) => (0, m.config().chunk_size),
            Self::Diffusion(m) => (m.config().n_obs_steps - 1, m.config().n_action_steps),
        }
    }

    /// `[H, W]` the network requires, if it requires one (DP's SpatialSoftmax grid is sized to
    /// its image; ACT takes any size).
    pub fn required_image_hw(&self) -> Option<[usize; 2]> {
        match self {
            Self::Act(_) => None,
            Self::Diffusion(m) => {
                let [_, h, w] = m.config().image_shape;
                Some([h, w])
            }
        }
    }

    /// Run the network: `[B, output_steps, action_dim]` normalized actions (ACT: the chunk with
    /// z = 0; DP: LeRobot's `conditional_sample`, the whole denoised horizon).
    pub fn forward(&self, input: NormalizedInput) -> Result<Tensor<3>, InferError> {
        self.check(&input)?;
        Ok(match self {
            Self::Act(m) => {
                // `check` made T = 1: ACT observes one step.
                let [b, _, n, c, h, w] = input.images.dims();
                let state = input.state.map(|s| s.reshape([b, self.state_dim()]));
                m.forward_inference(input.images.reshape([b, n, c, h, w]), state)?
            }
            Self::Diffusion(m) => {
                let state = input
                    .state
                    .ok_or_else(|| InferError::MissingInput("observation.state".into()))?;
                let observation = DiffusionObservation {
                    state,
                    images: input.images,
                };
                let cond = m.global_conditioning(&observation, &[]);
                match input.noise {
                    Some(noise) => m.conditional_sample(cond, noise),
                    None => m.conditional_sample_seeded(cond, input.seed),
                }
            }
        })
    }

    /// Every shape and value check of [`forward`](Self::forward).
    pub fn check(&self, input: &NormalizedInput) -> Result<(), InferError> {
        let dims = input.images.dims();
        let [b, t, n, c, h, w] = dims;
        let steps = self.n_obs_steps();
        let hw_ok = self.required_image_hw().is_none_or(|r| r == [h, w]);
        if b == 0 || t != steps || n != self.n_cameras() || c != 3 || h == 0 || w == 0 || !hw_ok {
            let hw = match self.required_image_hw() {
                Some([h, w]) => format!("{h}, {w}"),
                None => "H, W".into(),
            };
            return Err(InferError::InputShape {
                name: "observation.images".into(),
                shape: dims.to_vec(),
                expected: format!("[B ≥ 1, {steps}, {}, 3, {hw}]", self.n_cameras()),
            });
        }
        check_finite("observation.images", &input.images)?;
        match (&input.state, self.state_dim()) {
            (None, 0) => {}
            (Some(s), n) if n > 0 && s.dims() == [b, t, n] => check_finite("observation.state", s)?,
            (None, _) => return Err(InferError::MissingInput("observation.state".into())),
            (Some(s), n) => {
                return Err(InferError::InputShape {
                    name: "observation.state".into(),
                    shape: s.dims().to_vec(),
                    expected: format!("[{b}, {t}, {n}]"),
                });
            }
        }
        if let (Self::Diffusion(_), Some(noise)) = (self, &input.noise) {
            let want = [b, self.output_steps(), self.action_dim()];
            if noise.dims() != want {
                return Err(InferError::InputShape {
                    name: "noise".into(),
                    shape: noise.dims().to_vec(),
                    expected: format!("{want:?}"),
                });
            }
            check_finite("noise", noise)?;
        }
        Ok(())
    }
}

fn check_finite<const D: usize>(name: &str, t: &Tensor<D>) -> Result<(), InferError> {
    let finite = t.clone().is_finite().all().into_scalar::<bool>();
    if finite {
        Ok(())
    } else {
        Err(InferError::NonFiniteInput(name.to_owned()))
    }
}

/// A host tensor as burn data (row-major values + shape).
pub fn host_tensor<const D: usize>(
    values: Vec<f32>,
    shape: [usize; D],
    device: &burn::tensor::Device,
) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values, shape), device)
}
