//! zm-robot: how a trained ZeroMimic skill reaches an arm.
//!
//! - [`kinematics`]: arms as data (modified DH or PoE JSON files), FK, Jacobian, DLS IK.
//! - [`frames`]: the camera calibration (`T_bc`, intrinsics) and wrist↔TCP retargeting.
//! - [`safety`]: workspace, per-step, joint and velocity limits; refusals, never clipping.
//! - [`robot`]: the [`robot::Robot`] trait and its observations.
//! - [`sim`]: [`sim::SimRobot`] in a randomized kitchen: its drawers and doors, or a free object
//!   staged on its counter.
//! - [`grasp`]: affordances, grasp sources (GraspGroup import, antipodal sampler), selection,
//!   the straight collision-checked approach.
//! - [`policy`]: the [`policy::ChunkPolicy`] interface and the zero / scripted policies;
//!   [`path_policy`]: the scripted oracle of the object skills.
//! - [`vrb_like`]: the paper's VRB-like 2-D baseline (random end depth, fixed orientation).
//! - [`trained_policy`]: a `zm-train` or LeRobot checkpoint as a [`policy::ChunkPolicy`].
//! - [`executor`]: the grasp phase and the post-grasp loop.
//! - [`log`]: the MCAP episode log (Foxglove JSON schemas).
//! - [`bridge`]: [`bridge::BridgeRobot`] over a line-delimited JSON TCP protocol.
//! - [`eval`]: seeded simulated trials, Wilson interval, failures by stage.

pub mod bridge;
pub mod eval;
pub mod executor;
pub mod frames;
pub mod grasp;
pub mod gripper;
pub mod kinematics;
pub mod log;
pub mod path_policy;
pub mod policy;
pub mod robot;
pub mod safety;
pub mod sim;
pub mod tracking;
pub mod trained_policy;
pub mod vrb_like;

/// A file's text with its display name, or the name and the I/O error: the first half of every
/// JSON loader here (arms, calibrations, affordances), each with its own error type.
pub(crate) fn read_text(
    path: &std::path::Path,
) -> Result<(String, String), (String, std::io::Error)> {
    let file = path.display().to_string();
    match std::fs::read_to_string(path) {
        Ok(text) => Ok((file, text)),
        Err(e) => Err((file, e)),
    }
}
