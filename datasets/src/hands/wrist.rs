//! The 6-D wrist pose of a frame: which hand, where its wrist is, how it is turned.
//!
//! As in the official code: the position is the wrist joint `joints[0]` in camera metres, and the
//! orientation is `global_orient · M` with M = [[0,0,−1],[0,1,0],[1,0,0]], which turns MANO's hand
//! axes into the gripper axes the robot uses. The official code feeds a left hand's
//! `global_orient` in as HaMeR gives it, i.e. still mirrored (HaMeR sees left hands through a
//! flipped crop); `expected_qpos.json` is reproduced exactly only that way, for the six left-hand
//! examples too. [`WristConvention::Fixed`] undoes the mirror first, F·R·F with F = diag(−1,1,1).

use std::fmt;
use std::str::FromStr;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::{CONTACT_ABSENT, CONTACT_FURNITURE, CONTACT_PORTABLE, FrameHands, Hand, Side};
use zm_core::pose::{Pose, euler_xyz, pose_from_matrix};

/// A wrist farther than this from the camera is a failed reconstruction (official code).
pub const MAX_WRIST_DISTANCE_M: f64 = 2.0;

/// MANO hand axes → gripper axes: the right factor of the official orientation.
pub fn hand_to_gripper_axes() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, -1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0)
}

/// The mirror of HaMeR's flipped crop in camera coordinates, F = diag(−1, 1, 1).
pub fn mirror_x() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0))
}

/// How a left hand's orientation is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum WristConvention {
    /// The official code, defect included: a left hand's `global_orient` is used still mirrored.
    /// Use it to reproduce or continue official datasets and checkpoints.
    Zeromimic,
    /// Left hands are un-mirrored (F·R·F) before the axis change, so both hands' orientations
    /// are true rotations of the hand in the camera frame. Right hands are the same as
    /// [`WristConvention::Zeromimic`].
    #[default]
    Fixed,
}

impl WristConvention {
    pub const ALL: [WristConvention; 2] = [WristConvention::Zeromimic, WristConvention::Fixed];

    pub fn name(self) -> &'static str {
        match self {
            WristConvention::Zeromimic => "zeromimic",
            WristConvention::Fixed => "fixed",
        }
    }
}

impl fmt::Display for WristConvention {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown wrist convention '{0}': expected zeromimic or fixed")]
pub struct UnknownWristConvention(pub String);

impl FromStr for WristConvention {
    type Err = UnknownWristConvention;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        WristConvention::ALL
            .into_iter()
            .find(|c| c.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| UnknownWristConvention(s.to_owned()))
    }
}

/// The wrist of the chosen hand in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct WristPose {
    pub side: Side,
    /// `T_c,wrist`: maps wrist-frame points into the camera frame (OpenCV, metres); its
    /// translation is the wrist joint, its rotation the gripper-axes orientation.
    pub pose: Pose,
    pub confidence: f64,
    /// The hand's 100DOH contact state, when the input has one.
    pub contact: Option<i32>,
}

impl WristPose {
    /// The official qpos `(x, y, z, α, β, γ)` with scipy's extrinsic-xyz Euler angles.
    pub fn qpos_euler(&self) -> [f64; 6] {
        let t = self.pose.translation.vector;
        let [a, b, g] = euler_xyz(&self.pose.rotation);
        [t.x, t.y, t.z, a, b, g]
    }
}

/// Why a frame gives no wrist pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NoWrist {
    #[error("no hand detected")]
    NoHand,
    #[error("wrist {distance:.3} m from the camera (more than {MAX_WRIST_DISTANCE_M} m)")]
    TooFar { distance: f64 },
    #[error("the hand reconstruction has a non-finite number")]
    NonFinite,
}

/// The official hand choice: a single hand is used as it is; of two, prefer a hand whose contact
/// state is 3 (portable object) or 4 (furniture), then the lower contact value, then the higher
/// confidence. A missing contact state counts as −1 (absent). On a full tie the right hand wins.
pub fn choose_hand(hands: &FrameHands) -> Option<Side> {
    match (&hands.left, &hands.right) {
        (None, None) => None,
        (Some(_), None) => Some(Side::Left),
        (None, Some(_)) => Some(Side::Right),
        (Some(left), Some(right)) => {
            let left_wins = preference(hands, left).is_gt_than(&preference(hands, right));
            Some(if left_wins { Side::Left } else { Side::Right })
        }
    }
}

/// What the hand choice compares, best first in each field.
struct Preference {
    holds_object: bool,
    contact: i32,
    confidence: f64,
}

impl Preference {
    /// Lexicographic: holding an object, then lower contact, then higher confidence.
    fn is_gt_than(&self, other: &Preference) -> bool {
        self.holds_object
            .cmp(&other.holds_object)
            .then(other.contact.cmp(&self.contact))
            .then(self.confidence.total_cmp(&other.confidence))
            .is_gt()
    }
}

fn preference(hands: &FrameHands, hand: &Hand) -> Preference {
    let contact = hands.contact(hand.side).unwrap_or(CONTACT_ABSENT);
    Preference {
        holds_object: contact == CONTACT_PORTABLE || contact == CONTACT_FURNITURE,
        contact,
        // A NaN confidence must not win: total_cmp would rank it above every number.
        confidence: if hand.confidence.is_nan() {
            f64::NEG_INFINITY
        } else {
            hand.confidence
        },
    }
}

