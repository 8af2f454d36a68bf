//! Placing the robot and the camera for an object skill, as an experimenter would: the robot
//! stands in front of the counter where a nominal grasp of the object can follow the skill's
//! whole motion, and the camera looks on from where the person of the training videos stood.

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use zm_core::pose::Pose;

use super::object_scene::{Closing, ObjectScene};
use super::placement::{
    COMFORT, Placement, comfortably_inside, follows, nominal_grasp_rotations, onlooking_camera,
    placement_ik,
};
use crate::gripper::GripperGeometry;
use crate::kinematics::ArmModel;
use crate::safety::SafetyLimits;

/// The fingertips stay this far above the counter.
const TIP_CLEARANCE: f64 = 0.004;

/// The straight-on grasps of the object's grasp bar (TCP in the object frame), as on a handle:
/// approach into the bar's surface, jaws closing across it, the TCP as deep as the object's
/// middle there allows without the palm or fingertips touching the object or the counter.
pub fn nominal_object_grasps(scene: &ObjectScene, gripper: &GripperGeometry) -> [Pose; 2] {
    let object = &scene.stage.held.object;
    let bar = object.grasp_bar();
    let t_bar_object = bar.t_object_bar.inverse();
    // How deep the object goes under the bar along the approach (bar −z).
    let through = scene
        .surface()
        .iter()
        .map(|(p, _)| t_bar_object * p)
        .filter(|q| q.y.abs() < 0.01 && q.x.abs() < bar.length / 2.0)
        .map(|q| -q.z)
        .fold(0.0, f64::max);
    let palm_room = gripper.finger_length - gripper.tip - 0.005;
    let mut depth = (through / 2.0).min(palm_room);
    // Approaching downwards, the fingertips (beyond the TCP) must clear the counter.
    let start = scene.stage.held.pose * bar.t_object_bar;
    let approach = start.rotation * -Vector3::z();
    if approach.z < -0.1 {
        let height = start.translation.z - scene.counter_z - TIP_CLEARANCE;
        depth = depth.min(height / -approach.z - gripper.tip);
    }
    nominal_grasp_rotations().map(|rotation| {
        bar.t_object_bar * Pose::from_parts(Translation3::new(0.0, 0.0, -depth.max(0.0)), rotation)
    })
}

/// Whether the arm's gripper can take the object at all: the nominal grasp, fully open, holds
/// it with some room to spare.
pub fn fits(scene: &ObjectScene, gripper: &GripperGeometry, arm: &ArmModel) -> bool {
    let t_object_tcp = nominal_object_grasps(scene, gripper)[0];
    match scene.closing(gripper, &(scene.pose * t_object_tcp), gripper.max_width) {
        Closing::Held { width } => {
            width >= arm.gripper_width[0] + 0.002 && width <= gripper.max_width - 0.004
        }
        _ => false,
    }
}

/// Draws placements until one passes the reachability check, at most `tries` times.
pub fn random_object_placement<R: Rng + ?Sized>(
    rng: &mut R,
    scene: &ObjectScene,
    gripper: &GripperGeometry,
    arm: &ArmModel,
    limits: &SafetyLimits,
    tries: usize,
) -> Option<Placement> {
    (0..tries).find_map(|_| try_placement(rng, scene, gripper, arm, limits))
}

fn try_placement<R: Rng + ?Sized>(
    rng: &mut R,
    scene: &ObjectScene,
    gripper: &GripperGeometry,
    arm: &ArmModel,
    limits: &SafetyLimits,
) -> Option<Placement> {
    let stage = &scene.stage;
    let start = stage.held.pose.translation.vector;
    let end = stage.held_pose_at(1.0).translation.vector;
    let reference = (start + end) / 2.0;
    let reach = if arm.dof() >= 7 { 0.85 } else { 0.62 };
    let base_position = Vector3::new(
        reference.x + rng.random_range(-0.12..0.12),
        reference.y + reach * rng.random_range(0.45..0.62),
        (reference.z - rng.random_range(0.05..0.35)).max(0.0),
    );
    let yaw = -std::f64::consts::FRAC_PI_2 + rng.random_range(-0.25..0.25);
    let t_wb = Pose::from_parts(
        Translation3::from(base_position),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    );
    let t_bw = t_wb.inverse();
    let (grasp_q, t_b_grasp) = reachable_grasp(scene, gripper, arm, limits, &t_bw, rng)?;
    let home = Pose::from_parts(
        Translation3::from(
            t_b_grasp.translation.vector - t_b_grasp.rotation * Vector3::z() * 0.2
                + t_bw.rotation * Vector3::z() * 0.06,
        ),
        t_b_grasp.rotation
            * UnitQuaternion::from_euler_angles(
                rng.random_range(-0.26..0.26),
                rng.random_range(-0.26..0.26),
                rng.random_range(-1.22..1.22),
            ),
    );
    let home_q = arm
        .inverse(&home, &grasp_q, &placement_ik(), rng)
        .ok()
        .map(|s| s.q)
        .filter(|q| comfortably_inside(arm, q, COMFORT))?;
    // The person of the training videos stood in front of the counter, above the work.
    let clearance = (0..=8)
        .map(|k| stage.held_pose_at(k as f64 / 8.0).translation.y + 0.3)
        .fold(f64::MIN, f64::max);
    let target = Point3::from(start.lerp(&reference, 0.4) + Vector3::new(0.0, 0.0, 0.03));
    let t_cw = onlooking_camera(rng, &Point3::from(reference), clearance, &target);
    Some(Placement {
        t_wb,
        t_cw,
        home_q,
        grasp_q,
    })
}

/// A nominal grasp at the start from which tracking IK follows the object's whole path, inside
/// the workspace and clear of the joint limits; its configuration and base-frame TCP pose.
fn reachable_grasp<R: Rng + ?Sized>(
    scene: &ObjectScene,
    gripper: &GripperGeometry,
    arm: &ArmModel,
    limits: &SafetyLimits,
    t_bw: &Pose,
    rng: &mut R,
) -> Option<(Vec<f64>, Pose)> {
    let stage = &scene.stage;
    for t_object_tcp in nominal_object_grasps(scene, gripper) {
        let grasp_at = |s: f64| t_bw * stage.held_pose_at(s) * t_object_tcp;
        let Ok(first) = arm.inverse(&grasp_at(0.0), &arm.home, &placement_ik(), rng) else {
            continue;
        };
        if !comfortably_inside(arm, &first.q, COMFORT) {
            continue;
        }
        let steps = 16;
        let path = (1..=steps).map(|k| grasp_at(k as f64 / steps as f64));
        if follows(arm, limits, first.q.clone(), path, rng) {
            return Some((first.q, grasp_at(0.0)));
        }
    }
    None
}
