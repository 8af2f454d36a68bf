//! [`Chunk`]: one prediction, decoded into absolute wrist poses in the current camera frame.

use serde::Serialize;
use zm_core::action::{Action, ActionRepr};
use zm_core::pose::{Pose, euler_xyz, rotation_vector};

/// A predicted chunk.
#[derive(Debug, Clone, PartialEq)]
pub struct Chunk {
    /// Absolute wrist poses in the current camera frame (`T_camera_wrist`), one per executed step.
    pub poses: Vec<Pose>,
    /// The same steps as the network's representation encodes them (denormalized).
    pub actions: Vec<Action>,
    /// The representation that decoded them.
    pub representation: ActionRepr,
    /// With temporal ensembling on: the ensembled pose to execute at this control step.
    pub ensembled: Option<Pose>,
}

/// One pose as the JSON output writes it.
#[derive(Debug, Clone, Serialize)]
pub struct PoseJson {
    /// Metres, camera frame.
    pub position: [f64; 3],
    /// Rotation vector (axis · angle), radians.
    pub rotation_vector: [f64; 3],
    /// `[x, y, z, w]`.
    pub quaternion_xyzw: [f64; 4],
    /// Extrinsic xyz Euler angles, radians (the official ZeroMimic convention).
    pub euler_xyz: [f64; 3],
}

impl From<&Pose> for PoseJson {
    fn from(p: &Pose) -> Self {
        let t = p.translation.vector;
        let r = rotation_vector(&p.rotation);
        let q = p.rotation.coords;
        Self {
            position: [t.x, t.y, t.z],
            rotation_vector: [r.x, r.y, r.z],
            quaternion_xyzw: [q.x, q.y, q.z, q.w],
            euler_xyz: euler_xyz(&p.rotation),
        }
    }
}

/// The JSON form of a [`Chunk`].
#[derive(Debug, Clone, Serialize)]
pub struct ChunkJson {
    /// Representation name (`relT+relO`, ...).
    pub representation: String,
    /// Decoded poses.
    pub poses: Vec<PoseJson>,
    /// Encoded actions.
    pub actions: Vec<Action>,
    /// The ensembled pose, when ensembling is on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ensembled: Option<PoseJson>,
}

impl Chunk {
    /// Its JSON form.
    pub fn to_json(&self) -> ChunkJson {
        ChunkJson {
            representation: self.representation.name().to_owned(),
            poses: self.poses.iter().map(PoseJson::from).collect(),
            actions: self.actions.clone(),
            ensembled: self.ensembled.as_ref().map(PoseJson::from),
        }
    }
}
