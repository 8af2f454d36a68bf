//! Random, seeded placement of the robot base and the camera around the task's part, as an
//! experimenter would set up a trial: the robot stands in front of the part where it can reach
//! the handle along the whole motion to success, and the camera looks at the handle from where
//! a person of the training videos would stand (above, in front, a little to the right).

use nalgebra::{Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use zm_core::pose::Pose;
use zm_world::camera_motion::egocentric_eye;
use zm_world::camera_motion::look_at;
use zm_world::scene::{ArticulatedPart, PartKind};

use super::task::SimTask;
use crate::kinematics::{ArmModel, IkOptions};
use crate::safety::SafetyLimits;

/// Where everything stands in the kitchen's world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// Base → world.
    pub t_wb: Pose,
    /// World → camera.
    pub t_cw: Pose,
    /// The arm's start configuration: the gripper backed off in front of the handle.
    pub home_q: Vec<f64>,
    /// A nominal straight-on grasp of the handle at the task's start that can follow the part
    /// to success (the scripted grasp of the post-grasp ablations).
    pub grasp_q: Vec<f64>,
}

/// The TCP orientation of a straight-on grasp on a handle, in the handle frame: approach into
/// the front (TCP z = −handle z), jaws closing across the bar (TCP y = ±handle y).
pub fn nominal_grasp_rotations() -> [UnitQuaternion<f64>; 2] {
    let straight = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
    let flipped = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    [straight, flipped].map(|r| UnitQuaternion::from_rotation_matrix(&r))
}

/// Draws placements until one passes the reachability check, at most `tries` times.
pub fn random_placement<R: Rng + ?Sized>(
    rng: &mut R,
    part: &ArticulatedPart,
    task: &SimTask,
    arm: &ArmModel,
    limits: &SafetyLimits,
    tries: usize,
) -> Option<Placement> {
    (0..tries).find_map(|_| try_placement(rng, part, task, arm, limits))
}

fn try_placement<R: Rng + ?Sized>(
    rng: &mut R,
    part: &ArticulatedPart,
    task: &SimTask,
    arm: &ArmModel,
    limits: &SafetyLimits,
) -> Option<Placement> {
    let start = part.handle_pose(task.q_start).translation.vector;
    let success = part.handle_pose(task.q_success()).translation.vector;
    let reference = (start + success) / 2.0;
    // +1 when the camera stands on the +x side of the part.
    let camera_side = match part.kind {
        PartKind::Door => (part.joint.pivot.x - start.x).signum(),
        PartKind::Drawer => {
            if rng.random_bool(0.5) {
                1.0
            } else {
                -1.0
            }
        }
    };
    let reach = if arm.dof() >= 7 { 0.85 } else { 0.62 };
    let base_position = Vector3::new(
        reference.x - camera_side * rng.random_range(0.0..0.15),
        reference.y + reach * rng.random_range(0.5..0.68),
        (reference.z - rng.random_range(0.0..0.3)).max(0.0),
    );
    // The base's x axis faces the cabinet (world −y), give or take.
    let yaw = -std::f64::consts::FRAC_PI_2 + rng.random_range(-0.25..0.25);
    let t_wb = Pose::from_parts(
        Translation3::from(base_position),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    );
    let t_bw = t_wb.inverse();
    let grasp_q = reachable_grasp(part, task, arm, limits, &t_bw, rng)?;
    let home_q = home_configuration(part, task, arm, &t_bw, &grasp_q, rng)?;

    // The camera stands where the people of the training videos stand (see
    // `egocentric_eye`), clear of the part's sweep, as the paper sets its camera up.
    let beyond = task.q_start + 1.15 * (task.q_success() - task.q_start);
    let clearance = (0..=8)
        .map(|k| {
            let q = task.q_start + (beyond - task.q_start) * k as f64 / 8.0;
            part.handle_pose(q).translation.y + 0.26
        })
        .fold(f64::MIN, f64::max);
    // Looking at the handle where it starts keeps it nearest the image centre, where the
    // affordance heuristic looks first.
    let target = Point3::from(start.lerp(&reference, 0.3) + Vector3::new(0.0, 0.03, 0.0));
    let t_cw = onlooking_camera(rng, &Point3::from(reference), clearance, &target);
    Some(Placement {
        t_wb,
        t_cw,
        home_q,
        grasp_q,
    })
}

