//! The `relT+relO` decode of zm-datasets (`ActionRepr::decode`) without std: Δp added to the
//! current position, the rotation vector's rotation composed before the current orientation
//! (`R = exp([o]×) · R(t)`), with `libm` for the transcendental functions.

/// A unit quaternion `[x, y, z, w]`.
pub type Quat = [f64; 4];

/// A pose: position and orientation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub position: [f64; 3],
    pub rotation: Quat,
}

/// The rotation of rotation vector `v` (axis · angle).
pub fn quat_from_rotation_vector(v: [f64; 3]) -> Quat {
    let angle = libm::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if angle < 1e-12 {
        return [v[0] / 2.0, v[1] / 2.0, v[2] / 2.0, 1.0];
    }
    let s = libm::sin(angle / 2.0) / angle;
    [v[0] * s, v[1] * s, v[2] * s, libm::cos(angle / 2.0)]
}

/// `a · b`.
pub fn quat_mul(a: Quat, b: Quat) -> Quat {
    let [ax, ay, az, aw] = a;
    let [bx, by, bz, bw] = b;
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

/// Decode one `relT+relO` action relative to `current`.
pub fn decode_rel_t_rel_o(current: &Pose, action: &[f64; 6]) -> Pose {
    let p = current.position;
    let q = quat_mul(
        quat_from_rotation_vector([action[3], action[4], action[5]]),
        current.rotation,
    );
    let n = libm::sqrt(q.iter().map(|v| v * v).sum::<f64>());
    Pose {
        position: [p[0] + action[0], p[1] + action[1], p[2] + action[2]],
        rotation: [q[0] / n, q[1] / n, q[2] / n, q[3] / n],
    }
}
