//! How the post-grasp loop follows a chunk when a held part holds the arm back (a door turns
//! the handle on its own arc, a drawer stops at its limit).
//!
//! A chunk is a list of poses predicted from one observation. Sent as they are, every
//! millimetre the part resisted stays in the later waypoints, which then lie ever farther
//! from the arm until the guard refuses one. An impedance-controlled arm (the Franka's
//! Cartesian impedance mode) gives way instead: its set-point yields along the resisted
//! direction. Compliant tracking models that give-way: once the arm ends measurably short of a
//! waypoint, the chunk's remaining steps, waypoint to waypoint, are applied from the arm's
//! real pose.

use serde::Serialize;
use zm_core::pose::Pose;

/// How the chunk's waypoints are followed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Tracking {
    /// Every waypoint is the predicted pose itself, wherever the arm was held back to.
    Absolute,
    /// Where the arm ended farther than [`MISS_TRANSLATION`] or [`MISS_ROTATION`] from the
    /// waypoint it was sent to, the rest of the chunk keeps its predicted steps from one
    /// waypoint to the next, applied from where the arm really is. Every waypoint still passes
    /// the same safety checks.
    Compliant,
}

impl Tracking {
    pub fn name(&self) -> &'static str {
        match self {
            Tracking::Absolute => "absolute",
            Tracking::Compliant => "compliant",
        }
    }
}

/// An arm this far from its waypoint (m, rad) was held back, not merely left within IK's
/// tolerance of it (2 mm, 0.01 rad).
pub const MISS_TRANSLATION: f64 = 0.005;
pub const MISS_ROTATION: f64 = 0.05;

/// The next waypoint to send, and how far the arm was held back if it was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompliantStep {
    pub target: Pose,
    /// (m, rad) from the last waypoint sent, where that counts as held back.
    pub held_back: Option<(f64, f64)>,
}

/// The waypoint for `planned` (base frame): the predicted step from `previous_planned` to
/// `planned` (translation added, rotation composed on the left in the base frame, as the
/// policy's relative actions are), applied from `previous_sent`, or from `actual` where the arm
/// ended held back from `previous_sent`.
pub fn compliant_step(
    planned: &Pose,
    previous_planned: &Pose,
    previous_sent: &Pose,
    actual: &Pose,
) -> CompliantStep {
    let miss = (actual.translation.vector - previous_sent.translation.vector).norm();
    let turn = actual.rotation.angle_to(&previous_sent.rotation);
    let held_back = (miss > MISS_TRANSLATION || turn > MISS_ROTATION).then_some((miss, turn));
    let anchor = if held_back.is_some() {
        actual
    } else {
        previous_sent
    };
    let step = planned.translation.vector - previous_planned.translation.vector;
    let turn_step = planned.rotation * previous_planned.rotation.inverse();
    CompliantStep {
        target: Pose::from_parts(
            (anchor.translation.vector + step).into(),
            turn_step * anchor.rotation,
        ),
        held_back,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn pose(t: [f64; 3], axis_angle: [f64; 3]) -> Pose {
        Pose::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_scaled_axis(Vector3::from(axis_angle)),
        )
    }

    fn close(a: &Pose, b: &Pose) -> bool {
        (a.translation.vector - b.translation.vector).norm() < 1e-12
            && a.rotation.angle_to(&b.rotation) < 1e-12
    }

    #[test]
    fn an_arm_that_kept_up_follows_the_chunk_as_predicted() {
        let chunk = [
            pose([0.4, 0.0, 0.3], [0.0, 0.0, 0.0]),
            pose([0.42, 0.01, 0.3], [0.0, 0.0, 0.1]),
            pose([0.44, 0.03, 0.31], [0.05, 0.0, 0.2]),
        ];
        let mut sent = chunk[0];
        for k in 1..chunk.len() {
            // IK landed 1 mm off: within tolerance, so nothing is re-anchored.
            let actual = pose(
                [
                    sent.translation.x + 0.001,
                    sent.translation.y,
                    sent.translation.z,
                ],
                sent.rotation.scaled_axis().into(),
            );
            let next = compliant_step(&chunk[k], &chunk[k - 1], &sent, &actual);
            assert!(next.held_back.is_none());
            assert!(close(&next.target, &chunk[k]), "waypoint {k}");
            sent = next.target;
        }
    }

    #[test]
    fn a_held_back_arm_goes_on_from_where_it_is_with_the_predicted_step() {
        let previous = pose([0.4, 0.0, 0.3], [0.0, 0.0, 0.1]);
        let planned = pose([0.43, 0.0, 0.3], [0.0, 0.0, 0.3]);
        // A door held the arm 2 cm short and turned it 0.1 rad the other way.
        let actual = pose([0.4, 0.02, 0.3], [0.0, 0.0, 0.0]);
        let next = compliant_step(&planned, &previous, &previous, &actual);
        let (miss, turn) = next.held_back.expect("held back");
        assert!((miss - 0.02).abs() < 1e-12 && (turn - 0.1).abs() < 1e-12);
        // The predicted step, 3 cm along x and 0.2 rad about z, taken from the real pose.
        assert!(close(
            &next.target,
            &pose([0.43, 0.02, 0.3], [0.0, 0.0, 0.2])
        ));
        // Absolute tracking would have sent the arm 3.6 cm and 0.3 rad from where it is.
        let absolute = (planned.translation.vector - actual.translation.vector).norm();
        let compliant = (next.target.translation.vector - actual.translation.vector).norm();
        assert!(compliant < absolute);
    }
}
