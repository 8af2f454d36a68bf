//! A held handle: the part follows the gripper along the joint's feasible motion.
//!
//! The gripper's commanded position is projected on what the joint allows (a slide along the
//! axis, or a turn about the hinge, within the limits). The part moves there, and the gripper
//! ends where the rigidly held handle puts it. The rest of the commanded motion (pulling against
//! the hinge, pushing past a limit, twisting the handle) is resisted, measured and counted; past
//! a slip distance the fingers lose the handle.

use nalgebra::{Point3, Vector3};
use zm_core::pose::Pose;
use zm_world::scene::{ArticulatedPart, JointKind, Kitchen, KitchenState};

use crate::gripper::GripperGeometry;

/// The open jaws: where the TCP is, how wide open, how far they close.
#[derive(Debug, Clone, Copy)]
pub struct Jaws<'a> {
    pub gripper: &'a GripperGeometry,
    pub t_world_tcp: Pose,
    pub width: f64,
    pub min_width: f64,
}

/// The handle, if any, between the open fingers: a bar crossing the closing region, not lying
/// along the closing axis, thin enough for the current opening. Its part and thickness.
pub fn handle_between_fingers(
    kitchen: &Kitchen,
    state: &KitchenState,
    jaws: &Jaws,
) -> Option<(usize, f64)> {
    let t_tcp_world = jaws.t_world_tcp.inverse();
    let region = jaws.gripper.closing_region(jaws.width);
    kitchen.parts.iter().enumerate().find_map(|(i, part)| {
        let handle = part.handle;
        let pose = t_tcp_world * part.handle_pose(state.position(i));
        let along = pose.rotation * Vector3::x();
        // Too thick to enter the open jaws, or thinner than the jaws can close on.
        if along.y.abs() > 0.7
            || handle.thickness + 0.002 > jaws.width
            || handle.thickness < jaws.min_width
        {
            return None;
        }
        let half = handle.length / 2.0 - 2.0 * handle.thickness;
        let crosses = (0..=10).any(|k| {
            let x = -half + 2.0 * half * k as f64 / 10.0;
            region.contains(&(pose * Point3::new(x, 0.0, 0.0)))
        });
        crosses.then_some((i, handle.thickness))
    })
}

/// The gripper holds part `part`'s handle; `t_handle_tcp` is where it took hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    pub part: usize,
    pub t_handle_tcp: Pose,
}

/// The outcome of one commanded motion while holding.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Follow {
    /// The part's new joint position.
    pub q: f64,
    /// Where the held handle puts the TCP (world frame).
    pub t_world_tcp: Pose,
    /// Distance between the commanded and the constrained TCP position, metres.
    pub resisted_translation: f64,
    /// Angle between the commanded and the constrained TCP orientation, radians.
    pub resisted_rotation: f64,
}

impl Hold {
    /// The TCP pose the handle holds it at when the joint is at `q`.
    pub fn tcp_at(&self, part: &ArticulatedPart, q: f64) -> Pose {
        part.handle_pose(q) * self.t_handle_tcp
    }

    /// Moves the part as the commanded TCP `commanded` (world frame) drags it from joint
    /// position `q`.
    pub fn follow(&self, part: &ArticulatedPart, q: f64, commanded: &Pose) -> Follow {
        let joint = &part.joint;
        let held = self.tcp_at(part, q).translation.vector;
        let target = commanded.translation.vector;
        let axis = joint.axis.into_inner();
        let delta = match joint.kind {
            JointKind::Prismatic => (target - held).dot(&axis),
            JointKind::Revolute => {
                let pivot = joint.pivot.coords;
                let flat = |v: Vector3<f64>| v - axis * v.dot(&axis);
                let (from, to) = (flat(held - pivot), flat(target - pivot));
                if from.norm() < 1e-6 || to.norm() < 1e-6 {
                    0.0
                } else {
                    from.cross(&to).dot(&axis).atan2(from.dot(&to))
                }
            }
        };
        let q_new = joint.clamp(q + delta);
        let t_world_tcp = self.tcp_at(part, q_new);
        Follow {
            q: q_new,
            t_world_tcp,
            resisted_translation: (t_world_tcp.translation.vector - target).norm(),
            resisted_rotation: t_world_tcp.rotation.angle_to(&commanded.rotation),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, Unit, UnitQuaternion};
    use zm_world::render::Mesh;
    use zm_world::scene::{Handle, Joint, PartKind};

    fn part(kind: JointKind) -> ArticulatedPart {
        ArticulatedPart {
            name: "p".into(),
            kind: if kind == JointKind::Prismatic {
                PartKind::Drawer
            } else {
                PartKind::Door
            },
            joint: Joint {
                kind,
                axis: if kind == JointKind::Prismatic {
                    Vector3::y_axis()
                } else {
                    Vector3::z_axis()
                },
                pivot: Point3::origin(),
                lower: 0.0,
                upper: 1.0,
            },
            rest_pose: Pose::identity(),
            mesh: Mesh::new(),
            handle: Handle {
                t_part_handle: Pose::translation(0.5, 0.05, 0.0),
                length: 0.15,
                thickness: 0.012,
                standoff: 0.03,
            },
            front_normal: Unit::new_normalize(Vector3::y()),
            front_size: [0.5, 0.5],
        }
    }

    fn hold_at_handle(p: &ArticulatedPart) -> Hold {
        let _ = p;
        Hold {
            part: 0,
            t_handle_tcp: Pose::identity(),
        }
    }

    #[test]
    fn a_drawer_follows_the_pull_and_resists_the_sideways_part() {
        let p = part(JointKind::Prismatic);
        let h = hold_at_handle(&p);
        let start = h.tcp_at(&p, 0.0);
        let pulled = Pose::translation(0.03, 0.1, 0.0) * start;
        let f = h.follow(&p, 0.0, &pulled);
        assert!((f.q - 0.1).abs() < 1e-12);
        assert!((f.resisted_translation - 0.03).abs() < 1e-12);
        // Pushing past the closed limit moves nothing and is all resisted.
        let pushed = Pose::translation(0.0, -0.05, 0.0) * start;
        let f = h.follow(&p, 0.0, &pushed);
        assert_eq!(f.q, 0.0);
        assert!((f.resisted_translation - 0.05).abs() < 1e-12);
    }

    #[test]
    fn a_door_turns_with_a_tangential_pull_and_resists_a_radial_one() {
        let p = part(JointKind::Revolute);
        let h = hold_at_handle(&p);
        let start = h.tcp_at(&p, 0.0);
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2);
        let swung = Pose::from_parts(Translation3::identity(), turn) * start;
        let f = h.follow(&p, 0.0, &swung);
        assert!((f.q - 0.2).abs() < 1e-9 && f.resisted_translation < 1e-9);
        assert!(f.resisted_rotation < 1e-9);
        let radial = Pose::translation(0.1, 0.0, 0.0) * start;
        let f = h.follow(&p, 0.0, &radial);
        assert!(f.q.abs() < 1e-9 && (f.resisted_translation - 0.1).abs() < 1e-9);
    }
}