/// The wrist pose of the officially chosen hand ([`choose_hand`]).
pub fn wrist_pose(hands: &FrameHands, convention: WristConvention) -> Result<WristPose, NoWrist> {
    let side = choose_hand(hands).ok_or(NoWrist::NoHand)?;
    wrist_pose_of(hands, side, convention)
}

/// The wrist pose of a given hand, for callers that keep one hand through a clip.
pub fn wrist_pose_of(
    hands: &FrameHands,
    side: Side,
    convention: WristConvention,
) -> Result<WristPose, NoWrist> {
    let hand = hands.hand(side).ok_or(NoWrist::NoHand)?;
    let position = Vector3::from(hand.joints[0]);
    if !position
        .iter()
        .chain(hand.global_orient.iter())
        .all(|x| x.is_finite())
    {
        return Err(NoWrist::NonFinite);
    }
    let distance = position.norm();
    if distance > MAX_WRIST_DISTANCE_M {
        return Err(NoWrist::TooFar { distance });
    }
    Ok(WristPose {
        side,
        pose: pose_from_matrix(position, &wrist_orientation(hand, convention)),
        confidence: hand.confidence,
        contact: hands.contact(side),
    })
}

/// The wrist orientation matrix in the camera frame, before re-orthonormalization.
pub fn wrist_orientation(hand: &Hand, convention: WristConvention) -> Matrix3<f64> {
    let global_orient = match (hand.side, convention) {
        (Side::Left, WristConvention::Fixed) => mirror_x() * hand.global_orient * mirror_x(),
        _ => hand.global_orient,
    };
    global_orient * hand_to_gripper_axes()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hands::JOINT_COUNT;

    fn hand(side: Side, confidence: f64, wrist: [f64; 3]) -> Hand {
        let mut joints = [[0.0; 3]; JOINT_COUNT];
        joints[0] = wrist;
        Hand {
            side,
            joints,
            global_orient: *nalgebra::Rotation3::from_euler_angles(0.4, -0.2, 1.1).matrix(),
            confidence,
        }
    }

    fn both(contact_left: Option<i32>, contact_right: Option<i32>, conf: (f64, f64)) -> FrameHands {
        FrameHands {
            left: Some(hand(Side::Left, conf.0, [0.0, 0.0, 0.5])),
            right: Some(hand(Side::Right, conf.1, [0.1, 0.0, 0.5])),
            contact_left,
            contact_right,
        }
    }

    #[test]
    fn hand_choice_follows_the_official_order() {
        // A single hand is used whatever its contact or confidence.
        let only_left = FrameHands {
            left: Some(hand(Side::Left, 0.0, [0.0, 0.0, 0.5])),
            contact_left: Some(0),
            ..FrameHands::default()
        };
        assert_eq!(choose_hand(&only_left), Some(Side::Left));
        assert_eq!(choose_hand(&FrameHands::default()), None);
        // Holding something beats confidence.
        assert_eq!(
            choose_hand(&both(Some(3), Some(-1), (4.0, 21.0))),
            Some(Side::Left)
        );
        assert_eq!(
            choose_hand(&both(Some(0), Some(4), (9.0, 1.0))),
            Some(Side::Right)
        );
        // Both holding: the lower state (3 portable over 4 furniture).
        assert_eq!(
            choose_hand(&both(Some(4), Some(3), (9.0, 1.0))),
            Some(Side::Right)
        );
        // Neither holding: the lower state, then confidence.
        assert_eq!(
            choose_hand(&both(Some(1), Some(0), (9.0, 1.0))),
            Some(Side::Right)
        );
        assert_eq!(
            choose_hand(&both(Some(0), Some(0), (9.0, 1.0))),
            Some(Side::Left)
        );
        assert_eq!(
            choose_hand(&both(None, None, (1.0, 2.0))),
            Some(Side::Right)
        );
        // A missing state counts as absent (−1), which is lower than none (0).
        assert_eq!(
            choose_hand(&both(None, Some(0), (1.0, 2.0))),
            Some(Side::Left)
        );
    }

    #[test]
    fn far_and_non_finite_wrists_are_typed_rejections() {
        let mut hands = both(Some(3), None, (1.0, 1.0));
        hands.left.as_mut().unwrap().joints[0] = [1.5, 0.0, 1.5];
        match wrist_pose(&hands, WristConvention::Fixed) {
            Err(NoWrist::TooFar { distance }) => assert!((distance - 4.5f64.sqrt()).abs() < 1e-12),
            other => panic!("expected TooFar, got {other:?}"),
        }
        hands.left.as_mut().unwrap().global_orient[(1, 2)] = f64::NAN;
        assert_eq!(
            wrist_pose(&hands, WristConvention::Zeromimic),
            Err(NoWrist::NonFinite)
        );
        assert_eq!(
            wrist_pose(&FrameHands::default(), WristConvention::Fixed),
            Err(NoWrist::NoHand)
        );
    }

    #[test]
    fn conventions_parse_and_print() {
        for c in WristConvention::ALL {
            assert_eq!(c.to_string().parse::<WristConvention>(), Ok(c));
            let json = serde_json::to_string(&c).unwrap();
            assert_eq!(json, format!("\"{c}\""));
        }
        assert_eq!("Fixed".parse(), Ok(WristConvention::Fixed));
        assert!("mirrored".parse::<WristConvention>().is_err());
    }
}
