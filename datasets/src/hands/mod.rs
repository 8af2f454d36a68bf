//! Hand reconstructions per frame (HaMeR output plus 100DOH contact states) and the 6-D wrist pose
//! the policies learn from.
//!
//! Two on-disk forms are read: the fixture schema `hands.json` ([`json`]) and HaMeR's own `.npz`
//! output keys ([`npz`]). Both end as a [`FrameHands`] whose joints are in the camera frame, in
//! metres, and whose `global_orient` is kept exactly as HaMeR gives it: for a left hand that is
//! still the rotation of the *mirrored* hand, because HaMeR runs left hands on a flipped crop.
//! Undoing the mirror is a choice of [`wrist::WristConvention`], made in one place.

pub mod json;
pub mod npz;
pub mod wrist;

use std::path::Path;

use nalgebra::Matrix3;

use crate::error::ReadError;

pub use json::{read_hands_json, write_hands_json};
pub use npz::{HamerDetections, NpzFloat, read_hamer_npz, read_hands_npz, write_hamer_npz};
pub use wrist::{NoWrist, WristConvention, WristPose, choose_hand, wrist_pose, wrist_pose_of};

/// The number of hand joints HaMeR predicts, in OpenPose order (0 is the wrist).
pub const JOINT_COUNT: usize = 21;

/// 100DOH contact state: the hand was not detected by the contact detector.
pub const CONTACT_ABSENT: i32 = -1;
/// 100DOH contact state: no contact.
pub const CONTACT_NONE: i32 = 0;
/// 100DOH contact state: touching oneself.
pub const CONTACT_SELF: i32 = 1;
/// 100DOH contact state: touching another person.
pub const CONTACT_OTHER: i32 = 2;
/// 100DOH contact state: holding a portable object.
pub const CONTACT_PORTABLE: i32 = 3;
/// 100DOH contact state: touching furniture (a drawer, a door).
pub const CONTACT_FURNITURE: i32 = 4;

/// Which hand.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// The key the fixture schema and `expected_qpos.json` use: `left_hand` / `right_hand`.
    pub fn key(self) -> &'static str {
        match self {
            Side::Left => "left_hand",
            Side::Right => "right_hand",
        }
    }

    pub fn other(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }
}

impl std::fmt::Display for Side {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Side::Left => "left",
            Side::Right => "right",
        })
    }
}

/// One reconstructed hand.
#[derive(Debug, Clone, PartialEq)]
pub struct Hand {
    pub side: Side,
    /// 21 joints in the camera frame (OpenCV), metres, OpenPose order; `joints[0]` is the wrist.
    /// For left hands the mirror of HaMeR's flipped crop is already undone here.
    pub joints: [[f64; 3]; JOINT_COUNT],
    /// HaMeR's `global_orient`, raw: for a left hand it is still the mirrored hand's rotation.
    pub global_orient: Matrix3<f64>,
    /// Detector confidence; only compared between the two hands of one frame.
    pub confidence: f64,
}

/// Everything known about the hands of one frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameHands {
    pub left: Option<Hand>,
    pub right: Option<Hand>,
    /// 100DOH contact state of the left hand (−1 absent … 4 furniture); `None` when the input
    /// carries no contact information for it.
    pub contact_left: Option<i32>,
    pub contact_right: Option<i32>,
}

impl FrameHands {
    pub fn hand(&self, side: Side) -> Option<&Hand> {
        match side {
            Side::Left => self.left.as_ref(),
            Side::Right => self.right.as_ref(),
        }
    }

    pub fn contact(&self, side: Side) -> Option<i32> {
        match side {
            Side::Left => self.contact_left,
            Side::Right => self.contact_right,
        }
    }
}

/// Whether `value` is one of the 100DOH contact states (−1 ..= 4).
pub fn is_contact_state(value: i64) -> bool {
    (i64::from(CONTACT_ABSENT)..=i64::from(CONTACT_FURNITURE)).contains(&value)
}

/// Reads a frame's hands from either form, chosen by extension: `.json` (the fixture schema) or
/// `.npz` (HaMeR's output keys).
pub fn read_hands(path: &Path) -> Result<FrameHands, ReadError> {
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match extension.as_deref() {
        Some("json") => read_hands_json(path),
        Some("npz") => read_hands_npz(path),
        _ => Err(ReadError::field(
            path,
            "(file name)",
            "unknown hands format: expected a .json or .npz file",
        )),
    }
}
