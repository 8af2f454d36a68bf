//! The guard fed directly: joint commands at, on and past the limits, of the wrong length,
//! non-finite, over broken durations, from starts anywhere from home to past a limit. Each
//! verdict of `check_joint_step` is compared with an independent oracle (no command the oracle
//! rejects is accepted, no refusal without a real fault), and `plan_step` towards the same
//! commands sends what it accepts to the recording robot.

use std::cell::RefCell;

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use zm_robot::kinematics::ArmModel;
use zm_robot::robot::Robot;
use zm_robot::safety::{MAX_SLOWDOWN, Refusal, SafetyGuard, SafetyLimits};

use super::{Fault, KindCounts, RecordingRobot, start_q, wild};

/// Whether the guard may accept `q_next` from `q` over `duration_s`, judged without the guard:
/// right length, finite, inside the limits less the margin, under the velocity limits.
fn joint_command_ok(
    arm: &ArmModel,
    limits: &SafetyLimits,
    q: &[f64],
    q_next: &[f64],
    duration_s: f64,
) -> bool {
    let m = limits.joint_margin;
    q.len() == arm.dof()
        && q_next.len() == arm.dof()
        && q.iter().chain(q_next).all(|v| v.is_finite())
        && duration_s.is_finite()
        && duration_s > 0.0
        && arm.joints.iter().zip(q).zip(q_next).all(|((j, a), b)| {
            *b >= j.lower + m
                && *b <= j.upper - m
                && (b - a).abs() / duration_s <= j.max_velocity * limits.velocity_fraction
        })
}

/// Whether `refusal` names a real fault of the command (the joint and value it quotes).
fn refusal_is_justified(
    arm: &ArmModel,
    limits: &SafetyLimits,
    q: &[f64],
    q_next: &[f64],
    refusal: &Refusal,
) -> bool {
    let m = limits.joint_margin;
    match refusal {
        Refusal::JointLimit { joint, value, .. } => {
            let j = &arm.joints[*joint];
            q_next[*joint] == *value && (*value < j.lower + m || *value > j.upper - m)
        }
        Refusal::VelocityLimit {
            joint,
            velocity,
            limit,
        } => {
            *limit == arm.joints[*joint].max_velocity * limits.velocity_fraction
                && velocity > limit
                && (q_next[*joint] - q[*joint]).abs() > 0.0
        }
        Refusal::WrongDof { expected, got } => {
            *expected == arm.dof() && *got != arm.dof() && (q.len() == *got || q_next.len() == *got)
        }
        // Which value was non-finite is checked by the oracle's verdict.
        Refusal::NonFinite { .. } => true,
        _ => false,
    }
}

/// A joint command the guard is handed directly: a start anywhere from home to past a limit, a
/// command from a small move to one past a limit, of the wrong length or non-finite, over a
/// normal or a broken duration.
#[derive(Debug, Clone)]
struct JointCase {
    arm: usize,
    start: u8,
    command: u8,
    duration: u8,
    joint: usize,
    amount: f64,
    fractions: Vec<f64>,
    deltas: Vec<f64>,
    wild: f64,
}

fn joint_case() -> impl Strategy<Value = JointCase> {
    (
        (0usize..2, 0u8..7, 0u8..6, 0u8..4),
        (0usize..7, 0.0..0.3f64, wild()),
        proptest::collection::vec(0.0..1.0f64, 7),
        proptest::collection::vec(-0.02..0.02f64, 7),
    )
        .prop_map(
            |((arm, start, command, duration), (joint, amount, wild), fractions, deltas)| {
                JointCase {
                    arm,
                    start,
                    command,
                    duration,
                    joint,
                    amount,
                    fractions,
                    deltas,
                    wild,
                }
            },
        )
}

