//! Safety: every motion the executor sends passes here first. A violation is never clipped into
//! range: the step is refused with a [`Refusal`] that says what and by how much, and the
//! executor stops the robot and logs it.
//!
//! Checks, in order: finite target, workspace box (base frame), translation and rotation per
//! step, IK converged (from the current configuration, no restarts, so no branch jumps), joint
//! limits (with a margin) and joint velocities over the step's duration, and then the workspace
//! and step checks again on the pose the IK solution actually reaches.

use nalgebra::{Point3, Vector3};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use zm_core::pose::Pose;

use crate::kinematics::{ArmModel, IkError, IkOptions};

/// An axis-aligned box in the robot's base frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Workspace {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Workspace {
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

/// The most a step may be slowed down to keep its joints under their velocity limits.
pub const MAX_SLOWDOWN: f64 = 2.0;

/// Planned steps use this fraction of the step limits, so IK's tolerance cannot push the pose
/// it reaches over them.
pub const RETIME_STEP_FRACTION: f64 = 0.9;

/// The limits the guard enforces.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyLimits {
    pub workspace: Workspace,
    /// Largest TCP translation in one step, metres.
    pub max_step_translation: f64,
    /// Largest TCP rotation in one step, radians.
    pub max_step_rotation: f64,
    /// How long one step takes, seconds (joint velocities are Δq / this).
    pub step_duration_s: f64,
    /// Commands must stay this far inside the joint limits, radians.
    pub joint_margin: f64,
    /// The fraction of each joint's rated velocity a command may use.
    pub velocity_fraction: f64,
    /// IK must reach the target within these.
    pub ik_position_tolerance: f64,
    pub ik_rotation_tolerance: f64,
}

impl SafetyLimits {
    /// Limits suited to table-top manipulation with `arm`: a box of the arm's reach in front of
    /// and around the base, 4 cm and 0.15 rad per 0.1 s step, half the rated joint speeds.
    pub fn for_arm(arm: &ArmModel) -> SafetyLimits {
        let reach = if arm.dof() >= 7 { 0.85 } else { 0.65 };
        SafetyLimits {
            workspace: Workspace {
                min: [-reach, -reach, -0.2],
                max: [reach, reach, reach + 0.4],
            },
            max_step_translation: 0.04,
            max_step_rotation: 0.15,
            step_duration_s: 0.1,
            joint_margin: 0.01,
            velocity_fraction: 0.5,
            ik_position_tolerance: 2e-3,
            ik_rotation_tolerance: 1e-2,
        }
    }
}

/// Why a command was refused. Every variant is produced by a check below and exercised by the
/// safety fuzz (`tests/safety_fuzz.rs`), so none is dead. The gripper has no entry: its
/// commands are open and close (`GripperCommand`), with no width that could leave its range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Refusal {
    #[error("non-finite value in {what}")]
    NonFinite { what: String },
    #[error("target ({:.3}, {:.3}, {:.3}) m lies outside the workspace box {:?}..{:?}", point[0], point[1], point[2], min, max)]
    OutsideWorkspace {
        point: [f64; 3],
        min: [f64; 3],
        max: [f64; 3],
    },
    #[error("step of {step:.4} m exceeds the {limit:.4} m per-step translation limit")]
    TranslationStep { step: f64, limit: f64 },
    #[error("step of {step:.4} rad exceeds the {limit:.4} rad per-step rotation limit")]
    RotationStep { step: f64, limit: f64 },
    #[error("IK failed: {reason}")]
    IkFailed { reason: String },
    #[error(
        "joint {joint} at {value:.4} rad lies outside [{lower:.4}, {upper:.4}] (limits less margin)"
    )]
    JointLimit {
        joint: usize,
        value: f64,
        lower: f64,
        upper: f64,
    },
    #[error("joint {joint} would move at {velocity:.3} rad/s, above its {limit:.3} rad/s limit")]
    VelocityLimit {
        joint: usize,
        velocity: f64,
        limit: f64,
    },
    #[error("command has {got} joint values for a {expected}-joint arm")]
    WrongDof { expected: usize, got: usize },
}

/// A checked joint command, ready to send.
#[derive(Debug, Clone, PartialEq)]
pub struct JointCommand {
    pub q: Vec<f64>,
    pub duration_s: f64,
    /// The TCP pose the command reaches (base frame).
    pub t_b_tcp: Pose,
}

/// Checks motions for one arm.
#[derive(Debug, Clone)]
pub struct SafetyGuard {
    pub arm: ArmModel,
    pub limits: SafetyLimits,
}

