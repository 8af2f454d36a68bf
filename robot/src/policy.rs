//! The policy interface the executor drives, and two policies that need no trained model.
//!
//! A [`ChunkPolicy`] maps (current image, goal image, gripper-as-wrist pose in the current camera
//! frame) to a chunk of absolute future wrist poses in the same camera frame. Policies that
//! predict encoded actions implement [`ActionPolicy`] instead and are decoded by [`Decoded`],
//! with the one `ActionRepr` decode the whole project shares. Trained checkpoints plug in
//! through [`crate::trained_policy::TrainedPolicy`].

use image::RgbImage;
use zm_core::action::{Action, ActionRepr, DEFAULT_CHUNK};
use zm_core::pose::Pose;
use zm_world::scene::Joint;

#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("policy failed: {0}")]
    Failed(String),
    #[error("policy returned {got} steps, expected {expected}")]
    WrongLength { expected: usize, got: usize },
    #[error("cannot load the checkpoint {dir}: {reason}")]
    Load { dir: String, reason: String },
}

/// A policy predicting absolute wrist poses (current camera frame).
pub trait ChunkPolicy {
    fn name(&self) -> &str;
    /// Forget any state carried between queries (called at the start of every episode).
    fn reset(&self) {}
    fn predict(
        &self,
        current: &RgbImage,
        goal: &RgbImage,
        pose_in_camera: &Pose,
    ) -> Result<Vec<Pose>, PolicyError>;
}

/// A shared policy is the policy.
impl<P: ChunkPolicy + ?Sized> ChunkPolicy for std::sync::Arc<P> {
    fn name(&self) -> &str {
        (**self).name()
    }

    fn reset(&self) {
        (**self).reset()
    }

    fn predict(
        &self,
        current: &RgbImage,
        goal: &RgbImage,
        pose_in_camera: &Pose,
    ) -> Result<Vec<Pose>, PolicyError> {
        (**self).predict(current, goal, pose_in_camera)
    }
}

/// A policy predicting encoded actions relative to the current pose.
pub trait ActionPolicy {
    fn name(&self) -> &str;
    /// Forget any state carried between queries.
    fn reset(&self) {}
    fn repr(&self) -> ActionRepr;
    fn predict_actions(
        &self,
        current: &RgbImage,
        goal: &RgbImage,
        pose_in_camera: &Pose,
    ) -> Result<Vec<Action>, PolicyError>;
}

/// Turns an [`ActionPolicy`] into a [`ChunkPolicy`] by decoding its actions.
#[derive(Debug, Clone)]
pub struct Decoded<P>(pub P);

impl<P: ActionPolicy> ChunkPolicy for Decoded<P> {
    fn name(&self) -> &str {
        self.0.name()
    }

    fn reset(&self) {
        self.0.reset()
    }

    fn predict(
        &self,
        current: &RgbImage,
        goal: &RgbImage,
        pose_in_camera: &Pose,
    ) -> Result<Vec<Pose>, PolicyError> {
        let actions = self.0.predict_actions(current, goal, pose_in_camera)?;
        Ok(self.0.repr().decode_chunk(pose_in_camera, &actions))
    }
}

/// Holds the current pose: the baseline a trained policy must beat.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZeroMotionPolicy {
    pub repr: ActionRepr,
    pub chunk: usize,
}

impl Default for ZeroMotionPolicy {
    fn default() -> Self {
        Self {
            repr: ActionRepr::default(),
            chunk: DEFAULT_CHUNK,
        }
    }
}

impl ActionPolicy for ZeroMotionPolicy {
    fn name(&self) -> &str {
        "zero"
    }

    fn repr(&self) -> ActionRepr {
        self.repr
    }

    fn predict_actions(
        &self,
        _current: &RgbImage,
        _goal: &RgbImage,
        pose_in_camera: &Pose,
    ) -> Result<Vec<Action>, PolicyError> {
        let hold = self.repr.encode(pose_in_camera, pose_in_camera);
        Ok(vec![hold; self.chunk])
    }
}

/// An oracle for tests and sim baselines: it moves the wrist along the true articulation of the
/// task's part, as a person holding the handle would, ignoring the images.
///
/// Holding a handle makes the wrist move rigidly with the part, and a joint's motion from `q` to
/// `q + δ` is the same rigid motion for every `q` (a slide by δ along the axis, or a turn by δ
/// about the hinge), so the policy needs only the joint's axis, not its state.
#[derive(Debug, Clone, PartialEq)]
pub struct ScriptedPolicy {
    /// The part's joint, world frame.
    pub joint: Joint,
    /// World → camera.
    pub t_cw: Pose,
    /// +1 opens, −1 closes.
    pub direction: f64,
    /// Joint travel per chunk step (m or rad).
    pub step: f64,
    pub chunk: usize,
    pub repr: ActionRepr,
}

impl ScriptedPolicy {
    /// The wrist poses (camera frame) after 1..=chunk steps along the joint.
    pub fn future(&self, pose_in_camera: &Pose) -> Vec<Pose> {
        let t_wc = self.t_cw.inverse();
        let wrist_world = t_wc * pose_in_camera;
        (1..=self.chunk)
            .map(|k| {
                let delta = self.direction * self.step * k as f64;
                self.t_cw * self.joint.motion(delta) * wrist_world
            })
            .collect()
    }
}

impl ActionPolicy for ScriptedPolicy {
    fn name(&self) -> &str {
        "scripted"
    }

    fn repr(&self) -> ActionRepr {
        self.repr
    }

    fn predict_actions(
        &self,
        _current: &RgbImage,
        _goal: &RgbImage,
        pose_in_camera: &Pose,
    ) -> Result<Vec<Action>, PolicyError> {
        let future = self.future(pose_in_camera);
        Ok(self.repr.chunk(pose_in_camera, &future, self.chunk).actions)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};
    use zm_world::scene::JointKind;

    fn image() -> RgbImage {
        RgbImage::new(4, 4)
    }

    #[test]
    fn zero_motion_holds_the_pose_in_every_representation() {
        let pose = Pose::translation(0.1, 0.2, 0.7);
        for repr in ActionRepr::ALL {
            let p = Decoded(ZeroMotionPolicy { repr, chunk: 5 });
            let chunk = p.predict(&image(), &image(), &pose).unwrap();
            assert_eq!(chunk.len(), 5);
            for q in chunk {
                assert!((q.translation.vector - pose.translation.vector).norm() < 1e-12);
            }
        }
    }

    #[test]
    fn scripted_drawer_pull_moves_along_the_axis_in_the_camera_frame() {
        let joint = Joint {
            kind: JointKind::Prismatic,
            axis: Vector3::y_axis(),
            pivot: Point3::origin(),
            lower: 0.0,
            upper: 0.4,
        };
        let t_cw = Pose::translation(0.0, 0.0, 1.0);
        let policy = Decoded(ScriptedPolicy {
            joint,
            t_cw,
            direction: 1.0,
            step: 0.01,
            chunk: 10,
            repr: ActionRepr::RelTRelO,
        });
        let pose = Pose::translation(0.1, 0.0, 0.5);
        let chunk = policy.predict(&image(), &image(), &pose).unwrap();
        let last = chunk.last().unwrap().translation.vector - pose.translation.vector;
        assert!(
            (last - Vector3::new(0.0, 0.1, 0.0)).norm() < 1e-12,
            "{last}"
        );
    }
}
