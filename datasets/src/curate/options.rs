//! Curation settings, with the defaults the paper's data pipeline implies.

use serde::{Deserialize, Serialize};

use crate::format::DEFAULT_IMAGE_SIZE;
use crate::hands::wrist::WristConvention;
use zm_core::action::{ActionRepr, DEFAULT_CHUNK};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurateOptions {
    pub action_repr: ActionRepr,
    /// Future steps per sample (the paper's n = 10).
    pub chunk: usize,
    /// Source frames between chunk steps; `None` derives it from the video's frame rate and
    /// `step_seconds`.
    pub stride: Option<usize>,
    /// Time between chunk steps when the stride is derived.
    pub step_seconds: f64,
    /// Re-express future poses in the current camera through the SfM cameras. `false` is the
    /// "w/o SfM" ablation (the strengthened H2R): camera motion is ignored.
    pub sfm: bool,
    pub wrist_convention: WristConvention,
    /// Detections below this confidence are dropped.
    pub min_confidence: f64,
    /// A wrist further than this from the median of its neighbours is an implausible jump.
    pub max_jump_m: f64,
    /// Rotation counterpart of `max_jump_m`, in radians.
    pub max_jump_rad: f64,
    /// Gaps up to this many source frames are bridged by interpolation; longer ones end the
    /// chunk (padding) so no chunk crosses a long hole.
    pub max_gap_frames: u64,
    /// Keep only frames from the first hand–object contact on: the policy is post-grasp.
    pub from_contact: bool,
    /// Half-width, in pixels, of the window around the wrist pixel whose sparse points give the
    /// scene depth for the scale estimate.
    pub scale_window_px: f64,
    /// Half-width in log space of the ratio cluster taken as the touched surface (0.03 ≈ ±3 %).
    pub scale_bandwidth: f64,
    /// How long after each contact onset frames feed the scale estimate, in seconds.
    pub scale_onset_seconds: f64,
    pub image_size: (u32, u32),
    /// Replace an existing output dataset.
    pub overwrite: bool,
}

impl Default for CurateOptions {
    fn default() -> Self {
        Self {
            action_repr: ActionRepr::RelTRelO,
            chunk: DEFAULT_CHUNK,
            stride: None,
            step_seconds: 0.1,
            sfm: true,
            wrist_convention: WristConvention::Fixed,
            min_confidence: 0.5,
            max_jump_m: 0.08,
            max_jump_rad: 0.8,
            max_gap_frames: 6,
            from_contact: true,
            scale_window_px: 12.0,
            scale_onset_seconds: 0.2,
            scale_bandwidth: 0.03,
            image_size: DEFAULT_IMAGE_SIZE,
            overwrite: false,
        }
    }
}

impl CurateOptions {
    /// Contact frames per clip that feed the scale estimate, at `fps`.
    pub fn scale_onset_frames(&self, fps: f64) -> usize {
        ((self.scale_onset_seconds * fps).round() as usize).max(3)
    }
}
