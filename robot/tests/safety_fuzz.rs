//! The safety property: whatever chunk a policy returns (NaN, inf, huge jumps, targets outside
//! the workspace, wild rotations, starts next to joint limits), no command beyond the limits
//! ever reaches the robot. A recording fake robot checks every command it receives.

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
use zm_robot::safety::{SafetyGuard, SafetyLimits};

/// Accepts every command, checks it against the limits independently of the guard, and counts
/// violations.
struct RecordingRobot {
    arm: ArmModel,
    limits: SafetyLimits,
    q: Vec<f64>,
    commands: usize,
    violations: Vec<String>,
    stopped: bool,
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
        RobotState {
            q: self.q.clone(),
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

/// Mostly plausible steps (a policy's normal output), one in ten adversarial.
fn step() -> impl Strategy<Value = Step> {
    let small = || -0.015..0.015f64;
    let turn = || -0.05..0.05f64;
    prop_oneof![
        36 => ([small(), small(), small()], [turn(), turn(), turn()])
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

/// A start configuration: home, or a random one inside the limits, or one pressed against a
/// limit.
fn start(dof: usize) -> impl Strategy<Value = (u8, Vec<f64>)> {
    (0u8..3, proptest::collection::vec(0.0..1.0f64, dof))
}

#[test]
fn no_adversarial_chunk_gets_a_command_past_the_limits() {
    let cases = 10_000;
    let arms = [ArmModel::franka_panda(), ArmModel::widowx_250s()];
    let totals = RefCell::new(BTreeMap::<String, usize>::new());
    let (commands, violations) = (RefCell::new(0usize), RefCell::new(Vec::<String>::new()));
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    });
    let strategy = (0usize..2, start(7), proptest::collection::vec(step(), 10));
    let result = runner.run(&strategy, |(which, (kind, fractions), steps)| {
        let arm = arms[which].clone();
        let limits = SafetyLimits::for_arm(&arm);
        let q: Vec<f64> = arm
            .joints
            .iter()
            .zip(&fractions)
            .zip(&arm.home)
            .map(|((j, f), home)| match kind {
                0 => *home,
                1 => j.lower + 0.05 + f * (j.upper - j.lower - 0.1),
                // Just inside the margin at one end: small moves may cross it.
                _ => {
                    if *f < 0.5 {
                        j.lower + 0.0105
                    } else {
                        j.upper - 0.0105
                    }
                }
            })
            .collect();
        let mut robot = RecordingRobot {
            arm: arm.clone(),
            limits,
            q,
            commands: 0,
            violations: Vec::new(),
            stopped: false,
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
        let key = match &report.outcome {
            Outcome::Failure { .. } => report
                .refusals
                .last()
                .map(|r| {
                    serde_json::to_value(r).unwrap()["kind"]
                        .as_str()
                        .unwrap_or("?")
                        .to_string()
                })
                .unwrap_or_else(|| "failure without refusal".into()),
            other => other.label(),
        };
        *totals.borrow_mut().entry(key).or_default() += 1;
        *commands.borrow_mut() += robot.commands;
        violations.borrow_mut().extend(robot.violations);
        Ok(())
    });
    result.expect("the runner completes");
    let totals = totals.into_inner();
    let commands = commands.into_inner();
    let violations = violations.into_inner();
    println!(
        "safety fuzz: {cases} chunks, {commands} commands sent, {} violations",
        violations.len()
    );
    println!("episode endings: {totals:?}");
    assert!(
        violations.is_empty(),
        "first violations: {:?}",
        &violations[..violations.len().min(5)]
    );
    // The fuzz must exercise both sides: executed steps and every kind of refusal.
    assert!(commands > 10_000, "only {commands} commands were executed");
    // (Joint-limit refusals cannot arise here: the IK keeps its solutions inside a margin
    // larger than the guard's; the recording robot checks the limits all the same.)
    for kind in [
        "non_finite",
        "outside_workspace",
        "translation_step",
        "rotation_step",
        "ik_failed",
        "velocity_limit",
    ] {
        assert!(
            totals.get(kind).copied().unwrap_or(0) > 0,
            "no '{kind}' refusal in {totals:?}"
        );
    }
}
