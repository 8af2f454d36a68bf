//! [`Policy`]: images + the current wrist pose in, a chunk of absolute wrist poses out.
//!
//! The pipeline is training's, step by step: both images through [`ImagePrep`] (trained size,
//! RGB/255, ImageNet statistics), the pose encoded as the representation's state and
//! normalized with the checkpoint's statistics, the network (ACT with z = 0, DP sampled from a
//! seed), the output denormalized and decoded by the checkpoint's [`ActionRepr`] into poses in
//! the current camera frame. Every input is checked and a non-finite output is an error.
//!
//! `predict` takes `&self` and the type is `Send + Sync`, so one policy can be shared by the
//! threads of a robot loop. The only mutable state, the optional temporal ensembler, sits
//! behind a mutex.

use std::path::Path;
use std::sync::{Mutex, PoisonError};
use zm_model::device::DeviceChoice;

use burn::tensor::Device;
use image::RgbImage;
use zm_core::action::ActionRepr;
use zm_core::pose::Pose;
use zm_model::checkpoint::{CheckpointError, Normalization};

use crate::checkpoint::{Arch, CheckpointFormat, LoadedNetwork, load_network};
use crate::chunk::Chunk;
use crate::ensemble::TemporalEnsembler;
use crate::error::InferError;
use crate::lerobot_stats::read_lerobot_stats;
use crate::network::{Network, NormalizedInput, host_tensor};
use crate::preprocess::{ImageNormalization, ImagePrep, ResizeRule};
use crate::repr_sidecar::lerobot_representation;

/// How to load and run a policy. `Default` is right for the project's checkpoints.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LoadOptions {
    /// Refuse a checkpoint of the other arch.
    pub expect_arch: Option<Arch>,
    /// Project checkpoints: refuse one trained with another representation. LeRobot
    /// checkpoints (which do not record one): the representation to decode with, required
    /// unless the directory holds a [`SIDECAR_FILE`](crate::repr_sidecar::SIDECAR_FILE)
    /// (and then it must agree with it).
    pub representation: Option<ActionRepr>,
    /// Statistics for a LeRobot checkpoint without a normalizer file (required then); refused
    /// for checkpoints that carry their own.
    pub normalization: Option<Normalization>,
    /// Image normalization for a LeRobot checkpoint without a normalizer file (default
    /// ImageNet); project checkpoints always use ImageNet, as `zm-train` does.
    pub image_normalization: Option<ImageNormalization>,
    /// What to do with images of another size than the trained one.
    pub resize: ResizeRule,
    /// Accept R = G = B images.
    pub allow_gray: bool,
    /// Turn on temporal ensembling with this coefficient (ACT uses 0.01).
    pub temporal_ensemble_coeff: Option<f64>,
    /// DP: the seed of the prior sample of every call.
    pub seed: u64,
    /// Where the network runs: burn's flex CPU backend (the default, with the deploy path's
    /// folded kernels), or a GPU backend this build has.
    pub device: DeviceChoice,
}

/// What a loaded policy is and how it feeds its network.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyInfo {
    /// ACT or DP.
    pub arch: Arch,
    /// Where it came from.
    pub format: CheckpointFormat,
    /// How its actions decode.
    pub representation: ActionRepr,
    /// State and action statistics (`None`: identity).
    pub normalization: Normalization,
    /// Per camera (current, goal).
    pub image_normalization: Vec<ImageNormalization>,
    /// `(width, height)` the network takes.
    pub image_size: (u32, u32),
    /// Input names of the cameras.
    pub camera_keys: Vec<String>,
    /// Poses per chunk.
    pub chunk_len: usize,
}

/// A loaded policy, ready to predict.
pub struct Policy {
    network: Network,
    device: Device,
    info: PolicyInfo,
    prep: Vec<ImagePrep>,
    seed: u64,
    ensembler: Option<Mutex<TemporalEnsembler>>,
}

impl std::fmt::Debug for Policy {
    /// The facts, not the weights.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Policy")
            .field("info", &self.info)
            .field("seed", &self.seed)
            .field("temporal_ensembling", &self.ensembler.is_some())
            .finish_non_exhaustive()
    }
}

impl Policy {
    /// Load a checkpoint directory (format detected) with default options.
    pub fn load(dir: &Path) -> Result<Self, InferError> {
        Self::load_with(dir, &LoadOptions::default())
    }

