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

/// The most sweeps the SVD of [`nearest_rotation`] takes (a 3×3 converges in a handful).
const SVD_SWEEPS: usize = 100;

/// The rotation nearest to `m` (in the Frobenius norm): `U·Vᵀ` of its SVD, with the sign of the
/// weakest direction flipped if that is a reflection. nalgebra's `Rotation3::from_matrix`
/// iterates without bound, and on a near-rotation from a damaged grasp file it never returned
/// (`fuzz_graspnet_npy`); the SVD here is bounded, and a matrix it cannot factor falls back to
/// the closed-form quaternion of the matrix.
pub fn nearest_rotation(m: &Matrix3<f64>) -> UnitQuaternion<f64> {
    let closed_form =
        || UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*m));
    let Some(svd) = nalgebra::SVD::try_new(*m, true, true, f64::EPSILON, SVD_SWEEPS) else {
        return closed_form();
    };
    let (Some(mut u), Some(v_t)) = (svd.u, svd.v_t) else {
        return closed_form();
    };
    // Singular values come sorted, largest first: column 2 is the weakest direction.
    if (u * v_t).determinant() < 0.0 {
        u.column_mut(2).neg_mut();
    }
    let nearest = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(u * v_t));
    if nearest.coords.iter().all(|c| c.is_finite()) {
        nearest
    } else {
        closed_form()
    }
}

/// A pose from a position and a rotation matrix (re-orthonormalized, since detector output and
/// JSON round trips are not exactly orthonormal).
pub fn pose_from_matrix(position: Vector3<f64>, rotation: &Matrix3<f64>) -> Pose {
    Isometry3::from_parts(Translation3::from(position), nearest_rotation(rotation))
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
    fn half_turns_and_noisy_near_half_turns_come_back() {
        // An exact half turn about z, and the same with detector-like noise on every entry.
        let half = Matrix3::new(-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0);
        let noise = Matrix3::from_fn(|r, c| 2e-4 * (((3 * r + c) as f64) * 0.7).sin());
        for (m, tolerance) in [(half, 1e-12), (half + noise, 1e-3)] {
            let pose = pose_from_matrix(Vector3::zeros(), &m);
            let angle = pose
                .rotation
                .angle_to(&UnitQuaternion::from_rotation_matrix(
                    &Rotation3::from_matrix_unchecked(half),
                ));
            assert!(angle < tolerance, "{angle} rad from the half turn");
        }
    }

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
