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
    /// The narration's free text (`open drawer`); empty in datasets curated before it was kept.
    #[serde(default)]
    pub narration: String,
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
        manifest
            .check()
            .map_err(|(field, message)| DatasetError::Field {
                path,
                field,
                message,
            })?;
        Ok(manifest)
    }

    /// The invariants every written manifest holds: positive sizes, per-clip sample counts that
    /// add up, cameras and scales that are finite and positive, statistics as wide as the
    /// features. A manifest that breaks one is damaged; the error names the field.
    fn check(&self) -> Result<(), (String, String)> {
        let fail = |field: &str, message: String| Err((field.to_string(), message));
        for (field, value) in [
            ("chunk", self.chunk),
            ("stride", self.stride),
            ("image_width", self.image_width as usize),
            ("image_height", self.image_height as usize),
        ] {
            if value == 0 {
                return fail(field, "must be at least 1".into());
            }
        }
        if self.chunk > MAX_CHUNK {
            return fail("chunk", format!("{} is over {MAX_CHUNK}", self.chunk));
        }
        let per_clip = self
            .clips
            .iter()
            .try_fold(0u64, |sum, c| sum.checked_add(c.samples));
        if per_clip != Some(self.samples) {
            return fail(
                "samples",
                format!(
                    "{} samples, but the clips do not hold that many",
                    self.samples
                ),
            );
        }
        for (i, c) in self.clips.iter().enumerate() {
            if c.clip_index as usize != i {
                return fail(
                    &format!("clips[{i}].clip_index"),
                    format!("is {}", c.clip_index),
                );
            }
            c.check()
                .or_else(|(field, message)| fail(&format!("clips[{i}].{field}"), message))?;
        }
        for (name, stats, dim) in [
            ("stats.state", &self.stats.state, 6),
            ("stats.action", &self.stats.action, self.chunk * 6),
        ] {
            let lanes = [&stats.mean, &stats.std, &stats.min, &stats.max];
            if lanes.iter().any(|v| v.len() != dim) {
                return fail(name, format!("must have {dim} components"));
            }
            if stats.std.iter().any(|v| *v < 0.0) {
                return fail(name, "a negative std".into());
            }
        }
        Ok(())
    }
}

impl ClipInfo {
    /// A clip's own invariants: a finite positive scale and a camera with positive sizes and
    /// focal lengths. On failure, the field (relative to the clip) and why.
    pub fn check(&self) -> Result<(), (String, String)> {
        let k = &self.intrinsics;
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(("scale".into(), "must be finite and > 0".into()));
        }
        let finite = [k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite());
        if !finite || k.fx <= 0.0 || k.fy <= 0.0 || k.width == 0 || k.height == 0 {
            return Err((
                "intrinsics".into(),
                "sizes and focal lengths must be positive, all values finite".into(),
            ));
        }
        Ok(())
    }
}

/// The longest chunk a manifest may declare: far above any policy's, low enough that the
/// column widths derived from it (`chunk × 6`) cannot overflow.
pub const MAX_CHUNK: usize = 1 << 16;
