//! The arm description file and its validated in-memory model.
//!
//! Two chain descriptions are accepted, so that the vendors' own tables can be copied verbatim:
//! modified (Craig) DH parameters, as Franka publishes them, and a product of exponentials (home
//! pose `M` plus space-frame screw axes), as Interbotix publishes the WidowX. Every joint is
//! revolute. The file also names the flange→TCP transform, whose frame convention is shared by
//! the whole crate: TCP z is the approach direction, TCP y the jaw-closing axis.

use std::path::Path;

use nalgebra::{Translation3, Vector3};
use serde::{Deserialize, Serialize};
use zm_core::pose::{Pose, from_euler_xyz};

/// A rigid transform as written in arm and calibration files: a translation in metres and an
/// extrinsic-xyz (URDF `rpy`) rotation in radians.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    #[serde(default)]
    pub translation: [f64; 3],
    #[serde(default)]
    pub rpy: [f64; 3],
}

impl PoseSpec {
    pub fn to_pose(&self) -> Pose {
        let [x, y, z] = self.translation;
        Pose::from_parts(Translation3::new(x, y, z), from_euler_xyz(self.rpy))
    }

    fn is_finite(&self) -> bool {
        self.translation
            .iter()
            .chain(&self.rpy)
            .all(|v| v.is_finite())
    }
}

/// One row of a modified-DH table: `T = RotX(alpha) · TransX(a) · RotZ(theta + theta_offset) · TransZ(d)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DhLink {
    pub a: f64,
    pub d: f64,
    pub alpha: f64,
    #[serde(default)]
    pub theta_offset: f64,
}

/// A space-frame screw axis `(ω, v)` of a revolute joint (|ω| = 1, ω·v = 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Screw {
    pub omega: [f64; 3],
    pub v: [f64; 3],
}

/// How the chain's geometry is written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "convention", rename_all = "snake_case", deny_unknown_fields)]
pub enum ChainSpec {
    /// Craig's modified DH: one row per joint, then a fixed `flange` row (its theta is 0).
    ModifiedDh { links: Vec<DhLink>, flange: DhLink },
    /// Product of exponentials: `T(q) = Π exp([S_i] q_i) · M`, `M` the flange at q = 0.
    ProductOfExponentials { home: PoseSpec, screws: Vec<Screw> },
}

/// Limits and name of one joint (radians, rad/s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointSpec {
    pub name: String,
    pub lower: f64,
    pub upper: f64,
    pub max_velocity: f64,
}

/// The arm file as written on disk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmFile {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub chain: ChainSpec,
    pub joints: Vec<JointSpec>,
    /// Flange → TCP.
    pub tcp: PoseSpec,
    /// A comfortable configuration to start from and to seed IK with.
    pub home: Vec<f64>,
    /// Gripper opening range in metres.
    pub gripper_width: [f64; 2],
}

/// A problem with an arm file: which file, which field, what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum ArmError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: not a valid arm description: {source}")]
    Parse {
        file: String,
        #[source]
        source: serde_json::Error,
    },
    #[error("{file}: field '{field}': {message}")]
    Invalid {
        file: String,
        field: String,
        message: String,
    },
    #[error(
        "unknown built-in arm '{0}' (built in: franka_panda, widowx_250s; or give a .json file)"
    )]
    UnknownBuiltin(String),
}

/// A validated arm.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmModel {
    pub name: String,
    pub chain: ChainSpec,
    pub joints: Vec<JointSpec>,
    /// Flange → TCP.
    pub t_flange_tcp: Pose,
    pub home: Vec<f64>,
    pub gripper_width: [f64; 2],
}

const FRANKA_JSON: &str = include_str!("../../arms/franka_panda.json");
const WIDOWX_JSON: &str = include_str!("../../arms/widowx_250s.json");

impl ArmModel {
    /// The Franka Panda with its hand (REFERENCE §6).
    pub fn franka_panda() -> ArmModel {
        Self::from_json_str(FRANKA_JSON, "arms/franka_panda.json")
            .unwrap_or_else(|e| unreachable!("the shipped Franka file is valid: {e}"))
    }

    /// The Interbotix WidowX 250 S (REFERENCE §6).
    pub fn widowx_250s() -> ArmModel {
        Self::from_json_str(WIDOWX_JSON, "arms/widowx_250s.json")
            .unwrap_or_else(|e| unreachable!("the shipped WidowX file is valid: {e}"))
    }

    /// A built-in arm by name, or an arm file when `name` ends in `.json`.
    pub fn by_name_or_file(name: &str) -> Result<ArmModel, ArmError> {
        match name {
            "franka_panda" | "franka" | "panda" => Ok(Self::franka_panda()),
            "widowx_250s" | "widowx" | "wx250s" => Ok(Self::widowx_250s()),
            path if path.ends_with(".json") => Self::from_file(Path::new(path)),
            other => Err(ArmError::UnknownBuiltin(other.to_string())),
        }
    }

    pub fn from_file(path: &Path) -> Result<ArmModel, ArmError> {
        let (file, text) =
            crate::read_text(path).map_err(|(file, source)| ArmError::Io { file, source })?;
        Self::from_json_str(&text, &file)
    }

