//! `synth_truth.json`: the generator's ground truth, for tests and `inspect` only (a real EPIC
//! root has none). Poses are `[qw, qx, qy, qz, x, y, z]` (`qw ≥ 0`) in the generator's metric
//! world frame; the EPIC-Fields file of the same video stores `t_cw_metric` with its
//! translation multiplied by `scale`.

use std::collections::BTreeMap;
use std::io;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::skill::SynthSkill;
use crate::error::{ReadError, read_file};
use zm_core::pose::{Pose, pose_from_colmap, pose_to_colmap};

/// The whole truth file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthTruth {
    pub seed: u64,
    pub fps: f64,
    /// Video id → its truth.
    pub videos: BTreeMap<String, VideoTruth>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VideoTruth {
    /// COLMAP units per metre: `colmap = scale · metric`.
    pub scale: f64,
    pub clips: Vec<ClipTruth>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipTruth {
    pub narration_id: String,
    pub skill: SynthSkill,
    pub start_frame: u64,
    pub stop_frame: u64,
    /// Frame → the true wrist pose `T_world_wrist` (the official wrist frame, `global_orient · M`,
    /// without detector noise), for every frame of the clip.
    pub wrist_world_metric: BTreeMap<u64, [f64; 7]>,
    /// Frame → the true metric `T_cw`, for every frame of the clip (registered or not).
    pub t_cw_metric: BTreeMap<u64, [f64; 7]>,
}

impl ClipTruth {
    /// The true `T_world_wrist` of a frame.
    pub fn wrist_pose(&self, frame: u64) -> Option<Pose> {
        self.wrist_world_metric.get(&frame).map(pose_from_vector)
    }

    /// The true metric `T_cw` of a frame.
    pub fn t_cw(&self, frame: u64) -> Option<Pose> {
        self.t_cw_metric.get(&frame).map(pose_from_vector)
    }
}

/// `[qw, qx, qy, qz, x, y, z]` of a pose (the translation of the transform, as COLMAP lays it out).
pub fn pose_vector(pose: &Pose) -> [f64; 7] {
    pose_to_colmap(pose)
}

pub fn pose_from_vector(v: &[f64; 7]) -> Pose {
    pose_from_colmap([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]])
}

pub fn read_truth(path: &Path) -> Result<SynthTruth, ReadError> {
    let bytes = read_file(path)?;
    serde_json::from_slice(&bytes).map_err(|e| ReadError::field(path, "(document)", e))
}

pub fn write_truth(path: &Path, truth: &SynthTruth) -> io::Result<()> {
    let bytes = serde_json::to_vec(truth)?;
    std::fs::write(path, bytes)
}
