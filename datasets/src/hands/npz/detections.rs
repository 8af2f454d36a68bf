//! [`HamerDetections`]: every detection of one frame as stored, and the choice of the best
//! one per side as a [`FrameHands`].

use nalgebra::Matrix3;

use super::DEFAULT_CONFIDENCE;
use crate::hands::{FrameHands, Hand, JOINT_COUNT, Side};

/// HaMeR's detections of one frame, exactly as stored (left hands still mirrored).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HamerDetections {
    /// `pred_keypoints_3d`, in HaMeR's (for left hands mirrored) hand-centred frame.
    pub keypoints_3d: Vec<[[f64; 3]; JOINT_COUNT]>,
    /// `pred_cam_t_full`, already in the true (unflipped) camera.
    pub cam_t_full: Vec<[f64; 3]>,
    pub global_orient: Vec<Matrix3<f64>>,
    pub is_right: Vec<bool>,
    pub confidence: Option<Vec<f64>>,
    pub contact: Option<Vec<i32>>,
}

impl HamerDetections {
    pub fn len(&self) -> usize {
        self.is_right.len()
    }

    pub fn is_empty(&self) -> bool {
        self.is_right.is_empty()
    }

    fn confidence_of(&self, i: usize) -> f64 {
        self.confidence
            .as_ref()
            .and_then(|c| c.get(i).copied())
            .unwrap_or(DEFAULT_CONFIDENCE)
    }

    /// Camera-frame joints of detection `i` (see [`super`]'s docs for the left-hand mirror).
    pub fn camera_joints(&self, i: usize) -> Option<[[f64; 3]; JOINT_COUNT]> {
        let keypoints = self.keypoints_3d.get(i)?;
        let t = self.cam_t_full.get(i)?;
        let mirror = if *self.is_right.get(i)? { 1.0 } else { -1.0 };
        Some(keypoints.map(|k| [mirror * k[0] + t[0], k[1] + t[1], k[2] + t[2]]))
    }

    /// The best detection per side (highest confidence; the first on a tie; NaN never wins)
    /// as a [`FrameHands`], with its contact state when the file has one.
    pub fn to_frame_hands(&self) -> FrameHands {
        let mut frame = FrameHands::default();
        for side in [Side::Left, Side::Right] {
            let Some(best) = self.best_of(side) else {
                continue;
            };
            let hand = self
                .camera_joints(best)
                .zip(self.global_orient.get(best))
                .map(|(joints, orient)| Hand {
                    side,
                    joints,
                    global_orient: *orient,
                    confidence: self.confidence_of(best),
                });
            let contact = self.contact.as_ref().and_then(|c| c.get(best).copied());
            match side {
                Side::Left => (frame.left, frame.contact_left) = (hand, contact),
                Side::Right => (frame.right, frame.contact_right) = (hand, contact),
            }
        }
        frame
    }

    fn best_of(&self, side: Side) -> Option<usize> {
        let wanted = side == Side::Right;
        let mut best: Option<(usize, f64)> = None;
        for (i, _) in self
            .is_right
            .iter()
            .enumerate()
            .filter(|(_, r)| **r == wanted)
        {
            let confidence = self.confidence_of(i);
            let better = match best {
                None => true,
                // `>` keeps the first on ties and never prefers a NaN.
                Some((_, c)) => confidence > c || c.is_nan() && !confidence.is_nan(),
            };
            if better {
                best = Some((i, confidence));
            }
        }
        best.map(|(i, _)| i)
    }
}