    /// Load with `options`, on `options.device`.
    pub fn load_with(dir: &Path, options: &LoadOptions) -> Result<Self, InferError> {
        let device = zm_model::device::open(options.device)?;
        let loaded = load_network(dir, &device)?;
        if let Some(expected) = options.expect_arch.filter(|a| *a != loaded.detected.arch) {
            return Err(InferError::WrongArch {
                expected: expected.name(),
                found: loaded.detected.arch.name(),
            });
        }
        let (representation, normalization, images) = match &loaded.project_meta {
            Some(meta) => project_facts(meta, &loaded, options)?,
            None => lerobot_facts(dir, &loaded, options)?,
        };
        let [h, w] = loaded.image_hw;
        let info = PolicyInfo {
            arch: loaded.detected.arch,
            format: loaded.detected.format,
            representation,
            normalization,
            image_normalization: images,
            image_size: (w as u32, h as u32),
            camera_keys: loaded.camera_keys,
            chunk_len: loaded.network.executed_steps().1,
        };
        Self::from_network(loaded.network, device, info, options)
    }

    /// A policy from a network already built (random weights for a benchmark, or weights baked
    /// into the executable), checked like a loaded one.
    pub fn from_network(
        network: Network,
        device: Device,
        info: PolicyInfo,
        options: &LoadOptions,
    ) -> Result<Self, InferError> {
        check_io(&network, &info)?;
        let (w, h) = info.image_size;
        let prep = info
            .image_normalization
            .iter()
            .map(|n| ImagePrep::new(w, h, *n, options.resize, options.allow_gray))
            .collect();
        let ensembler = options
            .temporal_ensemble_coeff
            .map(|c| Mutex::new(TemporalEnsembler::new(c, info.chunk_len)));
        Ok(Self {
            network,
            device,
            info,
            prep,
            seed: options.seed,
            ensembler,
        })
    }

    /// What this policy is.
    pub fn info(&self) -> &PolicyInfo {
        &self.info
    }

    /// The network.
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// Forget the ensembler's past predictions (start of an episode).
    pub fn reset(&self) {
        if let Some(e) = &self.ensembler {
            e.lock().unwrap_or_else(PoisonError::into_inner).reset();
        }
    }

    /// Predict the chunk for the `current` frame, the `goal` frame and the wrist pose in the
    /// current camera frame.
    pub fn predict(
        &self,
        current: &RgbImage,
        goal: &RgbImage,
        pose_in_camera: &Pose,
    ) -> Result<Chunk, InferError> {
        check_pose(pose_in_camera)?;
        let normalized = self.normalized_actions(current, goal, pose_in_camera)?;
        let mut chunk = self.decode(&normalized, pose_in_camera)?;
        if let Some(e) = &self.ensembler {
            let mut e = e.lock().unwrap_or_else(PoisonError::into_inner);
            chunk.ensembled = e.update(&chunk.poses);
        }
        Ok(chunk)
    }

    /// The network's whole output `[steps × action_dim]` in normalized space, checked finite.
    pub fn normalized_actions(
        &self,
        current: &RgbImage,
        goal: &RgbImage,
        pose_in_camera: &Pose,
    ) -> Result<Vec<f32>, InferError> {
        let (w, h) = self.info.image_size;
        let mut pixels = Vec::with_capacity(2 * 3 * (w * h) as usize);
        self.prep[0].write_chw("current", current, &mut pixels)?;
        self.prep[1].write_chw("goal", goal, &mut pixels)?;
        // One observation: a network observing `n_obs_steps` > 1 steps gets it repeated, as
        // LeRobot fills its observation queue with copies of an episode's first observation.
        let steps = self.network.n_obs_steps();
        let (h, w) = (h as usize, w as usize);
        let images = host_tensor(pixels.repeat(steps), [1, steps, 2, 3, h, w], &self.device);
        let state = (self.network.state_dim() > 0).then(|| {
            let raw = self.info.representation.state(pose_in_camera);
            let values: Vec<f32> = match &self.info.normalization.state {
                Some(stats) => stats.normalize(&raw).iter().map(|&v| v as f32).collect(),
                None => raw.iter().map(|&v| v as f32).collect(),
            };
            host_tensor(values.repeat(steps), [1, steps, raw.len()], &self.device)
        });
        let output = self.network.forward(NormalizedInput {
            state,
            images,
            noise: None,
            seed: self.seed,
        })?;
        let values = output
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| InferError::Usage(format!("network output is not f32: {e:?}")))?;
        let adim = self.network.action_dim();
        match values.iter().position(|v| !v.is_finite()) {
            Some(i) => Err(InferError::NonFiniteOutput {
                step: i / adim,
                component: i % adim,
            }),
            None => Ok(values),
        }
    }

    /// Denormalize the whole output, keep the executed steps, decode them.
    fn decode(&self, normalized: &[f32], current: &Pose) -> Result<Chunk, InferError> {
        let raw: Vec<f64> = normalized.iter().map(|&v| f64::from(v)).collect();
        let actions = match &self.info.normalization.action {
            Some(stats) => stats.denormalize(&raw),
            None => raw,
        };
        let (first, count) = self.network.executed_steps();
        let actions: Vec<[f64; 6]> = actions
            .chunks_exact(6)
            .skip(first)
            .take(count)
            .map(|a| std::array::from_fn(|i| a[i]))
            .collect();
        let repr = self.info.representation;
        let poses = repr.decode_chunk(current, &actions);
        for (step, p) in poses.iter().enumerate() {
            if !pose_is_finite(p) {
                return Err(InferError::NonFiniteOutput { step, component: 0 });
            }
        }
        Ok(Chunk {
            poses,
            actions,
            representation: repr,
            ensembled: None,
        })
    }
}

