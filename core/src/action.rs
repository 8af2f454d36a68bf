//! Action representations: how a future wrist pose is written as the 6-D vector a policy predicts.
//!
//! Every representation is relative to the *current* camera frame: both the current pose and the
//! future poses are expressed in the camera of the current frame before encoding. The same
//! encode/decode pair serves dataset building, training targets, inference decoding and the robot
//! executor, and its name travels inside datasets and checkpoints.

use alloc::string::{String, ToString};
use alloc::vec::Vec;
use core::fmt;
use core::str::FromStr;

use nalgebra::{Isometry3, Translation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::pose::{Pose, euler_xyz, from_euler_xyz, from_rotation_vector, rotation_vector};

/// The number of future steps per chunk unless configured otherwise (the paper's n).
pub const DEFAULT_CHUNK: usize = 10;

/// One encoded action: `[tx, ty, tz, ox, oy, oz]`.
pub type Action = [f64; 6];

/// How translation (T) and orientation (O) of a future pose are encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum ActionRepr {
    /// The default. Δp = p(t+k) − p(t) and ΔR = R(t+k)·R(t)ᵀ as a rotation vector, both in the
    /// current camera frame. A composed rotation never wraps at ±π.
    #[default]
    #[serde(rename = "relT+relO")]
    RelTRelO,
    /// Absolute position and absolute orientation (rotation vector) in the current camera frame.
    #[serde(rename = "absT+absO")]
    AbsTAbsO,
    /// Absolute position, relative orientation.
    #[serde(rename = "absT+relO")]
    AbsTRelO,
    /// Relative position, absolute orientation.
    #[serde(rename = "relT+absO")]
    RelTAbsO,
    /// The official ZeroMimic code: position offsets and extrinsic-xyz Euler offsets added
    /// elementwise. Kept so checkpoints trained that way decode exactly as they were trained;
    /// it wraps at ±π, which is why it is not the default.
    #[serde(rename = "zeromimic-euler")]
    ZeromimicEuler,
}

impl ActionRepr {
    pub const ALL: [ActionRepr; 5] = [
        ActionRepr::RelTRelO,
        ActionRepr::AbsTAbsO,
        ActionRepr::AbsTRelO,
        ActionRepr::RelTAbsO,
        ActionRepr::ZeromimicEuler,
    ];