fn finite_pose(pose: &Pose) -> bool {
    pose.translation.vector.iter().all(|v| v.is_finite())
        && pose.rotation.coords.iter().all(|v| v.is_finite())
}

impl SafetyGuard {
    pub fn new(arm: ArmModel, limits: SafetyLimits) -> Self {
        Self { arm, limits }
    }

    /// Checks a TCP step from `current` to `target` (base frame) before any IK.
    pub fn check_tcp_step(&self, current: &Pose, target: &Pose) -> Result<(), Refusal> {
        if !finite_pose(target) {
            return Err(Refusal::NonFinite {
                what: "the TCP target".into(),
            });
        }
        if !finite_pose(current) {
            return Err(Refusal::NonFinite {
                what: "the current TCP pose".into(),
            });
        }
        let p = Point3::from(target.translation.vector);
        let ws = self.limits.workspace;
        if !ws.contains(&p) {
            return Err(Refusal::OutsideWorkspace {
                point: [p.x, p.y, p.z],
                min: ws.min,
                max: ws.max,
            });
        }
        let step = (target.translation.vector - current.translation.vector).norm();
        if step > self.limits.max_step_translation {
            return Err(Refusal::TranslationStep {
                step,
                limit: self.limits.max_step_translation,
            });
        }
        let turn = current.rotation.angle_to(&target.rotation);
        if turn > self.limits.max_step_rotation {
            return Err(Refusal::RotationStep {
                step: turn,
                limit: self.limits.max_step_rotation,
            });
        }
        Ok(())
    }

    /// Checks a joint command against the joint limits (less the margin) and, from `q_current`
    /// over `duration_s`, the velocity limits.
    pub fn check_joint_step(
        &self,
        q_current: &[f64],
        q_next: &[f64],
        duration_s: f64,
    ) -> Result<(), Refusal> {
        let n = self.arm.dof();
        for q in [q_current, q_next] {
            if q.len() != n {
                return Err(Refusal::WrongDof {
                    expected: n,
                    got: q.len(),
                });
            }
        }
        if !q_next.iter().chain(q_current).all(|v| v.is_finite()) {
            return Err(Refusal::NonFinite {
                what: "the joint command".into(),
            });
        }
        if !(duration_s.is_finite() && duration_s > 0.0) {
            return Err(Refusal::NonFinite {
                what: format!("the step duration ({duration_s} s)"),
            });
        }
        let margin = self.limits.joint_margin;
        for (i, (v, joint)) in q_next.iter().zip(&self.arm.joints).enumerate() {
            let (lower, upper) = (joint.lower + margin, joint.upper - margin);
            if *v < lower || *v > upper {
                return Err(Refusal::JointLimit {
                    joint: i,
                    value: *v,
                    lower,
                    upper,
                });
            }
        }
        for (i, ((a, b), joint)) in q_current
            .iter()
            .zip(q_next)
            .zip(&self.arm.joints)
            .enumerate()
        {
            let velocity = (b - a).abs() / duration_s;
            let limit = joint.max_velocity * self.limits.velocity_fraction;
            if velocity > limit {
                return Err(Refusal::VelocityLimit {
                    joint: i,
                    velocity,
                    limit,
                });
            }
        }
        Ok(())
    }

    /// How long the step from `q_current` to `q_next` takes: the configured step duration, or
    /// up to [`MAX_SLOWDOWN`] times that where a joint would otherwise move too fast (the arm
    /// slows down near singular poses; a step needing more is refused by the velocity check).
    fn slowed_duration(&self, q_current: &[f64], q_next: &[f64]) -> f64 {
        let base = self.limits.step_duration_s;
        let needed = q_current
            .iter()
            .zip(q_next)
            .zip(&self.arm.joints)
            .map(|((a, b), joint)| {
                (b - a).abs() / (joint.max_velocity * self.limits.velocity_fraction)
            })
            .fold(base, f64::max);
        if needed.is_finite() {
            // A hair over the bare quotient, so the velocity check's own division lands at or
            // under the limit instead of a rounding error above it.
            (needed * (1.0 + 1e-9)).min(MAX_SLOWDOWN * base)
        } else {
            base
        }
    }

