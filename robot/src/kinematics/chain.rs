//! Forward kinematics and the geometric Jacobian of an [`ArmModel`], for both chain conventions.

use nalgebra::{DMatrix, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use zm_core::pose::Pose;

use super::arm::{ArmModel, ChainSpec, DhLink};

/// A joint's rotation axis in the base frame at some configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointAxis {
    pub point: Point3<f64>,
    pub direction: Unit<Vector3<f64>>,
}

/// The result of forward kinematics: the TCP and flange poses in the base frame and every
/// joint's axis (what the Jacobian is built from).
#[derive(Debug, Clone, PartialEq)]
pub struct ForwardKinematics {
    pub t_base_flange: Pose,
    pub t_base_tcp: Pose,
    pub axes: Vec<JointAxis>,
}

impl ForwardKinematics {
    /// The 6×n geometric Jacobian at the TCP, base frame: rows 0..3 linear velocity, 3..6
    /// angular velocity, one column per joint.
    pub fn jacobian(&self) -> DMatrix<f64> {
        let p = Point3::from(self.t_base_tcp.translation.vector);
        let mut j = DMatrix::zeros(6, self.axes.len());
        for (i, axis) in self.axes.iter().enumerate() {
            let z = axis.direction.into_inner();
            let linear = z.cross(&(p - axis.point));
            for r in 0..3 {
                j[(r, i)] = linear[r];
                j[(r + 3, i)] = z[r];
            }
        }
        j
    }
}

fn rot_x(angle: f64) -> Pose {
    Pose::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), angle),
    )
}

fn rot_z(angle: f64) -> Pose {
    Pose::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle),
    )
}

/// `RotX(alpha) · TransX(a)`: the part of a modified-DH row that comes before the joint.
fn dh_before_joint(link: &DhLink) -> Pose {
    rot_x(link.alpha) * Pose::translation(link.a, 0.0, 0.0)
}

/// `RotZ(theta) · TransZ(d)`: the joint's rotation and the offset along its axis.
fn dh_joint(link: &DhLink, theta: f64) -> Pose {
    rot_z(theta + link.theta_offset) * Pose::translation(0.0, 0.0, link.d)
}

impl ArmModel {
    /// Forward kinematics at `q` (one value per joint; missing values count as 0).
    pub fn forward(&self, q: &[f64]) -> ForwardKinematics {
        let angle = |i: usize| q.get(i).copied().unwrap_or(0.0);
        let mut axes = Vec::with_capacity(self.dof());
        let t_base_flange = match &self.chain {
            ChainSpec::ModifiedDh { links, flange } => {
                let mut t = Pose::identity();
                for (i, link) in links.iter().enumerate() {
                    t *= dh_before_joint(link);
                    axes.push(JointAxis {
                        point: Point3::from(t.translation.vector),
                        direction: Unit::new_normalize(t.rotation * Vector3::z()),
                    });
                    t *= dh_joint(link, angle(i));
                }
                t * dh_before_joint(flange) * dh_joint(flange, 0.0)
            }
            ChainSpec::ProductOfExponentials { home, screws } => {
                let mut t = Pose::identity();
                for (i, screw) in screws.iter().enumerate() {
                    let omega = Unit::new_normalize(Vector3::from(screw.omega));
                    // For a pure rotation v = −ω × q, so ω × v is the point of the axis nearest
                    // the origin.
                    let on_axis = Point3::from(omega.cross(&Vector3::from(screw.v)));
                    axes.push(JointAxis {
                        point: t * on_axis,
                        direction: t.rotation * omega,
                    });
                    t *= rotation_about(&on_axis, &omega, angle(i));
                }
                t * home.to_pose()
            }
        };
        ForwardKinematics {
            t_base_tcp: t_base_flange * self.t_flange_tcp,
            t_base_flange,
            axes,
        }
    }

    /// The TCP pose at `q`, base frame.
    pub fn tcp_pose(&self, q: &[f64]) -> Pose {
        self.forward(q).t_base_tcp
    }
}