    pub fn name(&self) -> &'static str {
        match self {
            ActionRepr::RelTRelO => "relT+relO",
            ActionRepr::AbsTAbsO => "absT+absO",
            ActionRepr::AbsTRelO => "absT+relO",
            ActionRepr::RelTAbsO => "relT+absO",
            ActionRepr::ZeromimicEuler => "zeromimic-euler",
        }
    }

    fn relative_translation(&self) -> bool {
        matches!(
            self,
            ActionRepr::RelTRelO | ActionRepr::RelTAbsO | ActionRepr::ZeromimicEuler
        )
    }

    /// The policy's state input for a pose: position and, for the Euler convention, Euler angles,
    /// otherwise a rotation vector.
    pub fn state(&self, pose: &Pose) -> Action {
        let p = pose.translation.vector;
        let o = match self {
            ActionRepr::ZeromimicEuler => Vector3::from(euler_xyz(&pose.rotation)),
            _ => rotation_vector(&pose.rotation),
        };
        [p.x, p.y, p.z, o.x, o.y, o.z]
    }

    /// The inverse of [`Self::state`].
    pub fn pose_from_state(&self, state: &Action) -> Pose {
        let o = [state[3], state[4], state[5]];
        let rotation = match self {
            ActionRepr::ZeromimicEuler => from_euler_xyz(o),
            _ => from_rotation_vector(Vector3::from(o)),
        };
        Isometry3::from_parts(Translation3::new(state[0], state[1], state[2]), rotation)
    }

    /// Encodes `target` (a future pose) relative to `current`, both in the current camera frame.
    pub fn encode(&self, current: &Pose, target: &Pose) -> Action {
        let p = if self.relative_translation() {
            target.translation.vector - current.translation.vector
        } else {
            target.translation.vector
        };
        let o = match self {
            ActionRepr::RelTRelO | ActionRepr::AbsTRelO => {
                rotation_vector(&(target.rotation * current.rotation.inverse()))
            }
            ActionRepr::AbsTAbsO | ActionRepr::RelTAbsO => rotation_vector(&target.rotation),
            ActionRepr::ZeromimicEuler => {
                let (a, b) = (euler_xyz(&target.rotation), euler_xyz(&current.rotation));
                Vector3::new(a[0] - b[0], a[1] - b[1], a[2] - b[2])
            }
        };
        [p.x, p.y, p.z, o.x, o.y, o.z]
    }

    /// Decodes an action back into an absolute pose in the current camera frame.
    pub fn decode(&self, current: &Pose, action: &Action) -> Pose {
        let a = Vector3::new(action[0], action[1], action[2]);
        let o = Vector3::new(action[3], action[4], action[5]);
        let position = if self.relative_translation() {
            current.translation.vector + a
        } else {
            a
        };
        let rotation = match self {
            ActionRepr::RelTRelO | ActionRepr::AbsTRelO => {
                from_rotation_vector(o) * current.rotation
            }
            ActionRepr::AbsTAbsO | ActionRepr::RelTAbsO => from_rotation_vector(o),
            ActionRepr::ZeromimicEuler => {
                let b = euler_xyz(&current.rotation);
                from_euler_xyz([b[0] + o.x, b[1] + o.y, b[2] + o.z])
            }
        };
        Isometry3::from_parts(Translation3::from(position), rotation)
    }

    /// Encodes the next `n` poses as one chunk. `future` holds the poses after the current one
    /// (all in the current camera frame); a clip that ends early is padded with its last pose
    /// and the padded steps are flagged in `is_pad`, as LeRobot's `action_is_pad`.
    pub fn chunk(&self, current: &Pose, future: &[Pose], n: usize) -> Chunk {
        let mut actions = Vec::with_capacity(n);
        let mut is_pad = Vec::with_capacity(n);
        let last = future.last().unwrap_or(current);
        for k in 0..n {
            let (target, pad) = match future.get(k) {
                Some(p) => (p, false),
                None => (last, true),
            };
            actions.push(self.encode(current, target));
            is_pad.push(pad);
        }
        Chunk { actions, is_pad }
    }

    /// Decodes every step of a chunk into absolute poses in the current camera frame.
    pub fn decode_chunk(&self, current: &Pose, actions: &[Action]) -> Vec<Pose> {
        actions.iter().map(|a| self.decode(current, a)).collect()
    }
}

/// A chunk of encoded future actions with its padding mask.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Chunk {
    pub actions: Vec<Action>,
    /// `true` where the step lies past the end of the clip and must not count in the loss.
    pub is_pad: Vec<bool>,
}

impl fmt::Display for ActionRepr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not an action representation.
#[derive(Debug, thiserror::Error)]
#[error(
    "unknown action representation '{0}' (expected one of: relT+relO, absT+absO, absT+relO, relT+absO, zeromimic-euler)"
)]
pub struct UnknownActionRepr(pub String);