fn project_facts(
    meta: &zm_model::checkpoint::CheckpointMeta,
    loaded: &LoadedNetwork,
    options: &LoadOptions,
) -> Result<(ActionRepr, Normalization, Vec<ImageNormalization>), InferError> {
    if let Some(expected) = options
        .representation
        .filter(|r| *r != meta.action_representation)
    {
        return Err(CheckpointError::WrongRepresentation {
            expected,
            found: meta.action_representation,
        }
        .into());
    }
    if options.normalization.is_some() || options.image_normalization.is_some() {
        return Err(InferError::Usage(
            "a project checkpoint carries its own normalization; do not override it".into(),
        ));
    }
    let images = vec![ImageNormalization::ImageNet; loaded.camera_keys.len()];
    Ok((
        meta.action_representation,
        meta.normalization.clone(),
        images,
    ))
}

fn lerobot_facts(
    dir: &Path,
    loaded: &LoadedNetwork,
    options: &LoadOptions,
) -> Result<(ActionRepr, Normalization, Vec<ImageNormalization>), InferError> {
    let representation = lerobot_representation(dir, options.representation)?;
    let net = &loaded.network;
    let stats = read_lerobot_stats(dir, &loaded.camera_keys, net.state_dim(), net.action_dim())?;
    match (stats, &options.normalization) {
        (Some(stats), None) if options.image_normalization.is_none() => {
            Ok((representation, stats.normalization, stats.images))
        }
        (Some(stats), _) => Err(InferError::Usage(format!(
            "{} holds the checkpoint's statistics; do not override them",
            stats.file.display()
        ))),
        (None, Some(normalization)) => {
            let image = options
                .image_normalization
                .unwrap_or(ImageNormalization::ImageNet);
            let images = vec![image; loaded.camera_keys.len()];
            Ok((representation, normalization.clone(), images))
        }
        (None, None) => Err(InferError::MissingStats {
            dir: dir.to_owned(),
            why: "LeRobot checkpoint without policy_preprocessor_step_*_normalizer_processor\
                  .safetensors: pass the state/action statistics (LoadOptions::normalization)"
                .into(),
        }),
    }
}

/// The image-and-pose API needs a current and a goal camera, a 6-D pose state (or none) and
/// 6-D actions, with statistics of the network's sizes.
fn check_io(network: &Network, info: &PolicyInfo) -> Result<(), InferError> {
    let bad = |why: String| Err(InferError::Usage(why));
    if network.n_cameras() != 2 || info.image_normalization.len() != 2 {
        return bad(format!(
            "predict takes a current and a goal image; this network has {} cameras",
            network.n_cameras()
        ));
    }
    if !matches!(network.state_dim(), 0 | 6) || network.action_dim() != 6 {
        return bad(format!(
            "predict needs 6-D poses; this network has state {} and action {}",
            network.state_dim(),
            network.action_dim()
        ));
    }
    let (w, h) = info.image_size;
    if w == 0 || h == 0 {
        return bad("the checkpoint declares no image size".into());
    }
    if let Some(r) = network
        .required_image_hw()
        .filter(|r| *r != [h as usize, w as usize])
    {
        return bad(format!(
            "network images are {r:?}, the checkpoint says {h}×{w}"
        ));
    }
    let steps = network.output_steps();
    let stats_ok = |s: &Option<zm_model::checkpoint::FeatureStats>, n: usize, per: usize| {
        s.as_ref().is_none_or(|s| {
            let len: usize = s.shape().iter().product();
            len == n || len == n * per
        })
    };
    if !stats_ok(&info.normalization.state, network.state_dim(), 1)
        || !stats_ok(&info.normalization.action, 6, steps)
    {
        return bad("normalization statistics do not fit the network's sizes".into());
    }
    Ok(())
}

fn pose_is_finite(p: &Pose) -> bool {
    p.translation.vector.iter().all(|v| v.is_finite())
        && p.rotation.coords.iter().all(|v| v.is_finite())
}

fn check_pose(p: &Pose) -> Result<(), InferError> {
    if !pose_is_finite(p) {
        return Err(InferError::InvalidPose(format!(
            "translation {:?}, quaternion {:?}",
            p.translation.vector.as_slice(),
            p.rotation.coords.as_slice()
        )));
    }
    let norm = p.rotation.coords.norm();
    if (norm - 1.0).abs() > 1e-6 {
        return Err(InferError::InvalidPose(format!("quaternion norm {norm}")));
    }
    Ok(())
}
