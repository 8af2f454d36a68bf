//! The grasp phase: an affordance pixel lifted to 3-D, grasp candidates from a grasp source,
//! the paper's selection (best score near the affordance point), and a straight,
//! collision-checked approach.

pub mod affordance;
pub mod antipodal;
pub mod approach;
pub mod cloud;
pub mod graspnet;
pub mod select;
pub mod support;

pub use affordance::{Affordance, AffordanceError, HandleLabelAffordance, VrbJsonAffordance};
pub use antipodal::{AntipodalParams, AntipodalSampler};
pub use approach::{ApproachError, ApproachPlan, SceneCollider};
pub use cloud::SceneCloud;
pub use graspnet::{GraspGroupError, GraspGroupSource};
pub use select::{SelectionMode, closest_equivalent, select_grasp};
pub use support::SupportPlane;

use zm_core::pose::Pose;

/// Where a candidate came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspOrigin {
    Antipodal,
    Imported,
    /// The "affordance point only" ablation: the contact point with the initial orientation.
    AffordancePoint,
}

/// One two-finger grasp in the camera frame, in the crate's TCP convention (z = approach,
/// y = jaw-closing axis), with the TCP at the centre of the object between the fingers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspCandidate {
    pub t_c_tcp: Pose,
    /// Opening needed to take the object, metres.
    pub width: f64,
    /// Higher is better; comparable within one source.
    pub score: f64,
    pub origin: GraspOrigin,
}

/// Proposes grasps from an observation.
pub trait GraspSource {
    fn name(&self) -> &str;
    /// Candidates in the camera frame. `focus` (camera frame) is where the caller wants to grasp
    /// (the affordance point), a source may use it to crop; `None` looks at the whole scene.
    fn propose(
        &self,
        cloud: &SceneCloud,
        focus: Option<&nalgebra::Point3<f64>>,
    ) -> Result<Vec<GraspCandidate>, GraspSourceError>;
}

#[derive(Debug, thiserror::Error)]
pub enum GraspSourceError {
    #[error(transparent)]
    GraspGroup(#[from] GraspGroupError),
    #[error("grasp source: {0}")]
    Other(String),
}
