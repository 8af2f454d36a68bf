//! Articulated furniture parts: a drawer on a prismatic joint or a door on a revolute (hinge)
//! joint, each with a handle. The joint position is explicit state the caller owns; everything
//! here is a pure function of it.

use nalgebra::{Point3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::render::Mesh;
use zm_core::pose::Pose;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// Slides along the axis; the position is metres.
    Prismatic,
    /// Turns about the axis through `pivot` (right-hand rule); the position is radians.
    Revolute,
}

/// A one-degree-of-freedom joint, in the world frame. Position 0 is the rest (closed) state the
/// part's `rest_pose` describes; positions grow as the part opens.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Joint {
    pub kind: JointKind,
    /// Unit axis in the world frame: the sliding direction, or the hinge axis.
    pub axis: Unit<Vector3<f64>>,
    /// A world point on the hinge axis (unused by prismatic joints).
    pub pivot: Point3<f64>,
    pub lower: f64,
    pub upper: f64,
}

impl Joint {
    /// The world-frame rigid motion taking the part from position 0 to position `q`.
    pub fn motion(&self, q: f64) -> Pose {
        match self.kind {
            JointKind::Prismatic => Pose::from_parts(
                Translation3::from(self.axis.into_inner() * q),
                UnitQuaternion::identity(),
            ),
            JointKind::Revolute => {
                let rotation = UnitQuaternion::from_axis_angle(&self.axis, q);
                let pivot = self.pivot.coords;
                // Rotate about the axis through the pivot: p ↦ R(p − c) + c.
                Pose::from_parts(Translation3::from(pivot - rotation * pivot), rotation)
            }
        }
    }

    pub fn clamp(&self, q: f64) -> f64 {
        q.clamp(self.lower, self.upper)
    }

    pub fn range(&self) -> f64 {
        self.upper - self.lower
    }

    /// The position a fraction `f` (0 = lower, 1 = upper) through the range.
    pub fn at_fraction(&self, f: f64) -> f64 {
        self.lower + f * self.range()
    }

    /// How far through the range `q` is (0 = lower, 1 = upper).
    pub fn fraction(&self, q: f64) -> f64 {
        if self.range() <= 0.0 {
            0.0
        } else {
            (q - self.lower) / self.range()
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PartKind {
    Drawer,
    /// A cupboard door on a vertical hinge.
    Door,
}

/// A bar handle. Its frame (`T_part_handle`): origin at the bar's centre (the grasp point), x along
/// the bar, z pointing out of the front the handle is mounted on, y = z × x.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Handle {
    pub t_part_handle: Pose,
    pub length: f64,
    /// The bar's thickness (a square section).
    pub thickness: f64,
    /// How far the bar stands off the front.
    pub standoff: f64,
}

/// A drawer or door: its mesh in its own frame, where that frame sits at joint position 0, the
/// joint, and the handle.
#[derive(Debug, Clone, PartialEq)]
pub struct ArticulatedPart {
    pub name: String,
    pub kind: PartKind,
    pub joint: Joint,
    /// `T_world_part` at joint position 0.
    pub rest_pose: Pose,
    /// The part (handle included) in the part frame.
    pub mesh: Mesh,
    pub handle: Handle,
    /// The outward unit normal of the part's front at position 0, world frame.
    pub front_normal: Unit<Vector3<f64>>,
    /// Width and height of the front panel, metres.
    pub front_size: [f64; 2],
}

impl ArticulatedPart {
    /// `T_world_part` at joint position `q` (clamped to the limits).
    pub fn part_pose(&self, q: f64) -> Pose {
        self.joint.motion(self.joint.clamp(q)) * self.rest_pose
    }

    /// `T_world_handle` at joint position `q` (clamped): where a hand or gripper grasps.
    pub fn handle_pose(&self, q: f64) -> Pose {
        self.part_pose(q) * self.handle.t_part_handle
    }

    /// The part's mesh in the world frame at joint position `q` (clamped).
    pub fn mesh_at(&self, q: f64) -> Mesh {
        self.mesh.clone().transformed(&self.part_pose(q))
    }

    /// The outward front normal at position `q`.
    pub fn front_normal_at(&self, q: f64) -> Unit<Vector3<f64>> {
        let motion = self.joint.motion(self.joint.clamp(q));
        Unit::new_normalize(motion.rotation * self.front_normal.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn revolute_motion_keeps_the_pivot_fixed_and_turns_about_the_axis() {
        let joint = Joint {
            kind: JointKind::Revolute,
            axis: Vector3::z_axis(),
            pivot: Point3::new(1.0, 2.0, 0.0),
            lower: 0.0,
            upper: 2.0,
        };
        let m = joint.motion(std::f64::consts::FRAC_PI_2);
        assert!((m * joint.pivot - joint.pivot).norm() < 1e-12);
        // A point one metre along +x of the pivot swings to +y.
        let p = m * Point3::new(2.0, 2.0, 0.5);
        assert!((p - Point3::new(1.0, 3.0, 0.5)).norm() < 1e-12, "{p}");
    }

    #[test]
    fn prismatic_motion_translates_along_the_axis() {
        let joint = Joint {
            kind: JointKind::Prismatic,
            axis: Vector3::y_axis(),
            pivot: Point3::origin(),
            lower: 0.0,
            upper: 0.4,
        };
        let p = joint.motion(0.3) * Point3::new(1.0, 1.0, 1.0);
        assert!((p - Point3::new(1.0, 1.3, 1.0)).norm() < 1e-12);
        assert_eq!(joint.clamp(0.9), 0.4);
        assert!((joint.fraction(0.2) - 0.5).abs() < 1e-12);
    }
}
