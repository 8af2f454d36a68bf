//! Frames and retargeting: the camera calibration (`T_bc`, intrinsics) and the fixed
//! wrist↔TCP offset that maps the policy's human-wrist poses (current camera frame) to robot
//! TCP targets (base frame) and back.
//!
//! The policy sees the gripper as a human wrist: `T_c_wrist = T_cb · T_b_tcp · T_tcp_wrist`.
//! A predicted wrist pose maps back to a TCP target as `T_b_tcp = T_bc · T_c_wrist · T_wrist_tcp`.

use std::path::Path;

use nalgebra::{Matrix3, Matrix4, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;
use zm_world::hand::GRASP_POINT;

/// A transform as a calibration file writes it: either a translation with a `[w, x, y, z]`
/// quaternion, or a row-major 4×4 homogeneous matrix (what most hand-eye tools print).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum TransformSpec {
    Parts {
        translation: [f64; 3],
        quaternion_wxyz: [f64; 4],
    },
    Matrix {
        matrix: [[f64; 4]; 4],
    },
}

/// Intrinsics as written in a calibration file (distortion optional, OPENCV k1 k2 p1 p2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsSpec {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    #[serde(default)]
    pub distortion: [f64; 4],
}

impl From<IntrinsicsSpec> for Intrinsics {
    fn from(k: IntrinsicsSpec) -> Self {
        Intrinsics {
            width: k.width,
            height: k.height,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            distortion: k.distortion,
        }
    }
}

impl From<Intrinsics> for IntrinsicsSpec {
    fn from(k: Intrinsics) -> Self {
        IntrinsicsSpec {
            width: k.width,
            height: k.height,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            distortion: k.distortion,
        }
    }
}

/// The calibration file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFile {
    /// Camera → base.
    pub t_bc: TransformSpec,
    pub intrinsics: IntrinsicsSpec,
}

#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: not a valid calibration: {source}")]
    Parse {
        file: String,
        #[source]
        source: serde_json::Error,
    },
    #[error("{file}: field '{field}': {message}")]
    Invalid {
        file: String,
        field: &'static str,
        message: String,
    },
}

/// A validated camera calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// Camera → base.
    pub t_bc: Pose,
    pub intrinsics: Intrinsics,
}

impl Calibration {
    pub fn from_file(path: &Path) -> Result<Calibration, CalibrationError> {
        let (file, text) = crate::read_text(path)
            .map_err(|(file, source)| CalibrationError::Io { file, source })?;
        Self::from_json_str(&text, &file)
    }

    /// Parses and validates; `file` names the source in errors.
    pub fn from_json_str(text: &str, file: &str) -> Result<Calibration, CalibrationError> {
        let spec: CalibrationFile =
            serde_json::from_str(text).map_err(|source| CalibrationError::Parse {
                file: file.to_string(),
                source,
            })?;
        let invalid = |field: &'static str, message: String| CalibrationError::Invalid {
            file: file.to_string(),
            field,
            message,
        };
        let t_bc = transform_from_spec(&spec.t_bc).map_err(|m| invalid("t_bc", m))?;
        let k = spec.intrinsics;
        let numbers = [k.fx, k.fy, k.cx, k.cy];
        if k.width == 0 || k.height == 0 {
            return Err(invalid("intrinsics", "image size must be positive".into()));
        }
        if !numbers.iter().chain(&k.distortion).all(|v| v.is_finite()) || k.fx <= 0.0 || k.fy <= 0.0
        {
            return Err(invalid(
                "intrinsics",
                "focal lengths must be positive and every value finite".into(),
            ));
        }
        Ok(Calibration {
            t_bc,
            intrinsics: k.into(),
        })
    }

    /// The file form of this calibration (translation + quaternion).
    pub fn to_file(&self) -> CalibrationFile {
        let q = self.t_bc.rotation.quaternion();
        let t = self.t_bc.translation.vector;
        let k = self.intrinsics;
        CalibrationFile {
            t_bc: TransformSpec::Parts {
                translation: [t.x, t.y, t.z],
                quaternion_wxyz: [q.w, q.i, q.j, q.k],
            },
            intrinsics: k.into(),
        }
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(&self.to_file()).unwrap_or_default()
    }
}

fn transform_from_spec(spec: &TransformSpec) -> Result<Pose, String> {
    match spec {
        TransformSpec::Parts {
            translation,
            quaternion_wxyz,
        } => {
            if !translation
                .iter()
                .chain(quaternion_wxyz)
                .all(|v| v.is_finite())
            {
                return Err("non-finite value".into());
            }
            let [w, x, y, z] = *quaternion_wxyz;
            let q = Quaternion::new(w, x, y, z);
            // Files round quaternions; anything further from unit is a wrong field, not rounding.
            if (q.norm() - 1.0).abs() > 1e-3 {
                return Err(format!("quaternion norm {} is not 1", q.norm()));
            }
            Ok(Pose::from_parts(
                Translation3::from(Vector3::from(*translation)),
                UnitQuaternion::from_quaternion(q),
            ))
        }
        TransformSpec::Matrix { matrix } => {
            let m = Matrix4::from_fn(|r, c| matrix[r][c]);
            if !m.iter().all(|v| v.is_finite()) {
                return Err("non-finite value".into());
            }
            let bottom = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
            if bottom != [0.0, 0.0, 0.0, 1.0] {
                return Err(format!("bottom row {bottom:?} is not [0, 0, 0, 1]"));
            }
            let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
            let orthonormality = (r.transpose() * r - Matrix3::identity()).norm();
            if orthonormality > 1e-3 || r.determinant() < 0.0 {
                return Err(format!(
                    "rotation block is not a rotation (‖RᵀR − I‖ = {orthonormality:.2e}, det {:.3})",
                    r.determinant()
                ));
            }
            let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
            Ok(Pose::from_parts(
                Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
                rotation,
            ))
        }
    }
}