    /// The full pipeline for one step: TCP checks, IK from `q_current`, joint checks. The
    /// duration is the configured step duration, slowed down where a joint needs it.
    pub fn plan_step(&self, q_current: &[f64], target: &Pose) -> Result<JointCommand, Refusal> {
        if q_current.len() != self.arm.dof() {
            return Err(Refusal::WrongDof {
                expected: self.arm.dof(),
                got: q_current.len(),
            });
        }
        if !q_current.iter().all(|v| v.is_finite()) {
            return Err(Refusal::NonFinite {
                what: "the current joint state".into(),
            });
        }
        let current = self.arm.tcp_pose(q_current);
        self.check_tcp_step(&current, target)?;
        let options = IkOptions {
            position_tolerance: self.limits.ik_position_tolerance,
            rotation_tolerance: self.limits.ik_rotation_tolerance,
            ..IkOptions::tracking()
        };
        // Tracking IK never restarts, so this generator is never drawn from.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let solution = self
            .arm
            .inverse(target, q_current, &options, &mut rng)
            .map_err(|e| Refusal::IkFailed {
                reason: match e {
                    IkError::NotConverged { .. } => e.to_string(),
                    other => other.to_string(),
                },
            })?;
        let duration_s = self.slowed_duration(q_current, &solution.q);
        self.check_joint_step(q_current, &solution.q, duration_s)?;
        // IK lands within its tolerance of the target, not on it: the pose actually reached
        // must pass the same checks.
        let reached = self.arm.tcp_pose(&solution.q);
        self.check_tcp_step(&current, &reached)?;
        Ok(JointCommand {
            t_b_tcp: reached,
            q: solution.q,
            duration_s,
        })
    }

    /// Retimes one policy waypoint: the straight move from `current` to `target` in at most
    /// `max_substeps` steps within the step limits, each still to pass [`Self::plan_step`].
    /// A waypoint farther than `max_substeps` steps is refused whole: the target is reached
    /// more slowly, never cut short.
    pub fn retime_waypoint(
        &self,
        current: &Pose,
        target: &Pose,
        max_substeps: usize,
    ) -> Result<Vec<Pose>, Refusal> {
        // Steps of 90 % of the limits leave room for IK landing within its tolerance of a step's
        // target, as [`Self::interpolate`] does; the waypoint bound is as many such steps.
        let step = |limit: f64| RETIME_STEP_FRACTION * limit;
        let scaled = SafetyGuard {
            arm: self.arm.clone(),
            limits: SafetyLimits {
                max_step_translation: step(self.limits.max_step_translation) * max_substeps as f64,
                max_step_rotation: step(self.limits.max_step_rotation) * max_substeps as f64,
                ..self.limits
            },
        };
        scaled.check_tcp_step(current, target)?;
        Ok(self.interpolate_with(
            current,
            target,
            step(self.limits.max_step_translation),
            step(self.limits.max_step_rotation),
        ))
    }

    /// Splits a straight TCP motion into steps no longer than the step limits (a plan, not a
    /// clip: each step still goes through [`Self::plan_step`]).
    pub fn interpolate(&self, from: &Pose, to: &Pose) -> Vec<Pose> {
        let l = &self.limits;
        self.interpolate_with(
            from,
            to,
            RETIME_STEP_FRACTION * l.max_step_translation,
            RETIME_STEP_FRACTION * l.max_step_rotation,
        )
    }