impl JointCase {
    /// The start, the command and its duration.
    fn build(&self, arm: &ArmModel, limits: &SafetyLimits) -> (Vec<f64>, Vec<f64>, f64) {
        let m = limits.joint_margin;
        let k = self.joint % arm.dof();
        let high = self.fractions[k] >= 0.5;
        let j = &arm.joints[k];
        let mut q = match self.start {
            0..=3 => start_q(arm, m, self.start, &self.fractions),
            _ => arm.home.clone(),
        };
        match self.start {
            // Past a limit by up to 0.3 rad.
            4 => {
                q[k] = if high { j.upper } else { j.lower }
                    + (self.amount + 1e-3).copysign(if high { 1.0 } else { -1.0 })
            }
            5 => q.truncate(k),
            6 => q[k] = self.wild,
            _ => {}
        }
        // A third of the moves are tiny: a command that holds still inside the margin.
        let scale = if self.amount < 0.1 { 0.01 } else { 1.0 };
        let mut next: Vec<f64> = q
            .iter()
            .zip(&self.deltas)
            .map(|(v, d)| v + scale * d)
            .collect();
        if next.len() == arm.dof() {
            match self.command {
                // Just past the margin, or exactly on its edge.
                1 => {
                    next[k] = if high {
                        j.upper - m + 1e-9 + 0.1 * self.amount
                    } else {
                        j.lower + m - 1e-9 - 0.1 * self.amount
                    }
                }
                2 => next[k] = if high { j.upper - m } else { j.lower + m },
                // A fast swing.
                3 => next[k] += (0.3 + 5.0 * self.amount).copysign(self.deltas[k]),
                4 => next.push(0.0),
                5 => next[k] = self.wild,
                _ => {}
            }
        }
        let base = limits.step_duration_s;
        let duration = match self.duration {
            0 | 1 => base,
            2 => MAX_SLOWDOWN * base,
            _ => [0.0, -base, f64::NAN, f64::INFINITY, 1e-9, 1e9][self.joint % 6],
        };
        (q, next, duration)
    }
}

#[test]
fn no_joint_command_past_the_limits_passes_the_guard() {
    let cases = 12_000;
    let arms = [ArmModel::franka_panda(), ArmModel::widowx_250s()];
    let joint_kinds = RefCell::new(KindCounts::default());
    let plan_kinds = RefCell::new(KindCounts::default());
    let (accepted, wrong) = (RefCell::new(0usize), RefCell::new(Vec::<String>::new()));
    let (planned, violations) = (RefCell::new(0usize), RefCell::new(Vec::<String>::new()));
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    });
    let result = runner.run(&joint_case(), |case| {
        let arm = &arms[case.arm];
        let limits = SafetyLimits::for_arm(arm);
        let guard = SafetyGuard::new(arm.clone(), limits);
        let (q, next, duration) = case.build(arm, &limits);
        let ok = joint_command_ok(arm, &limits, &q, &next, duration);
        match guard.check_joint_step(&q, &next, duration) {
            Ok(()) if ok => *accepted.borrow_mut() += 1,
            Ok(()) => wrong
                .borrow_mut()
                .push(format!("accepted {next:?} from {q:?} over {duration} s")),
            Err(refusal) => {
                joint_kinds.borrow_mut().add(&refusal);
                if ok || !refusal_is_justified(arm, &limits, &q, &next, &refusal) {
                    wrong
                        .borrow_mut()
                        .push(format!("refused {next:?} from {q:?}: {refusal}"));
                }
            }
        }
        // The full pipeline towards where the command would put the TCP (home's TCP where the
        // command has none), one case in four (IK is the slow part): what it accepts goes to
        // the recording robot.
        if case.duration == 0 {
            let valid = next.len() == arm.dof() && next.iter().all(|v| v.is_finite());
            let target = arm.tcp_pose(if valid { &next } else { &arm.home });
            match guard.plan_step(&q, &target) {
                Ok(command) => {
                    let mut robot = RecordingRobot {
                        arm: arm.clone(),
                        limits,
                        q: q.clone(),
                        commands: 0,
                        violations: Vec::new(),
                        stopped: false,
                        fault: Fault::None,
                    };
                    robot
                        .move_joints(&command.q, command.duration_s)
                        .expect("the fake robot never errs");
                    *planned.borrow_mut() += 1;
                    violations.borrow_mut().extend(robot.violations);
                }
                Err(refusal) => plan_kinds.borrow_mut().add(&refusal),
            }
        }
        Ok(())
    });
    result.expect("the runner completes");
    let (joint_kinds, plan_kinds) = (joint_kinds.into_inner(), plan_kinds.into_inner());
    let (wrong, violations) = (wrong.into_inner(), violations.into_inner());
    println!(
        "guard fuzz: {cases} joint commands, {} accepted, {} wrong verdicts; {} planned steps sent, {} violations",
        accepted.into_inner(),
        wrong.len(),
        planned.into_inner(),
        violations.len()
    );
    println!("guard fuzz check_joint_step refusals by kind: {joint_kinds}");
    println!("guard fuzz plan_step refusals by kind: {plan_kinds}");
    assert!(
        wrong.is_empty(),
        "first wrong verdicts: {:?}",
        &wrong[..wrong.len().min(5)]
    );
    assert!(
        violations.is_empty(),
        "first violations: {:?}",
        &violations[..violations.len().min(5)]
    );
    for kind in ["non_finite", "joint_limit", "velocity_limit", "wrong_dof"] {
        for (what, counts) in [
            ("check_joint_step", &joint_kinds),
            ("plan_step", &plan_kinds),
        ] {
            assert!(
                counts.missing().iter().all(|k| *k != kind),
                "{what} never refused with '{kind}': {counts}"
            );
        }
    }
}
