//! `manifest.json`: what a curated dataset holds and how it was made.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::DatasetError;
use super::stats::FeatureStats;
use crate::taxonomy::Skill;
use zm_core::action::ActionRepr;
use zm_core::camera::Intrinsics;

/// Bumped whenever the layout or the meaning of a column changes.
pub const FORMAT_VERSION: u32 = 1;
pub const MANIFEST_FILE: &str = "manifest.json";
pub const SAMPLES_FILE: &str = "samples.parquet";
pub const REPORT_FILE: &str = "report.json";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format_version: u32,
    pub skill: Skill,
    pub action_repr: ActionRepr,
    /// Future steps per sample (the policy's chunk size n).
    pub chunk: usize,
    /// Source frames between two chunk steps.
    pub stride: usize,
    /// Whether future poses were re-expressed in the current camera through the SfM cameras
    /// (`false` is the "w/o SfM" ablation: camera motion ignored).
    pub sfm: bool,
    pub image_width: u32,
    pub image_height: u32,
    pub samples: u64,
    pub clips: Vec<ClipInfo>,
    pub stats: DatasetStats,
    /// SHA-256 of every file in the dataset, by path relative to the dataset root.
    pub files: BTreeMap<String, String>,
    /// Free-form provenance: the tool version, curation options and seed.
    #[serde(default)]
    pub provenance: serde_json::Value,
}

/// One curated clip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipInfo {
    pub clip_index: u32,
    pub narration_id: String,
    pub video_id: String,
    /// The goal image, relative to the dataset root (the clip's last kept frame).
    pub goal_image: String,
    pub samples: u64,
    /// COLMAP units per metre, as estimated for the clip's video.
    pub scale: f64,
    /// The camera, resized to the dataset's image size.
    pub intrinsics: Intrinsics,
}

/// Normalization statistics over the whole dataset. Training recomputes them over its own
/// split; these describe the dataset and serve `inspect`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetStats {
    /// The policy state (the current pose), 6 components.
    pub state: FeatureStats,
    /// The action chunk, `chunk × 6` components in step-major order; padded steps excluded.
    pub action: FeatureStats,
}

impl Manifest {
    pub fn read(dir: &Path) -> Result<Self, DatasetError> {
        let path = dir.join(MANIFEST_FILE);
        let bytes = std::fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
        let manifest: Manifest =
            serde_json::from_slice(&bytes).map_err(|e| DatasetError::Field {
                path: path.clone(),
                field: format!("line {} column {}", e.line(), e.column()),
                message: e.to_string(),
            })?;
        if manifest.format_version != FORMAT_VERSION {
            return Err(DatasetError::Version {
                path,
                found: manifest.format_version,
                expected: FORMAT_VERSION,
            });
        }
        Ok(manifest)
    }
}
