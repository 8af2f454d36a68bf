//! Rigid poses and the named transforms every crate shares.
//!
//! A transform is named `T_<to><from>`: `T_cw` maps world points into the camera frame, which is
//! how COLMAP (and so EPIC-Fields) stores a registered image. Camera frames follow OpenCV: x right,
//! y down, z forward. Units are metres and radians.

use nalgebra::{Isometry3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};

/// A rigid transform in f64. Which frames it maps between is carried by the variable's name.
pub type Pose = Isometry3<f64>;

/// Builds `T_cw` from a COLMAP image entry `[qw, qx, qy, qz, tx, ty, tz]`:
/// `X_cam = R(q)·X_world + t`. The quaternion is normalized, since text files round it.
pub fn pose_from_colmap(qvec_wxyz: [f64; 4], tvec: [f64; 3]) -> Pose {
    let [w, x, y, z] = qvec_wxyz;
    let rotation = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    Isometry3::from_parts(Translation3::new(tvec[0], tvec[1], tvec[2]), rotation)
}

/// The inverse of [`pose_from_colmap`]: `[qw, qx, qy, qz, tx, ty, tz]` with `qw ≥ 0`.
pub fn pose_to_colmap(t_cw: &Pose) -> [f64; 7] {
    let mut q = *t_cw.rotation.quaternion();
    if q.w < 0.0 {
        q = -q;
    }
    let t = t_cw.translation.vector;
    [q.w, q.i, q.j, q.k, t.x, t.y, t.z]
}

/// The most iterations the nearest-rotation search takes. nalgebra's `Rotation3::from_matrix`
/// iterates until its step is below machine epsilon, with no bound, and on some near-rotations
/// the step never gets there: a parsed grasp file hung in it (`fuzz_graspnet_npy`). Matrices
/// that converge do so within a few dozen steps, so the bound leaves their result unchanged.
const NEAREST_ROTATION_STEPS: usize = 10_000;

/// A pose from a position and a rotation matrix (re-orthonormalized, since detector output and
/// JSON round trips are not exactly orthonormal).
pub fn pose_from_matrix(position: Vector3<f64>, rotation: &Matrix3<f64>) -> Pose {
    let nearest = Rotation3::from_matrix_eps(
        rotation,
        f64::EPSILON,
        NEAREST_ROTATION_STEPS,
        Rotation3::identity(),
    );
    Isometry3::from_parts(
        Translation3::from(position),
        UnitQuaternion::from_rotation_matrix(&nearest),
    )
}

/// Euler angles as scipy's `as_euler('xyz')` (extrinsic x, then y, then z):
/// `R = Rz(γ)·Ry(β)·Rx(α)`, returned as `[α, β, γ]`.
pub fn euler_xyz(rotation: &UnitQuaternion<f64>) -> [f64; 3] {
    let (roll, pitch, yaw) = rotation.euler_angles();
    [roll, pitch, yaw]
}

/// The inverse of [`euler_xyz`].
pub fn from_euler_xyz(angles: [f64; 3]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(angles[0], angles[1], angles[2])
}

/// A rotation as a rotation vector (axis × angle, angle in [0, π]).
pub fn rotation_vector(rotation: &UnitQuaternion<f64>) -> Vector3<f64> {
    rotation.scaled_axis()
}

/// The inverse of [`rotation_vector`].
pub fn from_rotation_vector(v: Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(v)
}

/// The angle between two rotations, in radians, in [0, π].
pub fn rotation_distance(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colmap_round_trip_maps_points_as_colmap_does() {
        let q = [
            0.9869963248279318,
            -0.1204981051984862,
            -0.07128878202700877,
            0.07897069695042756,
        ];
        let t = [0.5124681328085394, -0.23932025692236122, 1.1663973640268137];
        let t_cw = pose_from_colmap(q, t);
        let back = pose_to_colmap(&t_cw);
        for (a, b) in back.iter().zip(q.iter().chain(t.iter())) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        // The world origin lands at t in the camera frame.
        let origin_in_camera = t_cw * nalgebra::Point3::origin();
        assert!((origin_in_camera.coords - Vector3::from(t)).norm() < 1e-12);
    }

    #[test]
    fn euler_xyz_is_extrinsic_xyz() {
        let angles = [0.3, -0.7, 2.9];
        let r = from_euler_xyz(angles);
        let expected = Rotation3::from_axis_angle(&Vector3::z_axis(), angles[2])
            * Rotation3::from_axis_angle(&Vector3::y_axis(), angles[1])
            * Rotation3::from_axis_angle(&Vector3::x_axis(), angles[0]);
        assert!((r.to_rotation_matrix().matrix() - expected.matrix()).norm() < 1e-12);
        let back = euler_xyz(&r);
        for (a, b) in back.iter().zip(angles.iter()) {
            assert!((a - b).abs() < 1e-12);
        }
    }
}