    /// [`Self::interpolate`] with explicit step lengths (each at most the limits).
    pub fn interpolate_with(
        &self,
        from: &Pose,
        to: &Pose,
        step_translation: f64,
        step_rotation: f64,
    ) -> Vec<Pose> {
        let distance = (to.translation.vector - from.translation.vector).norm();
        let turn = from.rotation.angle_to(&to.rotation);
        let step_translation = step_translation.min(self.limits.max_step_translation);
        let step_rotation = step_rotation.min(self.limits.max_step_rotation);
        let by_translation = distance / step_translation;
        let by_rotation = turn / step_rotation;
        let steps = by_translation.max(by_rotation).ceil();
        if !steps.is_finite() {
            return vec![*to];
        }
        let steps = (steps as usize).clamp(1, 10_000);
        (1..=steps)
            .map(|k| {
                let s = k as f64 / steps as f64;
                let position: Vector3<f64> =
                    from.translation.vector.lerp(&to.translation.vector, s);
                Pose::from_parts(position.into(), from.rotation.slerp(&to.rotation, s))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn guard() -> SafetyGuard {
        let arm = ArmModel::franka_panda();
        let limits = SafetyLimits::for_arm(&arm);
        SafetyGuard::new(arm, limits)
    }

    #[test]
    fn a_small_step_passes_and_reaches_its_target() {
        let g = guard();
        let q = g.arm.home.clone();
        let target = g.arm.tcp_pose(&q) * Pose::translation(0.01, 0.0, 0.01);
        let cmd = g.plan_step(&q, &target).expect("small step");
        assert!((cmd.t_b_tcp.translation.vector - target.translation.vector).norm() < 2e-3);
    }

    #[test]
    fn a_waypoint_is_retimed_within_the_limits_or_refused_whole() {
        let g = guard();
        let here = g.arm.tcp_pose(&g.arm.home);
        let limit = g.limits.max_step_translation;
        // 2.5 limits away: three steps, each within 90 % of the limit, ending on the waypoint.
        let near = Pose::translation(0.0, 2.5 * limit, 0.0) * here;
        let steps = g
            .retime_waypoint(&here, &near, 3)
            .expect("within three steps");
        assert_eq!(steps.len(), 3);
        let mut from = here;
        for step in &steps {
            g.check_tcp_step(&from, step)
                .expect("each step within the limits");
            let length = (step.translation.vector - from.translation.vector).norm();
            assert!(length <= RETIME_STEP_FRACTION * limit + 1e-12, "{length}");
            from = *step;
        }
        assert!((from.translation.vector - near.translation.vector).norm() < 1e-12);
        // 3 limits away does not fit three 90 % steps: refused, not shortened.
        let far = Pose::translation(0.0, 3.0 * limit, 0.0) * here;
        assert!(matches!(
            g.retime_waypoint(&here, &far, 3),
            Err(Refusal::TranslationStep { .. })
        ));
        let nan = Pose::translation(f64::NAN, 0.0, 0.0);
        assert!(matches!(
            g.retime_waypoint(&here, &nan, 3),
            Err(Refusal::NonFinite { .. })
        ));
    }

    #[test]
    fn a_fast_joint_step_is_slowed_down_at_most_twice() {
        let g = guard();
        let q = g.arm.home.clone();
        let limit = g.arm.joints[0].max_velocity * g.limits.velocity_fraction;
        let base = g.limits.step_duration_s;
        let mut q_next = q.clone();
        q_next[0] += 1.5 * limit * base;
        let slowed = g.slowed_duration(&q, &q_next);
        assert!((slowed - 1.5 * base).abs() < 1e-6, "{slowed}");
        g.check_joint_step(&q, &q_next, slowed)
            .expect("the slowed step is within the velocity limit");
        q_next[0] = q[0] + 3.0 * limit * base;
        let capped = g.slowed_duration(&q, &q_next);
        assert!((capped - MAX_SLOWDOWN * base).abs() < 1e-12);
        assert!(matches!(
            g.check_joint_step(&q, &q_next, capped),
            Err(Refusal::VelocityLimit { .. })
        ));
    }

    #[test]
    fn each_limit_refuses_with_its_own_reason() {
        let g = guard();
        let q = g.arm.home.clone();
        let here = g.arm.tcp_pose(&q);
        let far = Pose::translation(0.0, 0.0, 0.2) * here;
        assert!(matches!(
            g.plan_step(&q, &far),
            Err(Refusal::TranslationStep { .. })
        ));
        let outside = Pose::translation(5.0, 0.0, 0.0);
        assert!(matches!(
            g.plan_step(&q, &outside),
            Err(Refusal::OutsideWorkspace { .. })
        ));
        let nan = Pose::translation(f64::NAN, 0.0, 0.0);
        assert!(matches!(
            g.plan_step(&q, &nan),
            Err(Refusal::NonFinite { .. })
        ));
        let turned = here
            * Pose::from_parts(
                nalgebra::Translation3::identity(),
                nalgebra::UnitQuaternion::from_euler_angles(0.5, 0.0, 0.0),
            );
        assert!(matches!(
            g.plan_step(&q, &turned),
            Err(Refusal::RotationStep { .. })
        ));
        let mut fast = q.clone();
        fast[0] += 0.5;
        assert!(matches!(
            g.check_joint_step(&q, &fast, 0.1),
            Err(Refusal::VelocityLimit { joint: 0, .. })
        ));
        let mut beyond = q.clone();
        beyond[3] = 0.0;
        assert!(matches!(
            g.check_joint_step(&beyond, &beyond, 0.1),
            Err(Refusal::JointLimit { joint: 3, .. })
        ));
    }

    #[test]
    fn interpolation_respects_the_step_limits() {
        let g = guard();
        let a = g.arm.tcp_pose(&g.arm.home);
        let b = Pose::translation(0.1, -0.2, 0.05) * a;
        let steps = g.interpolate(&a, &b);
        let mut previous = a;
        for s in &steps {
            assert!(g.check_tcp_step(&previous, s).is_ok());
            previous = *s;
        }
        assert!((previous.translation.vector - b.translation.vector).norm() < 1e-12);
    }
}