/// The rigid motion turning space by `angle` about the axis through `point` along `axis`.
fn rotation_about(point: &Point3<f64>, axis: &Unit<Vector3<f64>>, angle: f64) -> Pose {
    let rotation = UnitQuaternion::from_axis_angle(axis, angle);
    Pose::from_parts(
        Translation3::from(point.coords - rotation * point.coords),
        rotation,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

    fn assert_close(a: Vector3<f64>, b: Vector3<f64>, tol: f64) {
        assert!((a - b).norm() < tol, "{a} vs {b}");
    }

    #[test]
    fn franka_at_zero_has_its_flange_above_the_base() {
        let arm = ArmModel::franka_panda();
        let fk = arm.forward(&[0.0; 7]);
        // 0.333 + 0.316 + 0.384 − 0.107 up, a4 + a5 + a7 = 0.088 forward, flange z down.
        assert_close(
            fk.t_base_flange.translation.vector,
            Vector3::new(0.088, 0.0, 0.926),
            1e-9,
        );
        assert_close(
            fk.t_base_flange.rotation * Vector3::z(),
            -Vector3::z(),
            1e-9,
        );
        assert_close(
            fk.t_base_tcp.translation.vector,
            Vector3::new(0.088, 0.0, 0.926 - 0.1034),
            1e-9,
        );
    }

    #[test]
    fn franka_ready_pose_matches_the_documented_tcp() {
        // libfranka's O_T_EE in the ready pose: (0.30689, 0, 0.48688), gripper pointing down,
        // hand x along base x.
        let arm = ArmModel::franka_panda();
        let q = [
            0.0,
            -FRAC_PI_4,
            0.0,
            -3.0 * FRAC_PI_4,
            0.0,
            FRAC_PI_2,
            FRAC_PI_4,
        ];
        let tcp = arm.tcp_pose(&q);
        assert_close(
            tcp.translation.vector,
            Vector3::new(0.30689, 0.0, 0.48688),
            1e-4,
        );
        assert_close(tcp.rotation * Vector3::z(), -Vector3::z(), 1e-9);
        assert_close(tcp.rotation * Vector3::x(), Vector3::x(), 1e-9);
    }

    #[test]
    fn widowx_at_zero_is_m() {
        let arm = ArmModel::widowx_250s();
        let fk = arm.forward(&[0.0; 6]);
        assert_close(
            fk.t_base_flange.translation.vector,
            Vector3::new(0.458325, 0.0, 0.36065),
            1e-12,
        );
        assert!(fk.t_base_flange.rotation.angle() < 1e-12);
        // The TCP convention: approach (z) along ee x, closing (y) along ee y.
        assert_close(fk.t_base_tcp.rotation * Vector3::z(), Vector3::x(), 1e-12);
        assert_close(fk.t_base_tcp.rotation * Vector3::y(), Vector3::y(), 1e-12);
    }

    #[test]
    fn widowx_waist_turns_the_arm_about_z() {
        let arm = ArmModel::widowx_250s();
        let p = arm
            .forward(&[FRAC_PI_2, 0.0, 0.0, 0.0, 0.0, 0.0])
            .t_base_flange;
        assert_close(
            p.translation.vector,
            Vector3::new(0.0, 0.458325, 0.36065),
            1e-9,
        );
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        for arm in [ArmModel::franka_panda(), ArmModel::widowx_250s()] {
            let q: Vec<f64> = (0..arm.dof()).map(|i| 0.3 - 0.17 * i as f64).collect();
            let fk = arm.forward(&q);
            let j = fk.jacobian();
            let h = 1e-6;
            for i in 0..arm.dof() {
                let mut qh = q.clone();
                qh[i] += h;
                let th = arm.tcp_pose(&qh);
                let dp = (th.translation.vector - fk.t_base_tcp.translation.vector) / h;
                let dr = (th.rotation * fk.t_base_tcp.rotation.inverse()).scaled_axis() / h;
                for r in 0..3 {
                    assert!(
                        (j[(r, i)] - dp[r]).abs() < 1e-5,
                        "{} linear col {i}",
                        arm.name
                    );
                    assert!(
                        (j[(r + 3, i)] - dr[r]).abs() < 1e-5,
                        "{} angular col {i}",
                        arm.name
                    );
                }
            }
        }
    }
}