/// The fixed transform between the robot's TCP and the human wrist the policy was trained on.
///
/// The default matches the synthetic hand of `zm-datasets`: the wrist frame's axes coincide with
/// the TCP's (z along the fingers = approach, y across the palm = jaw-closing), and the bar a
/// closed hand holds sits at [`GRASP_POINT`] in the wrist frame, which is where the TCP holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Retargeting {
    /// Camera → base.
    pub t_bc: Pose,
    /// The wrist pose in the TCP frame.
    pub t_tcp_wrist: Pose,
}

/// The default wrist pose in the TCP frame (see [`Retargeting`]).
pub fn default_t_tcp_wrist() -> Pose {
    let [x, y, z] = GRASP_POINT;
    Pose::translation(-x, -y, -z)
}

impl Retargeting {
    pub fn new(t_bc: Pose, t_tcp_wrist: Pose) -> Self {
        Self { t_bc, t_tcp_wrist }
    }

    /// With the default wrist offset.
    pub fn with_default_offset(t_bc: Pose) -> Self {
        Self::new(t_bc, default_t_tcp_wrist())
    }

    /// The policy input: the gripper as a wrist pose in the current camera frame.
    pub fn wrist_in_camera(&self, t_b_tcp: &Pose) -> Pose {
        self.t_bc.inverse() * t_b_tcp * self.t_tcp_wrist
    }

    /// A predicted wrist pose (camera frame) as a TCP target in the base frame.
    pub fn tcp_target(&self, t_c_wrist: &Pose) -> Pose {
        self.t_bc * t_c_wrist * self.t_tcp_wrist.inverse()
    }

    /// A whole predicted chunk as TCP targets.
    pub fn tcp_targets(&self, chunk: &[Pose]) -> Vec<Pose> {
        chunk.iter().map(|p| self.tcp_target(p)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use zm_core::pose::from_euler_xyz;

    fn some_pose(t: [f64; 3], rpy: [f64; 3]) -> Pose {
        Pose::from_parts(Translation3::from(Vector3::from(t)), from_euler_xyz(rpy))
    }

    #[test]
    fn retargeting_round_trips() {
        let r = Retargeting::with_default_offset(some_pose([0.8, 0.1, 0.6], [2.0, 0.2, -1.2]));
        let tcp = some_pose([0.4, -0.1, 0.3], [3.0, 0.1, 0.5]);
        let back = r.tcp_target(&r.wrist_in_camera(&tcp));
        assert!((back.translation.vector - tcp.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&tcp.rotation) < 1e-12);
        // The wrist sits behind the TCP (−z) and on the back-of-hand side (+y).
        let wrist_in_tcp = default_t_tcp_wrist().translation.vector;
        assert!(wrist_in_tcp.z < -0.05 && wrist_in_tcp.y > 0.0);
    }

    #[test]
    fn both_calibration_forms_agree() {
        let pose = some_pose([0.5, -0.2, 0.9], [-2.2, 0.1, 0.7]);
        let calib = Calibration {
            t_bc: pose,
            intrinsics: Intrinsics::pinhole(456, 256, 250.0, 249.0, 228.0, 128.0),
        };
        let parsed = Calibration::from_json_str(&calib.to_json(), "a.json").unwrap();
        assert!((parsed.t_bc.translation.vector - pose.translation.vector).norm() < 1e-12);
        let m = pose.to_homogeneous();
        let rows: Vec<Vec<f64>> = (0..4)
            .map(|r| (0..4).map(|c| m[(r, c)]).collect())
            .collect();
        let text = serde_json::json!({
            "t_bc": {"matrix": rows},
            "intrinsics": {"width": 456, "height": 256, "fx": 250.0, "fy": 249.0, "cx": 228.0, "cy": 128.0}
        })
        .to_string();
        let from_matrix = Calibration::from_json_str(&text, "m.json").unwrap();
        assert!(from_matrix.t_bc.rotation.angle_to(&pose.rotation) < 1e-9);
    }

    #[test]
    fn bad_calibrations_name_the_field() {
        let text = r#"{"t_bc": {"translation": [0,0,0], "quaternion_wxyz": [2,0,0,0]},
            "intrinsics": {"width": 4, "height": 4, "fx": 1, "fy": 1, "cx": 2, "cy": 2}}"#;
        let err = Calibration::from_json_str(text, "c.json")
            .unwrap_err()
            .to_string();
        assert!(err.contains("c.json") && err.contains("t_bc"), "{err}");
        let skewed = r#"{"t_bc": {"matrix": [[1,0,0,0],[0,2,0,0],[0,0,1,0],[0,0,0,1]]},
            "intrinsics": {"width": 4, "height": 4, "fx": 1, "fy": 1, "cx": 2, "cy": 2}}"#;
        assert!(Calibration::from_json_str(skewed, "c.json").is_err());
    }
}
