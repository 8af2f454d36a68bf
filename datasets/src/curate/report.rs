//! The curation report: what was kept, what was dropped, and why.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::scale::ScaleEstimate;

/// Why a frame or a sample did not make it into the dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DropReason {
    /// No hand reconstruction file for the frame.
    NoHandFile,
    /// The hand file could not be read.
    BadHandFile,
    /// The file has no hand.
    NoHand,
    /// The wrist is more than 2 m from the camera.
    TooFar,
    NonFinite,
    LowConfidence,
    /// The frame has no camera in the EPIC-Fields file.
    Unregistered,
    /// Before the first hand–object contact (the policy is post-grasp).
    BeforeContact,
    /// The wrist jumps away from its neighbours.
    ImplausibleJump,
    /// The frame's JPEG is missing or does not decode.
    BadFrameImage,
    /// No future step to predict (the last kept frame of a clip).
    NoFuture,
}

/// What happened to one clip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipReport {
    pub narration_id: String,
    pub video_id: String,
    pub frames: u64,
    pub samples: u64,
    pub dropped: BTreeMap<DropReason, u64>,
    /// Set when the whole clip was skipped.
    pub skipped: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct CurationReport {
    pub skill: String,
    pub clips_found: usize,
    pub clips_kept: usize,
    pub samples: u64,
    pub frames_seen: u64,
    pub dropped: BTreeMap<DropReason, u64>,
    pub scale_estimates: BTreeMap<String, ScaleEstimate>,
    pub clips: Vec<ClipReport>,
    pub stride: usize,
    pub fps: BTreeMap<String, f64>,
    pub seconds: f64,
}

impl CurationReport {
    pub fn add_clip(&mut self, clip: ClipReport) {
        self.frames_seen += clip.frames;
        self.samples += clip.samples;
        if clip.skipped.is_none() && clip.samples > 0 {
            self.clips_kept += 1;
        }
        for (reason, n) in &clip.dropped {
            *self.dropped.entry(*reason).or_default() += n;
        }
        self.clips.push(clip);
    }

    /// A few lines for a terminal.
    pub fn human(&self) -> String {
        let mut out = format!(
            "{}: {} of {} clips kept, {} samples from {} frames (stride {})\n",
            self.skill,
            self.clips_kept,
            self.clips_found,
            self.samples,
            self.frames_seen,
            self.stride
        );
        for (reason, n) in &self.dropped {
            out += &format!(
                "  dropped {n:>6}  {}\n",
                serde_json::to_value(reason)
                    .map(|v| v.as_str().unwrap_or_default().to_string())
                    .unwrap_or_default()
            );
        }
        for (video, est) in &self.scale_estimates {
            out += &format!(
                "  scale {video}: {:.4} SfM units/m from {} frames (MAD {:.1} %)\n",
                est.scale,
                est.support,
                100.0 * est.relative_mad
            );
        }
        for clip in self.clips.iter().filter(|c| c.skipped.is_some()) {
            out += &format!(
                "  skipped {}: {}\n",
                clip.narration_id,
                clip.skipped.as_deref().unwrap_or("")
            );
        }
        out
    }
}
