//! Checkpoint directories of either kind, with the format detected from the files:
//!
//! - the project's own (`config.json` with a `format_version` + `model.bpk`), written by
//!   `zm-train` through [`zm_model::checkpoint`];
//! - LeRobot's (`config.json` without `format_version` + `model.safetensors`), imported with
//!   [`zm_model::lerobot`]. The arch is LeRobot's `type` field, or when a config has none (as
//!   `torch_ref.py` exports), the field only that arch has (`down_dims` / `dim_model`).

use std::path::Path;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use zm_model::checkpoint::{self, CheckpointMeta, NetworkConfig};
use zm_model::lerobot;

use crate::error::InferError;
use crate::network::Network;

/// Which of the two checkpoint layouts a directory holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CheckpointFormat {
    /// `config.json` (`format_version`, arch, representation, statistics) + `model.bpk`.
    Project,
    /// LeRobot's `config.json` + `model.safetensors`.
    Lerobot,
}

pub use zm_model::Arch;

/// What a directory was detected to hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Detected {
    /// The layout.
    pub format: CheckpointFormat,
    /// The network.
    pub arch: Arch,
}

/// A network loaded from either format, with what a caller needs to feed it.
#[derive(Debug)]
pub struct LoadedNetwork {
    /// The network, in normalized space.
    pub network: Network,
    /// Where it came from.
    pub detected: Detected,
    /// Image input names, in the order the network takes the cameras
    /// (`observation.images.current`, `observation.images.goal` for ZeroMimic).
    pub camera_keys: Vec<String>,
    /// `[H, W]` of the images the network was trained on.
    pub image_hw: [usize; 2],
    /// The project checkpoint's `config.json` (representation, statistics); `None` for LeRobot.
    pub project_meta: Option<CheckpointMeta>,
}

/// The camera names of a project checkpoint: ZeroMimic's `current`, `goal` for two cameras,
/// `0`, `1`, ... otherwise (the project format does not store names).
pub fn project_camera_keys(n_cameras: usize) -> Vec<String> {
    match n_cameras {
        2 => vec![
            "observation.images.current".into(),
            "observation.images.goal".into(),
        ],
        n => (0..n).map(|i| format!("observation.images.{i}")).collect(),
    }
}

/// Only the fields detection needs; everything else in the file is ignored here.
#[derive(Deserialize)]
struct ConfigProbe {
    format_version: Option<u32>,
    #[serde(rename = "type")]
    kind: Option<String>,
    down_dims: Option<serde_json::Value>,
    dim_model: Option<serde_json::Value>,
    arch: Option<String>,
}

/// Detect the layout and network of `dir` from its files, without loading weights.
pub fn detect(dir: &Path) -> Result<Detected, InferError> {
    let config = dir.join(checkpoint::CONFIG_FILE);
    let not = |why: String| InferError::NotACheckpoint {
        dir: dir.to_owned(),
        why,
    };
    if !config.is_file() {
        return Err(not(format!("no {}", config.display())));
    }
    let text = std::fs::read_to_string(&config).map_err(InferError::io(&config))?;
    let probe: ConfigProbe = serde_json::from_str(&text)
        .map_err(|e| not(format!("{}: not a JSON object: {e}", config.display())))?;
    if probe.format_version.is_some() {
        let arch = match probe.arch.as_deref() {
            Some("act") => Arch::Act,
            Some("diffusion") => Arch::Diffusion,
            other => return Err(not(format!("project config with arch {other:?}"))),
        };
        return Ok(Detected {
            format: CheckpointFormat::Project,
            arch,
        });
    }
    let weights = dir.join("model.safetensors");
    if !weights.is_file() {
        return Err(not(format!(
            "config.json has no format_version (not a project checkpoint) and there is no {}",
            weights.display()
        )));
    }
    let arch = match (probe.kind.as_deref(), &probe.down_dims, &probe.dim_model) {
        (Some("act"), _, _) => Arch::Act,
        (Some("diffusion"), _, _) => Arch::Diffusion,
        (Some(other), _, _) => {
            return Err(not(format!(
                "LeRobot policy type `{other}` (only act and diffusion)"
            )));
        }
        (None, Some(_), None) => Arch::Diffusion,
        (None, None, Some(_)) => Arch::Act,
        (None, _, _) => {
            return Err(not(
                "LeRobot config.json without `type`, and neither ACT's nor DP's fields".into(),
            ));
        }
    };
    Ok(Detected {
        format: CheckpointFormat::Lerobot,
        arch,
    })
}

/// Load the network of `dir` (either format) onto `device`.
pub fn load_network(dir: &Path, device: &Device) -> Result<LoadedNetwork, InferError> {
    let detected = detect(dir)?;
    match detected.format {
        CheckpointFormat::Project => load_project(dir, device, detected),
        CheckpointFormat::Lerobot => load_lerobot(dir, device, detected),
    }
}

fn load_project(
    dir: &Path,
    device: &Device,
    detected: Detected,
) -> Result<LoadedNetwork, InferError> {
    let loaded = checkpoint::load(dir, device)?;
    let meta = loaded.meta;
    let n_cameras = match &meta.network {
        NetworkConfig::Act(c) => c.n_cameras,
        NetworkConfig::Diffusion(c) => c.num_cameras,
    };
    let network = match loaded.network {
        checkpoint::Network::Act(m) => Network::act(*m),
        checkpoint::Network::Diffusion(m) => Network::Diffusion(m),
    };
    Ok(LoadedNetwork {
        network,
        detected,
        camera_keys: project_camera_keys(n_cameras),
        image_hw: [meta.image_size.height, meta.image_size.width],
        project_meta: Some(meta),
    })
}

fn load_lerobot(
    dir: &Path,
    device: &Device,
    detected: Detected,
) -> Result<LoadedNetwork, InferError> {
    let (network, camera_keys, image_hw) = match detected.arch {
        Arch::Act => {
            let imported = lerobot::act::load_act(dir, device)?;
            let hw = match imported.image_shape[..] {
                [_, h, w] => [h, w],
                _ => [0, 0],
            };
            (Network::act(imported.model), imported.camera_keys, hw)
        }
        Arch::Diffusion => {
            let imported = lerobot::diffusion::load_diffusion(dir, device)?;
            let [_, h, w] = imported.policy.config().image_shape;
            (
                Network::Diffusion(Box::new(imported.policy)),
                imported.camera_keys,
                [h, w],
            )
        }
    };
    Ok(LoadedNetwork {
        network,
        detected,
        camera_keys,
        image_hw,
        project_meta: None,
    })
}
