//! An oracle for the object skills: it moves the wrist along the staged path of the held object,
//! as a person holding it would, ignoring the images.
//!
//! Holding an object rigidly makes the wrist follow the object's own motion: with the object's
//! poses `P(s)`, the wrist grasped at `W₀` is at `P(s)·P(0)⁻¹·W₀`, whatever the grasp. The
//! policy takes `W₀` from its first query and, at every query, finds how far along the path the
//! wrist is (the nearest path point not behind the last one), then predicts the next steps.
//! Past the path's end it holds still.

use std::sync::Mutex;

use image::RgbImage;
use zm_core::action::{Action, ActionRepr};
use zm_core::pose::Pose;

use crate::policy::{ActionPolicy, PolicyError};

/// Steps are at most this long (m, rad): inside the default safety limits (4 cm, 0.15 rad), and
/// about the pace of the synthetic demonstrations, whose manipulations span 30–65 frames.
const STEP_TRANSLATION: f64 = 0.025;
const STEP_ROTATION: f64 = 0.08;

#[derive(Debug)]
pub struct PathPolicy {
    /// The object's rigid motion from its start, world frame, one per step.
    motions: Vec<Pose>,
    /// World → camera.
    t_cw: Pose,
    chunk: usize,
    repr: ActionRepr,
    /// The wrist at the first query (world) and the path index reached.
    progress: Mutex<Option<(Pose, usize)>>,
}

impl PathPolicy {
    /// The oracle for an object whose world pose at `s ∈ [0, 1]` is `pose_at(s)`.
    pub fn new(pose_at: impl Fn(f64) -> Pose, t_cw: Pose, chunk: usize, repr: ActionRepr) -> Self {
        let fine = 600;
        let start = pose_at(0.0);
        let start_inverse = start.inverse();
        let mut motions = vec![Pose::identity()];
        let mut last = start;
        for k in 1..=fine {
            // Steps are measured on the object itself, not on its motion about the world origin.
            let pose = pose_at(k as f64 / fine as f64);
            let moved = (pose.translation.vector - last.translation.vector).norm();
            let turned = pose.rotation.angle_to(&last.rotation);
            if moved >= STEP_TRANSLATION || turned >= STEP_ROTATION || k == fine {
                motions.push(pose * start_inverse);
                last = pose;
            }
        }
        Self {
            motions,
            t_cw,
            chunk,
            repr,
            progress: Mutex::new(None),
        }
    }

    /// Steps along the whole path.
    pub fn len(&self) -> usize {
        self.motions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.motions.is_empty()
    }

    /// The wrist poses (camera frame) of the next `chunk` steps.
    pub fn future(&self, pose_in_camera: &Pose) -> Vec<Pose> {
        let wrist = self.t_cw.inverse() * pose_in_camera;
        let mut progress = self.progress.lock().unwrap_or_else(|e| e.into_inner());
        let (start_wrist, reached) = *progress.get_or_insert((wrist, 0));
        let distance = |i: usize| {
            let at = self.motions[i] * start_wrist;
            (at.translation.vector - wrist.translation.vector).norm()
                + 0.05 * at.rotation.angle_to(&wrist.rotation)
        };
        let window = (reached + 3 * self.chunk).min(self.motions.len() - 1);
        let now = (reached..=window)
            .min_by(|&a, &b| distance(a).total_cmp(&distance(b)))
            .unwrap_or(reached);
        *progress = Some((start_wrist, now));
        (1..=self.chunk)
            .map(|k| {
                let i = (now + k).min(self.motions.len() - 1);
                self.t_cw * self.motions[i] * start_wrist
            })
            .collect()
    }
}

impl ActionPolicy for PathPolicy {
    fn name(&self) -> &str {
        "scripted"
    }

    fn repr(&self) -> ActionRepr {
        self.repr
    }

    fn reset(&self) {
        if let Ok(mut progress) = self.progress.lock() {
            *progress = None;
        }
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
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn the_wrist_follows_the_objects_motion_and_holds_at_the_end() {
        // The object rises 20 cm while turning 0.5 rad about world z.
        let pose_at = |s: f64| {
            Pose::from_parts(
                Translation3::new(0.5, 0.0, 0.9 + 0.2 * s),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5 * s),
            )
        };
        let t_cw = Pose::translation(0.0, 0.1, 1.0);
        let policy = PathPolicy::new(pose_at, t_cw, 10, ActionRepr::default());
        assert!(policy.len() > 8, "{} steps", policy.len());
        // The wrist grasps 5 cm to the side of the object's origin.
        let wrist = Pose::translation(0.55, 0.0, 0.95);
        let chunk = policy.future(&(t_cw * wrist));
        let expected = pose_at(1.0) * pose_at(0.0).inverse() * wrist;
        let mut current = t_cw * wrist;
        for _ in 0..10 {
            let chunk = policy.future(&current);
            current = *chunk.last().unwrap();
        }
        let end = t_cw.inverse() * current;
        assert!(
            (end.translation.vector - expected.translation.vector).norm() < 1e-9,
            "{end:?} vs {expected:?}"
        );
        // Each step is small.
        let first = t_cw.inverse() * chunk[0];
        assert!((first.translation.vector - wrist.translation.vector).norm() <= 0.03);
        policy.reset();
        assert_eq!(policy.future(&(t_cw * wrist)).len(), 10);
    }
}
