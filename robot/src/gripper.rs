//! The parallel gripper's geometry in the TCP frame (z = approach, y = jaw-closing axis, x = y × z),
//! shared by the simulator's mesh and grasp test, the grasp sampler's collision checks and the
//! approach's shape cast, so all of them agree on where the fingers are.

use nalgebra::{Point3, Vector3};
use parry3d_f64::shape::Cuboid;
use zm_core::pose::Pose;
use zm_world::render::{Material, Mesh, Texture};
use zm_world::scene::labels;

/// Dimensions in metres. The fingertips lie at `z = tip`, the fingers run back to
/// `z = tip − finger_length`, and the palm continues behind them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperGeometry {
    pub max_width: f64,
    pub finger_length: f64,
    /// Along y (the closing axis).
    pub finger_thickness: f64,
    /// Along x.
    pub finger_breadth: f64,
    pub tip: f64,
    pub palm_depth: f64,
    pub palm_breadth: f64,
}

/// A box in the TCP frame: its centre pose and half extents.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TcpBox {
    pub t_tcp_box: Pose,
    pub half_extents: Vector3<f64>,
}

impl TcpBox {
    pub fn cuboid(&self) -> Cuboid {
        Cuboid::new(self.half_extents)
    }

    /// Whether a TCP-frame point lies inside.
    pub fn contains(&self, p_tcp: &Point3<f64>) -> bool {
        let local = self.t_tcp_box.inverse_transform_point(p_tcp);
        (0..3).all(|i| local[i].abs() <= self.half_extents[i])
    }
}

impl Default for GripperGeometry {
    /// Franka-Hand-like proportions.
    fn default() -> Self {
        Self {
            max_width: 0.08,
            finger_length: 0.045,
            finger_thickness: 0.012,
            finger_breadth: 0.02,
            tip: 0.01,
            palm_depth: 0.03,
            palm_breadth: 0.06,
        }
    }
}

impl GripperGeometry {
    /// The default geometry opened to at most `max_width`.
    pub fn with_max_width(max_width: f64) -> Self {
        Self {
            max_width,
            ..Self::default()
        }
    }

    fn finger_centre_z(&self) -> f64 {
        self.tip - self.finger_length / 2.0
    }

    /// The two fingers at opening `width` (inner faces at y = ±width/2).
    pub fn fingers(&self, width: f64) -> [TcpBox; 2] {
        let half = Vector3::new(
            self.finger_breadth / 2.0,
            self.finger_thickness / 2.0,
            self.finger_length / 2.0,
        );
        let y = width / 2.0 + self.finger_thickness / 2.0;
        [y, -y].map(|y| TcpBox {
            t_tcp_box: Pose::translation(0.0, y, self.finger_centre_z()),
            half_extents: half,
        })
    }

    /// The palm behind the fingers, spanning the fully open hand.
    pub fn palm(&self) -> TcpBox {
        TcpBox {
            t_tcp_box: Pose::translation(
                0.0,
                0.0,
                self.tip - self.finger_length - self.palm_depth / 2.0,
            ),
            half_extents: Vector3::new(
                self.palm_breadth / 2.0,
                self.max_width / 2.0 + self.finger_thickness,
                self.palm_depth / 2.0,
            ),
        }
    }

    /// The region between the fingers at opening `width`: what a closing grasp holds.
    pub fn closing_region(&self, width: f64) -> TcpBox {
        TcpBox {
            t_tcp_box: Pose::translation(0.0, 0.0, self.finger_centre_z()),
            half_extents: Vector3::new(
                self.finger_breadth / 2.0,
                width / 2.0,
                self.finger_length / 2.0,
            ),
        }
    }

    /// Fingers and palm: the boxes that must not touch anything.
    pub fn collision_boxes(&self, width: f64) -> Vec<TcpBox> {
        let mut boxes = self.fingers(width).to_vec();
        boxes.push(self.palm());
        boxes
    }

    /// The gripper (fingers, palm and a wrist stub) as a mesh in the world frame, labelled as
    /// the robot.
    pub fn mesh(&self, t_world_tcp: &Pose, width: f64) -> Mesh {
        let metal = Material::new(
            [0.82, 0.83, 0.85],
            Texture::Noise {
                scale: 0.02,
                amplitude: 0.04,
            },
            labels::ROBOT,
        );
        let dark = Material::plain([0.15, 0.15, 0.16], labels::ROBOT);
        let mut mesh = Mesh::new();
        for (k, b) in self.fingers(width).iter().enumerate() {
            let material = if k == 0 { dark } else { metal };
            mesh.append(&Mesh::cuboid(b.half_extents, material).transformed(&b.t_tcp_box));
        }
        let palm = self.palm();
        mesh.append(&Mesh::cuboid(palm.half_extents, metal).transformed(&palm.t_tcp_box));
        let wrist_start = self.tip - self.finger_length - self.palm_depth;
        let wrist = Mesh::cylinder(0.035, 0.06, 12, dark).transformed(&Pose::translation(
            0.0,
            0.0,
            wrist_start - 0.06,
        ));
        mesh.append(&wrist);
        mesh.transformed(t_world_tcp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_closing_region_lies_between_the_fingers_and_in_front_of_the_palm() {
        let g = GripperGeometry::default();
        let region = g.closing_region(0.05);
        assert!(region.contains(&Point3::new(0.0, 0.02, 0.0)));
        assert!(!region.contains(&Point3::new(0.0, 0.03, 0.0)));
        let [left, right] = g.fingers(0.05);
        assert!(left.contains(&Point3::new(0.0, 0.031, 0.0)));
        assert!(right.contains(&Point3::new(0.0, -0.031, 0.0)));
        assert!(
            g.palm()
                .contains(&Point3::new(0.0, 0.0, g.tip - g.finger_length - 0.01))
        );
        assert!(!g.palm().contains(&Point3::origin()));
    }
}
