//! A checkpoint trained by `zm-train` (or a LeRobot one) as the executor's [`ChunkPolicy`].
//!
//! `zm_infer::Policy` does the preprocessing, normalization and decoding of training, so this
//! is only the adapter: errors become [`PolicyError`] and the policy's temporal ensembler is
//! reset at the start of every episode.

use std::path::{Path, PathBuf};

use image::RgbImage;
use zm_core::pose::Pose;
use zm_infer::{LoadOptions, Policy};

use crate::policy::{ChunkPolicy, PolicyError};

/// A loaded checkpoint.
#[derive(Debug)]
pub struct TrainedPolicy {
    policy: Policy,
    dir: PathBuf,
    name: String,
}

impl TrainedPolicy {
    /// Load `dir` with the default options: the checkpoint's own representation (a LeRobot
    /// checkpoint's from its `zeromimic_repr.json`, see [`zm_infer::repr_sidecar`]), images of
    /// the trained aspect ratio resized to the trained size.
    pub fn load(dir: &Path) -> Result<Self, PolicyError> {
        Self::load_with(dir, &LoadOptions::default())
    }

    pub fn load_with(dir: &Path, options: &LoadOptions) -> Result<Self, PolicyError> {
        let policy = Policy::load_with(dir, options).map_err(|e| PolicyError::Load {
            dir: dir.display().to_string(),
            reason: e.to_string(),
        })?;
        let info = policy.info();
        let name = format!("{} {}", info.arch.name(), info.representation.name());
        Ok(Self {
            policy,
            dir: dir.to_path_buf(),
            name,
        })
    }

    /// The checkpoint directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The wrapped inference policy.
    pub fn inner(&self) -> &Policy {
        &self.policy
    }
}

impl ChunkPolicy for TrainedPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&self) {
        self.policy.reset();
    }

    fn predict(
        &self,
        current: &RgbImage,
        goal: &RgbImage,
        pose_in_camera: &Pose,
    ) -> Result<Vec<Pose>, PolicyError> {
        self.policy
            .predict(current, goal, pose_in_camera)
            .map(|chunk| chunk.poses)
            .map_err(|e| PolicyError::Failed(e.to_string()))
    }
}
