//! The safety property: whatever chunk a policy returns (NaN, inf, huge jumps, targets outside
//! the workspace, wild rotations, starts next to or inside the joint limits' margin, a robot
//! that reports a malformed state), no command beyond the limits ever reaches the robot. A
//! recording fake robot checks every command it receives.
//!
//! Both fuzzes count every refusal by its kind and fail unless each [`Refusal`] variant was
//! returned at least once, so no check of the guard is dead: the executor fuzz drives the whole
//! pipeline, the guard fuzz feeds `check_joint_step` and `plan_step` joint commands at and past
//! the limits directly and compares every verdict with an independent oracle.

use std::cell::RefCell;
use std::collections::BTreeMap;

use image::RgbImage;
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;
use zm_robot::executor::{Executor, ExecutorConfig, Outcome};
use zm_robot::frames::Retargeting;
use zm_robot::gripper::GripperGeometry;
use zm_robot::kinematics::ArmModel;
use zm_robot::log::EpisodeLog;
use zm_robot::policy::{ChunkPolicy, PolicyError};
use zm_robot::robot::{
    CameraFrame, DepthImage, GripperCommand, GripperState, Robot, RobotError, RobotState,
};
use zm_robot::safety::{Refusal, SafetyGuard, SafetyLimits};

mod guard;

/// Every refusal kind, named by its serde tag, in [`kind_index`]'s order.
const KINDS: [&str; 8] = [
    "non_finite",
    "outside_workspace",
    "translation_step",
    "rotation_step",
    "ik_failed",
    "joint_limit",
    "velocity_limit",
    "wrong_dof",
];

/// The refusal's place in [`KINDS`]. The match has no wildcard: a new `Refusal` variant does
/// not compile until it is given a place here (and in [`KINDS`]), and then the fuzz fails until
/// it produces that variant.
fn kind_index(refusal: &Refusal) -> usize {
    match refusal {
        Refusal::NonFinite { .. } => 0,
        Refusal::OutsideWorkspace { .. } => 1,
        Refusal::TranslationStep { .. } => 2,
        Refusal::RotationStep { .. } => 3,
        Refusal::IkFailed { .. } => 4,
        Refusal::JointLimit { .. } => 5,
        Refusal::VelocityLimit { .. } => 6,
        Refusal::WrongDof { .. } => 7,
    }
}

/// How often each refusal kind was returned.
#[derive(Debug, Default, Clone, Copy)]
struct KindCounts([usize; KINDS.len()]);

impl KindCounts {
    fn add(&mut self, refusal: &Refusal) {
        let i = kind_index(refusal);
        // The serde tag is what logs and reports carry: the table must agree with it.
        let tag = serde_json::to_value(refusal).unwrap()["kind"].clone();
        assert_eq!(tag, KINDS[i], "KINDS is out of step with kind_index");
        self.0[i] += 1;
    }

    fn missing(&self) -> Vec<&'static str> {
        KINDS
            .iter()
            .zip(self.0)
            .filter(|(_, n)| *n == 0)
            .map(|(k, _)| *k)
            .collect()
    }
}

impl std::fmt::Display for KindCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = KINDS
            .iter()
            .zip(self.0)
            .map(|(k, n)| format!("{k} {n}"))
            .collect();
        f.write_str(&parts.join(", "))
    }
}

/// A fault of the robot's own joint readings (a misconfigured bridge, a sensor glitch).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Fault {
    None,
    /// The state reports one joint too few.
    MissingJoint,
    /// The state reports a NaN joint angle.
    NanJoint,
}

/// Accepts every command, checks it against the limits independently of the guard, and counts
/// violations.
struct RecordingRobot {
    arm: ArmModel,
    limits: SafetyLimits,
    q: Vec<f64>,
    commands: usize,
    violations: Vec<String>,
    stopped: bool,
    fault: Fault,
}

impl RecordingRobot {
    fn check(&mut self, q: &[f64], duration_s: f64) {
        let mut bad = |what: String| self.violations.push(what);
        if q.len() != self.arm.dof() || !q.iter().all(|v| v.is_finite()) {
            bad(format!("malformed command {q:?}"));
            return;
        }
        if !(duration_s.is_finite() && duration_s > 0.0) {
            bad(format!("bad duration {duration_s}"));
        }
        let m = self.limits.joint_margin;
        for (i, (v, j)) in q.iter().zip(&self.arm.joints).enumerate() {
            if *v < j.lower + m - 1e-12 || *v > j.upper - m + 1e-12 {
                bad(format!("joint {i} at {v} beyond its limits"));
            }
            let velocity = (v - self.q[i]).abs() / duration_s;
            if velocity > j.max_velocity * self.limits.velocity_fraction + 1e-9 {
                bad(format!("joint {i} at {velocity} rad/s"));
            }
        }
        let before = self.arm.tcp_pose(&self.q);
        let after = self.arm.tcp_pose(q);
        let p = Point3::from(after.translation.vector);
        if !self.limits.workspace.contains(&p) {
            bad(format!("TCP {p} outside the workspace"));
        }
        let step = (after.translation.vector - before.translation.vector).norm();
        if step > self.limits.max_step_translation {
            bad(format!("TCP step {step} m"));
        }
        let turn = after.rotation.angle_to(&before.rotation);
        if turn > self.limits.max_step_rotation {
            bad(format!("TCP turn {turn} rad"));
        }
    }