/// World → camera of a camera where a person of the training videos would stand (see
/// `egocentric_eye`), beyond `clearance_y`, looking at `target`.
pub(super) fn onlooking_camera<R: Rng + ?Sized>(
    rng: &mut R,
    reference: &Point3<f64>,
    clearance_y: f64,
    target: &Point3<f64>,
) -> Pose {
    let eye = egocentric_eye(rng, reference, clearance_y);
    let r_wc = look_at(&eye, target, rng.random_range(-0.05..0.05));
    Pose::from_parts(Translation3::from(eye.coords), r_wc).inverse()
}

/// Whether tracking IK from `q` follows the TCP `targets` (base frame) inside the workspace
/// and clear of the joint limits.
pub(super) fn follows<R: Rng + ?Sized>(
    arm: &ArmModel,
    limits: &SafetyLimits,
    mut q: Vec<f64>,
    targets: impl IntoIterator<Item = Pose>,
    rng: &mut R,
) -> bool {
    targets.into_iter().all(|target| {
        let inside = limits
            .workspace
            .contains(&Point3::from(target.translation.vector));
        match arm.inverse(&target, &q, &IkOptions::tracking(), rng) {
            Ok(s) if inside && comfortably_inside(arm, &s.q, COMFORT) => {
                q = s.q;
                true
            }
            _ => false,
        }
    })
}

/// The configuration grasping the handle at the task's start, provided that one of the nominal
/// grasps can follow the handle, by tracking IK, from start to past the success point.
fn reachable_grasp<R: Rng + ?Sized>(
    part: &ArticulatedPart,
    task: &SimTask,
    arm: &ArmModel,
    limits: &SafetyLimits,
    t_bw: &Pose,
    rng: &mut R,
) -> Option<Vec<f64>> {
    let beyond = task.q_start + 1.15 * (task.q_success() - task.q_start);
    for rotation in nominal_grasp_rotations() {
        let grasp_at = |q: f64| {
            t_bw * part.handle_pose(q) * Pose::from_parts(Translation3::identity(), rotation)
        };
        let Ok(first) = arm.inverse(&grasp_at(task.q_start), &arm.home, &placement_ik(), rng)
        else {
            continue;
        };
        let steps = 12;
        let path = (1..=steps)
            .map(|k| grasp_at(task.q_start + (beyond - task.q_start) * k as f64 / steps as f64));
        let followed = follows(arm, limits, first.q.clone(), path, rng);
        if followed && comfortably_inside(arm, &first.q, COMFORT) {
            return Some(first.q);
        }
    }
    None
}

/// Placement is rejection sampling: a placement whose IK needs many restarts is cheaper to
/// redraw than to solve.
pub(super) fn placement_ik() -> IkOptions {
    IkOptions {
        restarts: 3,
        max_iterations: 200,
        ..IkOptions::global()
    }
}

/// Planned configurations keep this far from the joint limits (radians), so the executor's
/// small corrections never run into one.
pub(super) const COMFORT: f64 = 0.2;

pub(super) fn comfortably_inside(arm: &ArmModel, q: &[f64], margin: f64) -> bool {
    q.iter()
        .zip(&arm.joints)
        .all(|(v, j)| *v > j.lower + margin && *v < j.upper - margin)
}

/// The start configuration: the grasp backed off 0.22 m along the approach and raised 0.06 m,
/// with the gripper turned at random about its approach axis (up to ±70°) and tilted (±15°),
/// as a robot parked in a generic pose would be; found from the grasp configuration so the arm
/// need not swing to reach it.
fn home_configuration<R: Rng + ?Sized>(
    part: &ArticulatedPart,
    task: &SimTask,
    arm: &ArmModel,
    t_bw: &Pose,
    grasp_q: &[f64],
    rng: &mut R,
) -> Option<Vec<f64>> {
    let grasp = arm.tcp_pose(grasp_q);
    let front = t_bw.rotation * part.front_normal_at(task.q_start).into_inner();
    let up = t_bw.rotation * Vector3::z();
    let turn = UnitQuaternion::from_euler_angles(
        rng.random_range(-0.26..0.26),
        rng.random_range(-0.26..0.26),
        rng.random_range(-1.22..1.22),
    );
    let home = Pose::from_parts(
        Translation3::from(grasp.translation.vector + front * 0.22 + up * 0.06),
        grasp.rotation * turn,
    );
    arm.inverse(&home, grasp_q, &placement_ik(), rng)
        .ok()
        .map(|s| s.q)
        .filter(|q| comfortably_inside(arm, q, COMFORT))
}