    /// Parses and validates an arm description; `file` names it in errors.
    pub fn from_json_str(text: &str, file: &str) -> Result<ArmModel, ArmError> {
        let spec: ArmFile = serde_json::from_str(text).map_err(|source| ArmError::Parse {
            file: file.to_string(),
            source,
        })?;
        validate(&spec, file)?;
        Ok(ArmModel {
            name: spec.name,
            t_flange_tcp: spec.tcp.to_pose(),
            chain: spec.chain,
            joints: spec.joints,
            home: spec.home,
            gripper_width: spec.gripper_width,
        })
    }

    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    pub fn lower_limits(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.lower).collect()
    }

    pub fn upper_limits(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.upper).collect()
    }

    /// Whether every joint of `q` lies within its limits (inclusive).
    pub fn within_limits(&self, q: &[f64]) -> bool {
        q.len() == self.dof()
            && q.iter()
                .zip(&self.joints)
                .all(|(v, j)| *v >= j.lower && *v <= j.upper)
    }

    /// `q` with every joint clamped into its limits.
    pub fn clamp(&self, q: &mut [f64]) {
        for (v, j) in q.iter_mut().zip(&self.joints) {
            *v = v.clamp(j.lower, j.upper);
        }
    }
}

fn validate(spec: &ArmFile, file: &str) -> Result<(), ArmError> {
    let invalid = |field: &str, message: String| ArmError::Invalid {
        file: file.to_string(),
        field: field.to_string(),
        message,
    };
    let dof = spec.joints.len();
    if dof == 0 {
        return Err(invalid("joints", "the arm has no joints".into()));
    }
    let chain_joints = match &spec.chain {
        ChainSpec::ModifiedDh { links, flange } => {
            let all_finite = links.iter().chain(std::iter::once(flange)).all(|l| {
                [l.a, l.d, l.alpha, l.theta_offset]
                    .iter()
                    .all(|v| v.is_finite())
            });
            if !all_finite {
                return Err(invalid("chain.links", "non-finite DH parameter".into()));
            }
            links.len()
        }
        ChainSpec::ProductOfExponentials { home, screws } => {
            if !home.is_finite() {
                return Err(invalid("chain.home", "non-finite value".into()));
            }
            for (i, s) in screws.iter().enumerate() {
                let omega = Vector3::from(s.omega);
                let v = Vector3::from(s.v);
                if !omega.iter().chain(v.iter()).all(|x| x.is_finite()) {
                    return Err(invalid(
                        &format!("chain.screws[{i}]"),
                        "non-finite value".into(),
                    ));
                }
                if (omega.norm() - 1.0).abs() > 1e-6 {
                    return Err(invalid(
                        &format!("chain.screws[{i}].omega"),
                        format!("must be a unit vector (norm {})", omega.norm()),
                    ));
                }
                if omega.dot(&v).abs() > 1e-6 {
                    return Err(invalid(
                        &format!("chain.screws[{i}]"),
                        "has a pitch (ω·v ≠ 0): only revolute joints are supported".into(),
                    ));
                }
            }
            screws.len()
        }
    };
    if chain_joints != dof {
        return Err(invalid(
            "chain",
            format!("describes {chain_joints} joints but 'joints' lists {dof}"),
        ));
    }
    for (i, j) in spec.joints.iter().enumerate() {
        let ok = j.lower.is_finite() && j.upper.is_finite() && j.lower < j.upper;
        if !ok {
            return Err(invalid(
                &format!("joints[{i}]"),
                format!(
                    "limits [{}, {}] are not a finite, increasing range",
                    j.lower, j.upper
                ),
            ));
        }
        if !(j.max_velocity.is_finite() && j.max_velocity > 0.0) {
            return Err(invalid(
                &format!("joints[{i}].max_velocity"),
                format!("must be positive, got {}", j.max_velocity),
            ));
        }
    }
    if !spec.tcp.is_finite() {
        return Err(invalid("tcp", "non-finite value".into()));
    }
    if spec.home.len() != dof {
        return Err(invalid(
            "home",
            format!("has {} values for {dof} joints", spec.home.len()),
        ));
    }
    let home_inside = spec
        .home
        .iter()
        .zip(&spec.joints)
        .all(|(q, j)| *q >= j.lower && *q <= j.upper);
    if !home_inside {
        return Err(invalid("home", "lies outside the joint limits".into()));
    }
    let [w0, w1] = spec.gripper_width;
    if !(w0.is_finite() && w1.is_finite() && 0.0 <= w0 && w0 < w1) {
        return Err(invalid(
            "gripper_width",
            format!("[{w0}, {w1}] is not an increasing range of widths ≥ 0"),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_arms_load() {
        assert_eq!(ArmModel::franka_panda().dof(), 7);
        assert_eq!(ArmModel::widowx_250s().dof(), 6);
    }

    #[test]
    fn mismatched_joint_count_is_reported_with_its_field() {
        let mut spec: serde_json::Value = serde_json::from_str(FRANKA_JSON).unwrap();
        spec["joints"].as_array_mut().unwrap().pop();
        let err = ArmModel::from_json_str(&spec.to_string(), "x.json").unwrap_err();
        let text = err.to_string();
        assert!(text.contains("x.json") && text.contains("chain"), "{text}");
    }

    #[test]
    fn a_screw_with_pitch_is_refused() {
        let mut spec: serde_json::Value = serde_json::from_str(WIDOWX_JSON).unwrap();
        spec["chain"]["screws"][0]["v"] = serde_json::json!([0.0, 0.0, 0.1]);
        let err = ArmModel::from_json_str(&spec.to_string(), "w.json").unwrap_err();
        assert!(err.to_string().contains("pitch"), "{err}");
    }
}