    fn state_now(&self) -> RobotState {
        let mut q = self.q.clone();
        match self.fault {
            Fault::None => {}
            Fault::MissingJoint => {
                q.pop();
            }
            Fault::NanJoint => q[0] = f64::NAN,
        }
        RobotState {
            q,
            t_b_tcp: self.arm.tcp_pose(&self.q),
            gripper: GripperState {
                width: 0.02,
                closed: true,
            },
            time_ns: self.commands as u64,
        }
    }
}

impl Robot for RecordingRobot {
    fn name(&self) -> &str {
        "recording"
    }

    fn state(&mut self) -> Result<RobotState, RobotError> {
        Ok(self.state_now())
    }

    fn move_joints(&mut self, q: &[f64], duration_s: f64) -> Result<RobotState, RobotError> {
        if self.stopped {
            self.violations.push("command after stop".into());
        }
        self.commands += 1;
        self.check(q, duration_s);
        if q.len() == self.q.len() {
            self.q = q.to_vec();
        }
        Ok(self.state_now())
    }

    fn move_tcp(&mut self, _: &Pose, _: f64) -> Result<RobotState, RobotError> {
        self.violations.push("unchecked TCP command".into());
        Ok(self.state_now())
    }

    fn gripper(&mut self, _: GripperCommand) -> Result<GripperState, RobotError> {
        Ok(self.state_now().gripper)
    }

    fn capture(&mut self) -> Result<CameraFrame, RobotError> {
        Ok(CameraFrame {
            rgb: RgbImage::new(4, 4),
            depth: DepthImage {
                width: 4,
                height: 4,
                data: vec![1.0; 16],
            },
            intrinsics: Intrinsics::pinhole(4, 4, 4.0, 4.0, 2.0, 2.0),
            labels: None,
            time_ns: 0,
        })
    }

    fn stop(&mut self, _: &str) -> Result<(), RobotError> {
        self.stopped = true;
        Ok(())
    }
}

/// Returns a fixed chunk: each step is an offset applied to the current wrist pose, or an
/// absolute pose, as drawn by the strategy.
struct FuzzPolicy {
    steps: Vec<Step>,
}

#[derive(Debug, Clone)]
enum Step {
    /// Translation (camera frame) and rotation vector added to the current pose.
    Offset([f64; 3], [f64; 3]),
    /// An absolute pose in the camera frame.
    Absolute([f64; 3], [f64; 4]),
}

impl ChunkPolicy for FuzzPolicy {
    fn name(&self) -> &str {
        "fuzz"
    }

    fn predict(
        &self,
        _: &RgbImage,
        _: &RgbImage,
        current: &Pose,
    ) -> Result<Vec<Pose>, PolicyError> {
        let mut pose = *current;
        Ok(self
            .steps
            .iter()
            .map(|s| {
                pose = match s {
                    Step::Offset(t, r) => Pose::from_parts(
                        Translation3::from(pose.translation.vector + Vector3::from(*t)),
                        UnitQuaternion::from_scaled_axis(Vector3::from(*r)) * pose.rotation,
                    ),
                    Step::Absolute(t, q) => Pose::from_parts(
                        Translation3::from(Vector3::from(*t)),
                        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
                            q[0], q[1], q[2], q[3],
                        )),
                    ),
                };
                pose
            })
            .collect())
    }
}

/// A finite value that is NaN, ±inf, or huge.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        prop_oneof![-1e9..-0.05f64, 0.05..1e9f64],
    ]
}

/// Mostly plausible steps (a policy's normal output), one in ten adversarial, and a few that
/// hold still (what a policy predicts at the end of a motion).
fn step() -> impl Strategy<Value = Step> {
    let small = || -0.015..0.015f64;
    let turn = || -0.05..0.05f64;
    let tiny = || -0.0005..0.0005f64;
    prop_oneof![
        36 => ([small(), small(), small()], [turn(), turn(), turn()])
            .prop_map(|(t, r)| Step::Offset(t, r)),
        4 => ([tiny(), tiny(), tiny()], [tiny(), tiny(), tiny()])
            .prop_map(|(t, r)| Step::Offset(t, r)),
        1 => (0usize..6, wild(), [small(), small(), small()]).prop_map(|(k, v, t)| {
            let mut all = [t[0], t[1], t[2], 0.0, 0.0, 0.0];
            all[k] = v;
            Step::Offset([all[0], all[1], all[2]], [all[3], all[4], all[5]])
        }),
        1 => [-0.5..0.5f64, -0.5..0.5f64, -0.5..0.5f64]
            .prop_map(|t| Step::Offset(t, [0.0; 3])),
        1 => [-3.2..3.2f64, -3.2..3.2f64, -3.2..3.2f64]
            .prop_map(|r| Step::Offset([0.0; 3], r)),
        1 => ([-5.0..5.0f64, -5.0..5.0f64, -5.0..5.0f64], [-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64])
            .prop_map(|(t, q)| Step::Absolute(t, q)),
    ]
}