impl FromStr for ActionRepr {
    type Err = UnknownActionRepr;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        ActionRepr::ALL
            .into_iter()
            .find(|r| r.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| UnknownActionRepr(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::rotation_distance;
    use alloc::{format, vec};
    use core::f64::consts::PI;

    fn pose(p: [f64; 3], rotvec: [f64; 3]) -> Pose {
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            from_rotation_vector(Vector3::from(rotvec)),
        )
    }

    /// Poses whose orientations sit near ±π about each axis, where Euler and rotation-vector
    /// encodings are most fragile.
    fn hard_poses() -> Vec<Pose> {
        let eps = [1e-6, 1e-3, 0.05];
        let mut out = vec![pose([0.1, -0.2, 0.6], [0.0, 0.0, 0.0])];
        for e in eps {
            for axis in [
                [1.0f64, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
                [0.577, 0.577, 0.577],
            ] {
                for angle in [PI - e, -(PI - e), e] {
                    let n: f64 = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
                    out.push(pose(
                        [0.05 * angle, 0.3, 0.8 - 0.1 * e],
                        [
                            axis[0] / n * angle,
                            axis[1] / n * angle,
                            axis[2] / n * angle,
                        ],
                    ));
                }
            }
        }
        out
    }

    fn assert_same_pose(a: &Pose, b: &Pose, what: &str) {
        let dp = (a.translation.vector - b.translation.vector).norm();
        let dr = rotation_distance(&a.rotation, &b.rotation);
        assert!(dp < 1e-9 && dr < 1e-7, "{what}: Δp {dp:e} m, ΔR {dr:e} rad");
    }

    #[test]
    fn every_representation_round_trips_near_pi() {
        let poses = hard_poses();
        for repr in ActionRepr::ALL {
            for current in &poses {
                for target in &poses {
                    let action = repr.encode(current, target);
                    assert!(
                        action.iter().all(|v| v.is_finite()),
                        "{repr}: non-finite {action:?}"
                    );
                    let back = repr.decode(current, &action);
                    assert_same_pose(&back, target, repr.name());
                }
            }
        }
    }

    #[test]
    fn state_round_trips() {
        for repr in ActionRepr::ALL {
            for p in hard_poses() {
                assert_same_pose(&repr.pose_from_state(&repr.state(&p)), &p, repr.name());
            }
        }
    }

    #[test]
    fn relative_rotation_does_not_wrap_but_euler_add_does() {
        // A small rotation that crosses the ±π seam of the Euler z angle.
        let current = pose([0.0; 3], [0.0, 0.0, PI - 0.01]);
        let target = pose([0.0; 3], [0.0, 0.0, -(PI - 0.01)]);
        let rel = ActionRepr::RelTRelO.encode(&current, &target);
        let rel_angle = Vector3::new(rel[3], rel[4], rel[5]).norm();
        assert!(
            (rel_angle - 0.02).abs() < 1e-9,
            "composed relO is the true 0.02 rad: {rel_angle}"
        );
        let euler = ActionRepr::ZeromimicEuler.encode(&current, &target);
        assert!(
            euler[5].abs() > 6.0,
            "Euler-add sees a ~2π jump: {}",
            euler[5]
        );
    }

    #[test]
    fn relative_actions_of_the_current_pose_are_zero() {
        let p = pose([0.2, 0.1, 0.5], [0.3, -0.2, 1.0]);
        for repr in [ActionRepr::RelTRelO, ActionRepr::ZeromimicEuler] {
            assert!(repr.encode(&p, &p).iter().all(|v| v.abs() < 1e-12));
        }
    }

    #[test]
    fn chunks_pad_at_clip_end() {
        let current = pose([0.0, 0.0, 0.5], [0.0; 3]);
        let future: Vec<Pose> = (1..=3)
            .map(|k| pose([0.01 * k as f64, 0.0, 0.5], [0.0; 3]))
            .collect();
        let chunk = ActionRepr::RelTRelO.chunk(&current, &future, 5);
        assert_eq!(chunk.is_pad, vec![false, false, false, true, true]);
        assert!(
            (chunk.actions[4][0] - 0.03).abs() < 1e-12,
            "padding repeats the last pose"
        );
        assert!((chunk.actions[0][0] - 0.01).abs() < 1e-12);
    }

    #[test]
    fn names_parse_and_serialize_alike() {
        for repr in ActionRepr::ALL {
            assert_eq!(repr.name().parse::<ActionRepr>().unwrap(), repr);
            assert_eq!(
                serde_json::to_string(&repr).unwrap(),
                format!("\"{}\"", repr.name())
            );
        }
        assert!("relT".parse::<ActionRepr>().is_err());
    }
}