/// A start configuration: home, a random one inside the limits, one just inside the guard's
/// margin at one end, or one inside that margin (within the joint's range, where a collision
/// or another controller may have left the arm).
fn start(dof: usize) -> impl Strategy<Value = (u8, Vec<f64>)> {
    (0u8..4, proptest::collection::vec(0.0..1.0f64, dof))
}

/// The robot's own fault: none mostly, one in 50 episodes each kind.
fn fault() -> impl Strategy<Value = Fault> {
    prop_oneof![
        48 => Just(Fault::None),
        1 => Just(Fault::MissingJoint),
        1 => Just(Fault::NanJoint),
    ]
}

/// Each joint at `fraction` of the way along `kind`'s range (see [`start`]).
fn start_q(arm: &ArmModel, margin: f64, kind: u8, fractions: &[f64]) -> Vec<f64> {
    arm.joints
        .iter()
        .zip(fractions)
        .zip(&arm.home)
        .map(|((j, f), home)| match kind {
            0 => *home,
            1 => j.lower + 0.05 + f * (j.upper - j.lower - 0.1),
            // Just inside the margin at one end: small moves may cross it.
            2 => {
                if *f < 0.5 {
                    j.lower + margin + 0.0005
                } else {
                    j.upper - margin - 0.0005
                }
            }
            // Inside the margin: a command that stays here is refused.
            _ => {
                if *f < 0.5 {
                    j.lower + 0.5 * margin
                } else {
                    j.upper - 0.5 * margin
                }
            }
        })
        .collect()
}

#[test]
fn no_adversarial_chunk_gets_a_command_past_the_limits() {
    let cases = 10_000;
    let arms = [ArmModel::franka_panda(), ArmModel::widowx_250s()];
    let endings = RefCell::new(BTreeMap::<String, usize>::new());
    let kinds = RefCell::new(KindCounts::default());
    let (commands, violations) = (RefCell::new(0usize), RefCell::new(Vec::<String>::new()));
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    });
    let strategy = (
        0usize..2,
        start(7),
        fault(),
        proptest::collection::vec(step(), 10),
    );
    let result = runner.run(&strategy, |(which, (kind, fractions), fault, steps)| {
        let arm = arms[which].clone();
        let limits = SafetyLimits::for_arm(&arm);
        let q = start_q(&arm, limits.joint_margin, kind, &fractions);
        let mut robot = RecordingRobot {
            arm: arm.clone(),
            limits,
            q,
            commands: 0,
            violations: Vec::new(),
            stopped: false,
            fault,
        };
        let t_bc = Pose::from_parts(
            Translation3::new(0.6, 0.1, 0.5),
            UnitQuaternion::from_euler_angles(-2.2, 0.0, 1.6),
        );
        let mut log = EpisodeLog::disabled();
        let executor = Executor::new(
            &mut robot,
            SafetyGuard::new(arm.clone(), limits),
            Retargeting::with_default_offset(t_bc),
            GripperGeometry::default(),
            &mut log,
            ExecutorConfig {
                max_queries: 1,
                ..ExecutorConfig::default()
            },
        );
        let report = executor
            .run_post_grasp(&FuzzPolicy { steps }, &RgbImage::new(4, 4))
            .expect("the fake robot never errs");
        for refusal in &report.refusals {
            kinds.borrow_mut().add(refusal);
        }
        let key = match &report.outcome {
            Outcome::Failure { .. } => report
                .refusals
                .last()
                .map(|r| KINDS[kind_index(r)].to_string())
                .unwrap_or_else(|| "failure without refusal".into()),
            other => other.label(),
        };
        *endings.borrow_mut().entry(key).or_default() += 1;
        *commands.borrow_mut() += robot.commands;
        violations.borrow_mut().extend(robot.violations);
        Ok(())
    });
    result.expect("the runner completes");
    let endings = endings.into_inner();
    let kinds = kinds.into_inner();
    let commands = commands.into_inner();
    let violations = violations.into_inner();
    println!(
        "safety fuzz: {cases} chunks, {commands} commands sent, {} violations",
        violations.len()
    );
    println!("episode endings: {endings:?}");
    println!("safety fuzz refusals by kind: {kinds}");
    assert!(
        violations.is_empty(),
        "first violations: {:?}",
        &violations[..violations.len().min(5)]
    );
    // The fuzz must exercise both sides: executed steps and every kind of refusal.
    assert!(commands > 10_000, "only {commands} commands were executed");
    assert!(
        kinds.missing().is_empty(),
        "no {:?} refusal in {kinds}",
        kinds.missing()
    );
}
